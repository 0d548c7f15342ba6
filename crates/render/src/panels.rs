//! Vertex sequences drawn side by side — the first optionally coloured by its per-vertex
//! error against a ground truth, or two sequences beside a third panel coloured by their
//! per-vertex difference — as one still, PNG frames or an MP4: what `cli render` writes.

use std::path::Path;

use formats::npy::NpyArray;
use rayon::prelude::*;

use crate::{Camera, Image, MeshRenderer, RenderError, colormap, video};

/// A vertex sequence `(T, V, 3)` in metres, with the name errors give it.
#[derive(Debug, Clone)]
pub struct Sequence {
    pub name: String,
    pub verts: Vec<f32>,
    pub frames: usize,
}

impl Sequence {
    /// `(T, n_verts, 3)` from an `.npy` file: numbers, finite, at least one frame.
    pub fn read(path: &Path, n_verts: usize) -> Result<Self, RenderError> {
        let input = |reason: String| RenderError::Input {
            what: path.display().to_string(),
            reason,
        };
        let a = NpyArray::read(path)?;
        if a.expect_shape(path, &[None, Some(n_verts), Some(3)])
            .is_err()
        {
            return Err(input(format!(
                "vertices must be (T, {n_verts}, 3) for this model, not {:?}",
                a.shape
            )));
        }
        let verts = a.to_f32().ok_or_else(|| input("expected numbers".into()))?;
        if let Some(i) = verts.iter().position(|x| !x.is_finite()) {
            return Err(input(format!("non-finite value at element {i}")));
        }
        if a.shape[0] == 0 {
            return Err(input("no frames".into()));
        }
        Ok(Self {
            name: path.display().to_string(),
            frames: a.shape[0],
            verts,
        })
    }

    /// Frame `f`'s vertices.
    pub fn frame(&self, f: usize) -> &[f32] {
        let per = self.verts.len() / self.frames;
        &self.verts[f * per..(f + 1) * per]
    }

    /// The mean position of each vertex over the frames.
    fn mean_frame(&self) -> Vec<f32> {
        let per = self.verts.len() / self.frames;
        (0..per)
            .map(|k| (0..self.frames).map(|f| self.frame(f)[k]).sum::<f32>() / self.frames as f32)
            .collect()
    }
}

/// Which frame a heatmap still shows: the sequence's mean error on its mean frame, one
/// frame, or the frame whose mean per-vertex error (or difference) is largest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeatmapFrame {
    Mean,
    Index(usize),
    Largest,
}

impl std::str::FromStr for HeatmapFrame {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mean" => return Ok(HeatmapFrame::Mean),
            "largest" => return Ok(HeatmapFrame::Largest),
            _ => {}
        }
        s.parse()
            .map(HeatmapFrame::Index)
            .map_err(|_| format!("{s:?}: a frame index, `mean` or `largest`"))
    }
}

/// The first panel's per-vertex errors, per frame, and the top of the colour scale (m).
struct Heat {
    errors: Vec<Vec<f32>>,
    /// The scale asked for, if one was.
    fixed_max: Option<f32>,
    /// The scale every frame is drawn on: the one asked for, else the largest error (found
    /// once, not per frame).
    max: f32,
    /// Where the colours go: on the first panel (its error against a ground truth), or on a
    /// panel of their own after the others, under this label (the first two's difference).
    own_panel: Option<String>,
}

impl Heat {
    fn new(errors: Vec<Vec<f32>>, max_m: Option<f32>, own_panel: Option<String>) -> Self {
        let max = max_m.unwrap_or_else(|| {
            (errors.iter().flatten().copied())
                .fold(0.0f32, f32::max)
                .max(1e-6)
        });
        Self {
            errors,
            fixed_max: max_m,
            max,
            own_panel,
        }
    }

    /// The frame with the largest mean error (the first on ties) and that mean (m).
    fn largest(&self) -> (usize, f32) {
        let means = self
            .errors
            .iter()
            .map(|e| e.iter().sum::<f32>() / e.len().max(1) as f32);
        means.enumerate().fold(
            (0, f32::NEG_INFINITY),
            |b, (f, m)| if m > b.1 { (f, m) } else { b },
        )
    }
}

