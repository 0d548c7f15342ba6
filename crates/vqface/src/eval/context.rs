//! What every measurement of a run shares: its configuration, generator and prepared data,
//! the FLAME layer and regions, the template, the held-out parts and the device.

use super::*;

pub(super) struct EvalContext<'a> {
    pub(super) run: &'a Path,
    pub(super) a: &'a EvalOptions,
    pub(super) cfg: RunConfig,
    pub(super) device: burn::tensor::Device,
    pub(super) generator: vqvae2::Generator,
    pub(super) data: Prepared,
    pub(super) layer: FlameLayer,
    pub(super) n_verts: usize,
    pub(super) lips: Vec<usize>,
    pub(super) upper: Vec<usize>,
    /// SPEC.md §6's template of both FDDs.
    pub(super) template: Vec<f32>,
    /// The held-out parts with clips, each cut to `--max-clips`.
    pub(super) parts: Vec<(Part, Vec<usize>)>,
    /// The training mean parameters (the mean-face reference row), computed once.
    pub(super) mean_face: Vec<f32>,
}

impl<'a> EvalContext<'a> {
    /// Loads `run` for measurement: the checkpoints first (a bad one is reported before
    /// minutes of feature extraction), then the data, the FLAME model and the regions.
    pub(super) fn load(run: &'a Path, a: &'a EvalOptions) -> Result<Self> {
        let cfg = RunConfig::read(&run.join("run.json"))?;
        let device = cfg.backend.device().map_err(Error::msg)?;
        let generator = pipeline::load_generator(run, &cfg, &device)
            .with_context(|| format!("loading the model of run {}", run.display()))?;
        let data = Prepared::load(&cfg, run, &device, true, a.quiet)?;
        let model = crate::assets::load_flame(a.flame.as_deref())?;
        let n_verts = model.n_verts;
        let (lips, upper) = crate::assets::regions(a.lips.as_deref(), a.upper.as_deref(), n_verts)?;
        let parts = held_out_parts(&cfg, &data, a.max_clips)?;
        let data_mean_face = data.mean_face();
        let mut cx = Self {
            run,
            a,
            cfg,
            layer: FlameLayer::new(&model, &device),
            device,
            generator,
            data,
            n_verts,
            lips,
            upper,
            template: Vec::new(),
            parts,
            mean_face: data_mean_face,
        };
        cx.template = cx.training_template()?;
        Ok(cx)
    }

    /// Vertices of clip `c`'s parameters `params` (its own shape).
    pub(super) fn decode(&self, params: &[f32], c: usize) -> Result<Vec<f32>> {
        Ok(self
            .layer
            .decode_sequence_host(params, &self.data.shapes[c])?)
    }

    /// A fresh accumulator of the metrics, with the run's template, regions and seed.
    pub(super) fn evaluator(&self) -> Result<Evaluator> {
        Ok(Evaluator::new(
            self.template.clone(),
            self.lips.clone(),
            self.upper.clone(),
            self.a.seed,
        )?)
    }

    /// The `source` cell of a measured row of `part`.
    pub(super) fn source(&self, part: Part, clips: usize, samples: usize) -> String {
        part_source(&self.cfg, self.a, part, clips, samples)
    }

    /// The mean vertex position over the training set's ground truth, so no test statistic
    /// leaks into the FDDs.
    fn training_template(&self) -> Result<Vec<f32>> {
        let v3 = self.n_verts * 3;
        let mut template = vec![0.0f64; v3];
        let mut n_frames = 0usize;
        for &c in &self.data.split.train {
            let gt = self.decode(&self.data.faces[c], c)?;
            for frame in gt.chunks_exact(v3) {
                for (t, x) in template.iter_mut().zip(frame) {
                    *t += *x as f64;
                }
                n_frames += 1;
            }
        }
        Ok(template
            .iter()
            .map(|t| (t / n_frames.max(1) as f64) as f32)
            .collect())
    }
}

/// The split's test and unseen-voice parts that have clips, each cut to `max_clips`.
fn held_out_parts(
    cfg: &RunConfig,
    data: &Prepared,
    max_clips: Option<usize>,
) -> Result<Vec<(Part, Vec<usize>)>> {
    let mut parts = vec![
        (Part::Test, data.split.test.clone()),
        (Part::Unseen, data.split.unseen.clone()),
    ];
    for (_, clips) in &mut parts {
        if let Some(n) = max_clips {
            clips.truncate(n);
        }
    }
    parts.retain(|(_, clips)| !clips.is_empty());
    if parts.is_empty() {
        bail!(
            "{}: the {} split has no test clips",
            cfg.corpus.display(),
            cfg.split.name()
        );
    }
    Ok(parts)
}
