use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use flame::npy::NpyArray;
use rayon::prelude::*;
use render::{Camera, Image, MeshRenderer, colormap, glb, video};

use vqface::assets::{ensure_parent, load_flame as load_model};

#[derive(clap::Args)]
pub struct RenderArgs {
    /// Vertex sequence (T, V, 3), metres.
    #[arg(long)]
    verts: PathBuf,
    /// Mesh topology: FLAME .pkl or .npz (default: the synthetic head in data/).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Further sequences shown side by side with --verts (e.g. model A, model B).
    #[arg(long)]
    compare: Vec<PathBuf>,
    /// Panel labels, comma-separated (default: file names).
    #[arg(long)]
    labels: Option<String>,
    /// Colour --verts by per-vertex error against this ground truth (T, V, 3).
    #[arg(long)]
    heatmap_gt: Option<PathBuf>,
    /// With --heatmap-gt and a .png output: a frame index or `mean` (the sequence's mean error).
    #[arg(long, default_value = "mean")]
    heatmap_frame: String,
    /// Top of the heatmap scale in millimetres (default: the largest error).
    #[arg(long)]
    heatmap_max_mm: Option<f32>,
    /// Audio to mux into the MP4.
    #[arg(long)]
    audio: Option<PathBuf>,
    /// Output: .mp4 (needs ffmpeg) or .png (one image: frame 0, or the heatmap).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every frame as PNG here (no ffmpeg needed).
    #[arg(long)]
    frames_dir: Option<PathBuf>,
    /// Also export the sequence as an animated .glb for the browser viewer.
    #[arg(long)]
    glb: Option<PathBuf>,
    /// Frame width and height in pixels.
    #[arg(long, default_value_t = 512)]
    size: usize,
    /// Camera distance in metres.
    #[arg(long, default_value_t = 0.75)]
    distance: f32,
    /// Camera yaw in degrees (positive shows the head's left side).
    #[arg(long, default_value_t = 0.0)]
    yaw: f32,
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
}

pub struct Sequence {
    pub verts: Vec<f32>,
    pub frames: usize,
}

pub fn read_sequence(path: &Path, n_verts: usize) -> Result<Sequence> {
    let a = NpyArray::read(path)?;
    a.expect_shape(path, &[None, Some(n_verts), Some(3)])
        .with_context(|| {
            format!(
                "{}: vertices must be (T, {n_verts}, 3) for this model",
                path.display()
            )
        })?;
    let verts = a
        .to_f32()
        .with_context(|| format!("{}: expected numbers", path.display()))?;
    if let Some(i) = verts.iter().position(|x| !x.is_finite()) {
        bail!("{}: non-finite value at element {i}", path.display());
    }
    if a.shape[0] == 0 {
        bail!("{}: no frames", path.display());
    }
    Ok(Sequence {
        frames: a.shape[0],
        verts,
    })
}

fn frame(s: &Sequence, f: usize) -> &[f32] {
    let per = s.verts.len() / s.frames;
    &s.verts[f * per..(f + 1) * per]
}

/// Frame sizes and rates `render` accepts (a 4096² frame is 48 MiB before supersampling).
pub const MIN_SIZE: usize = 16;
pub const MAX_SIZE: usize = 4096;
pub const MAX_FPS: f64 = 240.0;
/// Camera distances `render` accepts, in metres (the head is about 0.2 m across).
pub const MIN_DISTANCE: f32 = 0.05;
pub const MAX_DISTANCE: f32 = 100.0;