/// Sequences of equal length rendered side by side with one camera.
pub struct Panels<'r> {
    renderer: &'r MeshRenderer,
    camera: Camera,
    seqs: Vec<Sequence>,
    /// Each panel's label, drawn unless there is one panel and no label was asked for.
    labels: Vec<String>,
    labelled: bool,
    heat: Option<Heat>,
}

impl<'r> Panels<'r> {
    /// `seqs` (at least one, all of the first one's length) under `labels` (default: the
    /// sequences' names; drawn when given or when there are several panels).
    pub fn new(
        renderer: &'r MeshRenderer,
        camera: Camera,
        seqs: Vec<Sequence>,
        labels: Option<Vec<String>>,
    ) -> Result<Self, RenderError> {
        let Some(first) = seqs.first() else {
            return Err(RenderError::Input {
                what: "panels".into(),
                reason: "no sequence to draw".into(),
            });
        };
        check_length(first, &seqs[1..])?;
        let labelled = labels.is_some() || seqs.len() > 1;
        let labels = labels.unwrap_or_else(|| seqs.iter().map(|s| stem(&s.name)).collect());
        Ok(Self {
            renderer,
            camera,
            seqs,
            labels,
            labelled,
            heat: None,
        })
    }

    /// Colours the first panel by its per-vertex error against `gt` (same length), on a scale
    /// up to `max_m` metres (default: the largest error).
    pub fn with_heatmap(mut self, gt: &Sequence, max_m: Option<f32>) -> Result<Self, RenderError> {
        check_length(&self.seqs[0], std::slice::from_ref(gt))?;
        let first = &self.seqs[0];
        let errors: Vec<Vec<f32>> = (0..first.frames)
            .map(|f| colormap::vertex_errors(first.frame(f), gt.frame(f)))
            .collect();
        self.heat = Some(Heat::new(errors, max_m, None));
        Ok(self)
    }

    /// Adds a panel after the two sequences: the first's mesh coloured by the per-vertex
    /// distance between the two, on a scale up to `max_m` metres (default: the largest).
    pub fn with_difference(mut self, max_m: Option<f32>) -> Result<Self, RenderError> {
        let [a, b] = &self.seqs[..] else {
            return Err(RenderError::Input {
                what: "difference panel".into(),
                reason: format!("needs exactly two sequences, not {}", self.seqs.len()),
            });
        };
        let errors: Vec<Vec<f32>> = (0..a.frames)
            .map(|f| colormap::vertex_errors(a.frame(f), b.frame(f)))
            .collect();
        self.heat = Some(Heat::new(errors, max_m, Some("difference".into())));
        self.labelled = true;
        Ok(self)
    }

    /// With a heatmap, the frame whose mean per-vertex error (or difference) is largest, and
    /// that mean in metres.
    pub fn largest_frame(&self) -> Option<(usize, f32)> {
        self.heat.as_ref().map(Heat::largest)
    }

    pub fn frames(&self) -> usize {
        self.seqs[0].frames
    }

    /// Frame `f` of every panel, labelled, with the heatmap's colour bar.
    pub fn draw(&self, f: usize) -> Result<Image, RenderError> {
        let heat = self.heat.as_ref();
        let on_first = heat.filter(|h| h.own_panel.is_none());
        let mut panels = Vec::with_capacity(self.seqs.len() + 1);
        let mut labels: Vec<&str> = self.labels.iter().map(String::as_str).collect();
        for (i, s) in self.seqs.iter().enumerate() {
            let colors = on_first
                .filter(|_| i == 0)
                .map(|h| colormap::colors(&h.errors[f], h.max));
            panels.push(
                self.renderer
                    .render(s.frame(f), colors.as_deref(), &self.camera)?,
            );
        }
        if let Some((h, label)) = heat.and_then(|h| h.own_panel.as_ref().map(|l| (h, l))) {
            let colors = colormap::colors(&h.errors[f], h.max);
            let first = self.seqs[0].frame(f);
            panels.push(self.renderer.render(first, Some(&colors), &self.camera)?);
            labels.push(label);
        }
        let img = if self.labelled {
            Image::side_by_side(&panels, &labels)
        } else {
            panels.remove(0)
        };
        Ok(match heat {
            Some(h) if h.own_panel.is_some() => {
                colormap::with_colorbar_titled(&img, h.max, "difference (mm)")
            }
            Some(h) => colormap::with_colorbar(&img, h.max),
            None => img,
        })
    }

