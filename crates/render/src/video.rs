//! MP4 output through the `ffmpeg` program: raw RGB frames on its standard input, H.264 at a
//! fixed frame rate, muxed with an audio file when one is given.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use crate::{Image, RenderError};

/// Whether `ffmpeg` can be run.
pub fn ffmpeg_available() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

const MISSING: &str = "the `ffmpeg` program is needed for MP4 output and was not found \
    (Debian: apt-get install ffmpeg); use --frames-dir to write PNG frames instead";

/// Streams frames into an MP4 written atomically (temporary file, then rename).
pub struct VideoWriter {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
    tmp: PathBuf,
    width: usize,
    height: usize,
    pub frames: usize,
    audio: Option<PathBuf>,
}

impl VideoWriter {
    /// `width` and `height` must be even (H.264 with 4:2:0 chroma). Audio longer than the
    /// frames is cut to their duration.
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        fps: f64,
        frames_hint: usize,
        audio: Option<&Path>,
    ) -> Result<Self, RenderError> {
        if !ffmpeg_available() {
            return Err(RenderError::Tool(MISSING.into()));
        }
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(RenderError::Input {
                what: "video size".into(),
                reason: format!("{width}×{height}: both sides must be even"),
            });
        }
        if let Some(a) = audio
            && !a.is_file()
        {
            return Err(RenderError::Io {
                path: a.to_path_buf(),
                reason: "audio file not found".into(),
            });
        }
        let tmp = path.with_extension("mp4.tmp");
        let mut cmd = Command::new("ffmpeg");
        cmd.args([
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
        ])
        .args([
            "-s",
            &format!("{width}x{height}"),
            "-r",
            &format!("{fps}"),
            "-i",
            "-",
        ]);
        if let Some(a) = audio {
            cmd.args(["-t", &format!("{:.3}", frames_hint as f64 / fps)])
                .arg("-i")
                .arg(a);
            cmd.args(["-map", "0:v", "-map", "1:a", "-c:a", "aac", "-b:a", "128k"]);
        }
        cmd.args([
            "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p", "-f", "mp4",
        ])
        .arg(&tmp)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        let mut child = cmd
            .spawn()
            .map_err(|e| RenderError::Tool(format!("cannot start ffmpeg: {e}")))?;
        let stdin = child.stdin.take();
        Ok(Self {
            child,
            stdin,
            path: path.to_path_buf(),
            tmp,
            width,
            height,
            frames: 0,
            audio: audio.map(Path::to_path_buf),
        })
    }

    pub fn push(&mut self, img: &Image) -> Result<(), RenderError> {
        if img.width != self.width || img.height != self.height {
            return Err(RenderError::Input {
                what: "video frame".into(),
                reason: format!(
                    "{}×{}, the video is {}×{}",
                    img.width, img.height, self.width, self.height
                ),
            });
        }
        let stdin = self.stdin.as_mut().expect("open until finish");
        if let Err(e) = stdin.write_all(&img.rgb) {
            // ffmpeg quit (most often on an input it cannot read): say why, with its own words.
            drop(self.stdin.take());
            let mut why = String::new();
            if let Some(mut err) = self.child.stderr.take() {
                use std::io::Read;
                let _ = err.read_to_string(&mut why);
            }
            let _ = self.child.wait();
            let _ = std::fs::remove_file(&self.tmp);
            let audio = self
                .audio
                .as_ref()
                .map(|a| format!(" with audio {}", a.display()))
                .unwrap_or_default();
            return Err(RenderError::Tool(format!(
                "ffmpeg stopped while writing {}{audio} ({e}): {}",
                self.path.display(),
                if why.trim().is_empty() {
                    "it printed nothing"
                } else {
                    why.trim()
                }
            )));
        }
        self.frames += 1;
        Ok(())
    }

    pub fn finish(mut self) -> Result<PathBuf, RenderError> {
        drop(self.stdin.take());
        let out = self
            .child
            .wait_with_output()
            .map_err(|e| RenderError::Tool(format!("ffmpeg: {e}")))?;
        if !out.status.success() {
            let _ = std::fs::remove_file(&self.tmp);
            return Err(RenderError::Tool(format!(
                "ffmpeg failed writing {}: {}",
                self.path.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|e| RenderError::Io {
            path: self.path.clone(),
            reason: e.to_string(),
        })?;
        Ok(self.path)
    }
}

/// Renders a mesh sequence to an MP4 (with audio when given), 384² frames at 25 fps, 16
/// frames at a time, in the mesh's `paint` when given: `source(range)` gives the vertices `(frames in range, V, 3)` on demand,
/// so memory does not grow with the sequence's length.
pub fn render_mesh_video<E: From<RenderError>>(
    source: &dyn Fn(std::ops::Range<usize>) -> Result<Vec<f32>, E>,
    frames: usize,
    faces: &[[u32; 3]],
    v_template: &[f32],
    paint: Option<Vec<[f32; 3]>>,
    out: &Path,
    audio: Option<&Path>,
) -> Result<(), E> {
    use rayon::prelude::*;
    let v = v_template.len() / 3;
    let mut renderer = crate::MeshRenderer::new(faces, v)?;
    if let Some(p) = paint {
        renderer.set_paint(p)?;
    }
    let cam = crate::Camera {
        width: 384,
        height: 384,
        ..crate::Camera::default()
    }
    .centred_on(v_template);
    let draw = |r: std::ops::Range<usize>| -> Result<Vec<Image>, E> {
        let verts = source(r.clone())?;
        let start = r.start;
        let imgs: Result<Vec<Image>, RenderError> = r
            .into_par_iter()
            .map(|f| {
                let at = (f - start) * v * 3;
                renderer.render(&verts[at..at + v * 3], None, &cam)
            })
            .collect();
        Ok(imgs?)
    };
    write_video(out, 25.0, frames, audio, &draw, &mut || ())?;
    Ok(())
}

/// Frames drawn at a time (in parallel) by [`write_video`].
pub const CHUNK: usize = 16;

/// Writes `frames` images as an MP4 at `fps` (with `audio` when given): `draw(range)` gives
/// the images of up to [`CHUNK`] frames at once (drawn in parallel if it likes), so memory
/// does not grow with the sequence; the size is the first image's, odd sides padded to even on
/// white (H.264 4:2:0 needs even sides). `done` is called after each frame is written
/// (progress).
pub fn write_video<E: From<RenderError>>(
    out: &Path,
    fps: f64,
    frames: usize,
    audio: Option<&Path>,
    draw: &dyn Fn(std::ops::Range<usize>) -> Result<Vec<Image>, E>,
    done: &mut dyn FnMut(),
) -> Result<PathBuf, E> {
    let mut writer: Option<VideoWriter> = None;
    for start in (0..frames).step_by(CHUNK) {
        for img in draw(start..(start + CHUNK).min(frames))? {
            let w = match &mut writer {
                Some(w) => w,
                None => writer.insert(VideoWriter::create(
                    out,
                    img.width + img.width % 2,
                    img.height + img.height % 2,
                    fps,
                    frames,
                    audio,
                )?),
            };
            if img.width == w.width && img.height == w.height {
                w.push(&img)?;
            } else {
                let mut even = Image::new(w.width, w.height, [255, 255, 255]);
                even.paste(&img, 0, 0);
                w.push(&even)?;
            }
            done();
        }
    }
    let writer = writer.ok_or_else(|| RenderError::Input {
        what: "video".into(),
        reason: "no frames to write".into(),
    })?;
    Ok(writer.finish()?)
}