/// The flags checked before anything is read: sizes, rates and the camera in range, and no
/// flag given that this render would not use.
fn check(a: &RenderArgs) -> Result<()> {
    if a.out.is_none() && a.frames_dir.is_none() && a.glb.is_none() {
        bail!("nothing to write: give --out (.mp4 or .png), --frames-dir or --glb");
    }
    if !(MIN_SIZE..=MAX_SIZE).contains(&a.size) {
        bail!("--size {}: {MIN_SIZE} to {MAX_SIZE} pixels", a.size);
    }
    if !(a.fps.is_finite() && (1.0..=MAX_FPS).contains(&a.fps)) {
        bail!("--fps {}: 1 to {MAX_FPS} frames per second", a.fps);
    }
    // NaN, 0 or a huge yaw drew a blank picture without a word.
    if !(a.distance.is_finite() && (MIN_DISTANCE..=MAX_DISTANCE).contains(&a.distance)) {
        bail!(
            "--distance {}: {MIN_DISTANCE} to {MAX_DISTANCE} metres",
            a.distance
        );
    }
    if !(a.yaw.is_finite() && a.yaw.abs() <= 360.0) {
        bail!("--yaw {}: -360 to 360 degrees", a.yaw);
    }
    if let Some(m) = a.heatmap_max_mm {
        if a.heatmap_gt.is_none() {
            bail!("--heatmap-max-mm: not read without --heatmap-gt (it is the heatmap's scale)");
        }
        if !(m.is_finite() && m > 0.0) {
            bail!("--heatmap-max-mm {m}: a positive number of millimetres");
        }
    }
    let mp4 = a
        .out
        .as_ref()
        .is_some_and(|o| o.extension().is_some_and(|e| e == "mp4"));
    if a.audio.is_some() && !mp4 && a.glb.is_none() {
        bail!("--audio: not read without an .mp4 --out (muxed into it) or --glb (named in it)");
    }
    let panels = 1 + a.compare.len();
    if let Some(l) = &a.labels {
        let n = l.split(',').count();
        if n != panels {
            bail!("--labels {l:?}: {n} labels for {panels} panels (--verts and each --compare)");
        }
    }
    Ok(())
}