    /// One still: with a heatmap and [`HeatmapFrame::Mean`], the mean error on the first
    /// sequence's mean frame; else the frame asked for (frame 0 for `Mean`).
    pub fn still(&self, which: HeatmapFrame) -> Result<Image, RenderError> {
        let frames = self.frames();
        match (&self.heat, which) {
            (Some(h), HeatmapFrame::Mean) => {
                let n = self.renderer.n_verts();
                let mean: Vec<f32> = (0..n)
                    .map(|i| h.errors.iter().map(|e| e[i]).sum::<f32>() / frames as f32)
                    .collect();
                let m = h
                    .fixed_max
                    .unwrap_or_else(|| mean.iter().copied().fold(1e-6, f32::max));
                let colors = colormap::colors(&mean, m);
                let img = (self.renderer).render(
                    &self.seqs[0].mean_frame(),
                    Some(&colors),
                    &self.camera,
                )?;
                Ok(colormap::with_colorbar(&img, m))
            }
            (_, HeatmapFrame::Index(f)) if f >= frames => Err(RenderError::Input {
                what: format!("heatmap frame {f}"),
                reason: format!("the sequence has {frames} frames"),
            }),
            (_, HeatmapFrame::Index(f)) => self.draw(f),
            (Some(h), HeatmapFrame::Largest) => {
                let (f, mean) = h.largest();
                let img = self.draw(f)?;
                let peak = h.errors[f].iter().copied().fold(0.0f32, f32::max);
                let note = format!(
                    "frame {f}: the largest mean per-vertex {}, {} mm (max {} mm)",
                    if h.own_panel.is_some() {
                        "difference"
                    } else {
                        "error"
                    },
                    colormap::mm_label(mean * 1000.0),
                    colormap::mm_label(peak * 1000.0)
                );
                Ok(with_caption(&img, &note))
            }
            (None, HeatmapFrame::Largest) => Err(RenderError::Input {
                what: "heatmap frame largest".into(),
                reason: "there is no heatmap to take the largest frame of".into(),
            }),
            (None, HeatmapFrame::Mean) => self.draw(0),
        }
    }

