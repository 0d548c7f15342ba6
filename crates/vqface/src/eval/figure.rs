//! Figure 3: per-vertex motion mean and standard deviation heatmaps.

use super::*;

/// Per-vertex running mean/std of motion magnitude `‖v − neutral‖`, for Figure 3.
pub(super) struct Motion {
    pub(super) sum: Vec<f64>,
    pub(super) sq: Vec<f64>,
    pub(super) n: usize,
}

impl Motion {
    pub(super) fn new(v: usize) -> Self {
        Self {
            sum: vec![0.0; v],
            sq: vec![0.0; v],
            n: 0,
        }
    }
    pub(super) fn add(&mut self, verts: &[f32], template: &[f32]) {
        for frame in verts.chunks_exact(template.len()) {
            for (i, (p, q)) in frame
                .chunks_exact(3)
                .zip(template.chunks_exact(3))
                .enumerate()
            {
                let d = (((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                    as f64)
                    .sqrt();
                self.sum[i] += d;
                self.sq[i] += d * d;
            }
            self.n += 1;
        }
    }
    pub(super) fn mean_std(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.n.max(1) as f64;
        let mean: Vec<f32> = self.sum.iter().map(|s| (s / n) as f32).collect();
        let std = self
            .sq
            .iter()
            .zip(&self.sum)
            .map(|(q, s)| ((q / n - (s / n).powi(2)).max(0.0)).sqrt() as f32)
            .collect();
        (mean, std)
    }
}

/// Figure 3: per-vertex mean and standard deviation of motion, one panel per source.
pub(super) fn figure3(dir: &Path, m: &Measured, flame_path: Option<&Path>) -> Result<()> {
    let model = crate::assets::load_flame(flame_path)?;
    let renderer = MeshRenderer::new(&model.faces, model.n_verts)?;
    let cam = Camera {
        width: 320,
        height: 320,
        ..Camera::default()
    }
    .centred_on(&m.template);
    for (k, what) in ["mean", "std"].iter().enumerate() {
        let stats: Vec<Vec<f32>> = m
            .motions
            .iter()
            .map(|(_, mo)| {
                if k == 0 {
                    mo.mean_std().0
                } else {
                    mo.mean_std().1
                }
            })
            .collect();
        // In metres: the colour bar prints its labels in millimetres.
        let max = stats
            .iter()
            .flatten()
            .cloned()
            .fold(0.0f32, f32::max)
            .max(1e-9);
        let mut panels = Vec::new();
        for s in &stats {
            panels.push(renderer.render(&m.template, Some(&colormap::colors(s, max)), &cam)?);
        }
        let labels: Vec<&str> = m.motions.iter().map(|(n, _)| n.as_str()).collect();
        let title = if k == 0 {
            "motion (mm)"
        } else {
            "motion std (mm)"
        };
        let img =
            colormap::with_colorbar_titled(&Image::side_by_side(&panels, &labels), max, title);
        let path = dir.join(format!("fig3_motion_{what}.png"));
        img.save_png(&path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