pub fn run(a: RenderArgs) -> Result<()> {
    check(&a)?;
    let model = load_model(a.model.as_deref())?;
    let v = model.n_verts;
    let main = read_sequence(&a.verts, v)?;
    for p in a.out.iter().chain(&a.glb) {
        ensure_parent(p)?;
    }
    let mut seqs = vec![main];
    for c in &a.compare {
        seqs.push(read_sequence(c, v)?);
    }
    let frames = seqs[0].frames;
    for (s, p) in seqs.iter().zip(std::iter::once(&a.verts).chain(&a.compare)) {
        if s.frames != frames {
            bail!(
                "{}: {} frames, {} has {frames}",
                p.display(),
                s.frames,
                a.verts.display()
            );
        }
    }
    let names: Vec<String> = match &a.labels {
        Some(l) => l.split(',').map(|s| s.trim().to_string()).collect(),
        None => std::iter::once(&a.verts)
            .chain(&a.compare)
            .map(|p| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().to_string())
                    .unwrap_or_default()
            })
            .collect(),
    };
    let mut renderer = MeshRenderer::new(&model.faces, v)?;
    if let Some(paint) = vqface::assets::face_paint(&model, a.model.as_deref()) {
        renderer.set_paint(paint)?;
    }
    let size = a.size + a.size % 2;
    let cam = Camera {
        width: size,
        height: size,
        distance: a.distance,
        yaw: a.yaw.to_radians(),
        ..Camera::default()
    }
    .centred_on(&model.v_template);

    if let Some(glb_path) = &a.glb {
        let audio = a
            .audio
            .as_ref()
            .and_then(|p| p.file_name())
            .map(|n| n.to_string_lossy().to_string());
        glb::write(
            glb_path,
            &seqs[0].verts,
            frames,
            &model.faces,
            a.fps,
            audio.as_deref(),
        )?;
        eprintln!("wrote {} ({frames} frames)", glb_path.display());
    }

    // Heatmap: errors of --verts against ground truth.
    let heat = match &a.heatmap_gt {
        Some(p) => {
            let gt = read_sequence(p, v)?;
            if gt.frames != frames {
                bail!(
                    "{}: {} frames, {} has {frames}",
                    p.display(),
                    gt.frames,
                    a.verts.display()
                );
            }
            let errs: Vec<Vec<f32>> = (0..frames)
                .map(|f| colormap::vertex_errors(frame(&seqs[0], f), frame(&gt, f)))
                .collect();
            Some(errs)
        }
        None => None,
    };
    let heat_max = heat.as_ref().map(|e| {
        a.heatmap_max_mm
            .map(|m| m / 1000.0)
            .unwrap_or_else(|| e.iter().flatten().copied().fold(0.0f32, f32::max).max(1e-6))
    });

    let draw = |f: usize| -> Result<Image> {
        let mut panels = Vec::new();
        for (i, s) in seqs.iter().enumerate() {
            let colors = if i == 0 {
                heat.as_ref()
                    .map(|e| colormap::colors(&e[f], heat_max.unwrap_or(1.0)))
            } else {
                None
            };
            panels.push(renderer.render(frame(s, f), colors.as_deref(), &cam)?);
        }
        let img = if panels.len() == 1 && a.labels.is_none() {
            panels.remove(0)
        } else {
            let labels: Vec<&str> = names.iter().map(String::as_str).collect();
            Image::side_by_side(&panels, &labels)
        };
        Ok(match heat_max {
            Some(m) => colormap::with_colorbar(&img, m),
            None => img,
        })
    };

    if let Some(out) = &a.out {
        match out.extension().and_then(|e| e.to_str()) {
            Some("png") => {
                let img = match (&heat, a.heatmap_frame.as_str()) {
                    (Some(errs), "mean") => {
                        let mean: Vec<f32> = (0..v)
                            .map(|i| errs.iter().map(|e| e[i]).sum::<f32>() / frames as f32)
                            .collect();
                        let m = a
                            .heatmap_max_mm
                            .map(|m| m / 1000.0)
                            .unwrap_or_else(|| mean.iter().copied().fold(1e-6, f32::max));
                        let mean_frame: Vec<f32> = (0..v * 3)
                            .map(|k| {
                                (0..frames).map(|f| frame(&seqs[0], f)[k]).sum::<f32>()
                                    / frames as f32
                            })
                            .collect();
                        colormap::with_colorbar(
                            &renderer.render(
                                &mean_frame,
                                Some(&colormap::colors(&mean, m)),
                                &cam,
                            )?,
                            m,
                        )
                    }
                    (_, s) => {
                        let f: usize = if s == "mean" {
                            0
                        } else {
                            s.parse().with_context(|| {
                                format!("--heatmap-frame {s:?}: a frame index or `mean`")
                            })?
                        };
                        if f >= frames {
                            bail!("--heatmap-frame {f}: the sequence has {frames} frames");
                        }
                        draw(f)?
                    }
                };
                img.save_png(out)?;
                eprintln!("wrote {}", out.display());
            }
            Some("mp4") => {
                let bar = indicatif::ProgressBar::new(frames as u64);
                bar.set_style(
                    indicatif::ProgressStyle::with_template(
                        "rendering [{bar:30}] {pos}/{len} frames {per_sec}",
                    )
                    .expect("template"),
                );
                let chunk = |r: std::ops::Range<usize>| -> Result<Vec<Image>> {
                    r.into_par_iter().map(&draw).collect()
                };
                let audio = a.audio.as_deref();
                video::write_video(out, a.fps, frames, audio, &chunk, &mut || bar.inc(1))?;
                bar.finish_and_clear();
                eprintln!(
                    "wrote {} ({frames} frames at {} fps{})",
                    out.display(),
                    a.fps,
                    if a.audio.is_some() {
                        ", with audio"
                    } else {
                        ""
                    }
                );
            }
            _ => bail!("{}: --out must end in .mp4 or .png", out.display()),
        }
    }
    if let Some(dir) = &a.frames_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        (0..frames)
            .into_par_iter()
            .try_for_each(|f| -> Result<()> {
                draw(f)?.save_png(&dir.join(format!("frame_{f:05}.png")))?;
                Ok(())
            })?;
        eprintln!("wrote {frames} PNG frames to {}", dir.display());
    }
    Ok(())
}