    /// Every frame as `DIR/frame_NNNNN.png`, in parallel.
    pub fn write_frames(&self, dir: &Path) -> Result<(), RenderError> {
        std::fs::create_dir_all(dir).map_err(|e| RenderError::Io {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
        (0..self.frames()).into_par_iter().try_for_each(|f| {
            self.draw(f)?
                .save_png(&dir.join(format!("frame_{f:05}.png")))
        })
    }

    /// An MP4 at `fps` (ffmpeg), with `audio` muxed in; `tick` after each frame.
    pub fn write_mp4(
        &self,
        out: &Path,
        fps: f64,
        audio: Option<&Path>,
        tick: &mut dyn FnMut(),
    ) -> Result<(), RenderError> {
        let chunk = |r: std::ops::Range<usize>| -> Result<Vec<Image>, RenderError> {
            r.into_par_iter().map(|f| self.draw(f)).collect()
        };
        video::write_video(out, fps, self.frames(), audio, &chunk, tick)?;
        Ok(())
    }
}

/// `img` above a line of text.
fn with_caption(img: &Image, text: &str) -> Image {
    let mut out = Image::new(img.width, img.height + 28, [255, 255, 255]);
    out.paste(img, 0, 0);
    out.text(8, img.height + 8, text, 1, [20, 20, 20]);
    out
}

/// Refuses a sequence of another length than `first`'s, naming both.
fn check_length(first: &Sequence, others: &[Sequence]) -> Result<(), RenderError> {
    match others.iter().find(|s| s.frames != first.frames) {
        Some(s) => Err(RenderError::Input {
            what: s.name.clone(),
            reason: format!("{} frames, {} has {}", s.frames, first.name, first.frames),
        }),
        None => Ok(()),
    }
}

/// A path's file stem (a panel's default label).
fn stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square of two triangles, moving along z over `frames` frames by `step` metres.
    fn square(name: &str, frames: usize, step: f32) -> Sequence {
        let base = [
            -0.1f32, -0.1, 0.0, 0.1, -0.1, 0.0, 0.1, 0.1, 0.0, -0.1, 0.1, 0.0,
        ];
        let verts = (0..frames)
            .flat_map(|f| {
                base.chunks_exact(3)
                    .flat_map(move |v| [v[0], v[1], v[2] + f as f32 * step])
            })
            .collect();
        Sequence {
            name: name.into(),
            verts,
            frames,
        }
    }

    fn renderer() -> (MeshRenderer, Camera) {
        let r = MeshRenderer::new(&[[0, 1, 2], [0, 2, 3]], 4).unwrap();
        let cam = Camera {
            width: 32,
            height: 32,
            distance: 0.6,
            ..Camera::default()
        };
        (r, cam)
    }

    #[test]
    fn the_heatmap_frame_is_mean_or_an_index() {
        assert_eq!("mean".parse(), Ok(HeatmapFrame::Mean));
        assert_eq!("12".parse(), Ok(HeatmapFrame::Index(12)));
        assert_eq!("largest".parse(), Ok(HeatmapFrame::Largest));
        assert!(
            "last"
                .parse::<HeatmapFrame>()
                .unwrap_err()
                .contains("`mean`")
        );
    }

    #[test]
    fn sequences_of_other_lengths_and_frames_past_the_end_are_refused_by_name() {
        let (r, cam) = renderer();
        let e = Panels::new(
            &r,
            cam,
            vec![square("a.npy", 3, 0.0), square("b.npy", 2, 0.0)],
            None,
        )
        .err()
        .unwrap()
        .to_string();
        assert_eq!(e, "b.npy: 2 frames, a.npy has 3");
        let p = Panels::new(&r, cam, vec![square("a.npy", 3, 0.0)], None).unwrap();
        let e = p.still(HeatmapFrame::Index(3)).err().unwrap().to_string();
        assert!(e.contains("the sequence has 3 frames"), "{e}");
        let e = p
            .with_heatmap(&square("gt.npy", 4, 0.0), None)
            .err()
            .unwrap()
            .to_string();
        assert_eq!(e, "gt.npy: 4 frames, a.npy has 3");
    }

    #[test]
    fn the_mean_still_is_the_mean_error_on_the_mean_frame() {
        let (r, cam) = renderer();
        // Frames that do not move: the mean frame is every frame and the mean error every
        // frame's, so the mean still is frame 0's heatmap, pixel for pixel.
        let still = |pred: Sequence, gt: &Sequence, which| {
            Panels::new(&r, cam, vec![pred], None)
                .unwrap()
                .with_heatmap(gt, None)
                .unwrap()
                .still(which)
                .unwrap()
        };
        let gt = square("gt", 3, 0.0);
        let mut off = square("p", 3, 0.0);
        off.verts.iter_mut().step_by(3).for_each(|x| *x += 0.01);
        let mean = still(off.clone(), &gt, HeatmapFrame::Mean);
        assert!(mean == still(off.clone(), &gt, HeatmapFrame::Index(0)));
        // A sequence that moves has another mean frame than its first.
        let moving = square("m", 3, 0.02);
        assert!(
            still(moving.clone(), &gt, HeatmapFrame::Mean)
                != still(moving, &gt, HeatmapFrame::Index(0))
        );
    }

    #[test]
    fn the_difference_panel_shows_the_frame_where_the_two_differ_most() {
        let (r, cam) = renderer();
        // b moves 3 mm along z a frame, a stays: frame f differs by 3f mm at every vertex.
        let (a, b) = (square("a.npy", 4, 0.0), square("b.npy", 4, 0.003));
        let p = Panels::new(&r, cam, vec![a.clone(), b], None)
            .unwrap()
            .with_difference(None)
            .unwrap();
        let (f, mean) = p.largest_frame().unwrap();
        assert_eq!(f, 3);
        assert!((mean - 0.009).abs() < 1e-7, "{mean}");
        let still = p.still(HeatmapFrame::Largest).unwrap();
        // Three panels of 32 px and the colour bar (144 px: its title is 15 characters); labels
        // above, the caption below.
        assert_eq!((still.width, still.height), (3 * 32 + 144, 28 + 32 + 28));
        assert!(still == p.still(HeatmapFrame::Largest).unwrap());
        assert!(still != p.still(HeatmapFrame::Index(0)).unwrap());
        let one = Panels::new(&r, cam, vec![a], None).unwrap();
        let e = one.with_difference(None).err().unwrap().to_string();
        assert!(e.contains("exactly two sequences"), "{e}");
        let plain = Panels::new(&r, cam, vec![square("c.npy", 2, 0.0)], None).unwrap();
        assert!(plain.still(HeatmapFrame::Largest).is_err());
    }
}
