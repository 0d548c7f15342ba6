//! A trained baseline loaded for `eval` and `generate`, and its generation.

use super::*;

/// A trained baseline's model, in evaluation mode (one is loaded per baseline: the variants'
/// sizes do not matter).
#[allow(clippy::large_enum_variant)]
pub(super) enum Model {
    FaceFormer(FaceFormer),
    CodeTalker(MotionPrior, CodeTalker),
    FaceDiffuser(FaceDiffuser, FaceDiffuserConfig),
    ProbTalk3D(MotionPrior, ProbTalk3D, ProbTalk3DConfig),
}

/// CodeTalker-ND's temperature over squared distances for codes of 64 values (§2.7 item 7);
/// narrower codes (`quick`'s 8) get it in proportion, the sum of squares having fewer terms
/// (as ProbTalk3D's τ per code value).
pub const CODETALKER_ND_TAU: f64 = 2.0;

/// What a baseline's generations are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// The 103 FLAME parameters per frame.
    Params,
    /// Vertex offsets from the neutral face, `3V` per frame.
    Offsets,
}

/// A trained baseline of a run, loaded once; the reference evaluates the last epoch.
pub struct Baseline {
    pub kind: BaselineKind,
    pub space: Space,
    pub(super) model: Model,
    pub(super) speech_dim: usize,
    pub(super) cond_dim: usize,
    /// Outputs are multiplied by this (the training motion's scale; 1 when not scaled).
    pub(super) scale: f32,
    pub(super) device: Device,
}

pub(super) fn read_config<T: serde::de::DeserializeOwned>(
    dir: &Path,
    key: &str,
    what: &str,
) -> Result<T> {
    let path = dir.join("config.json");
    let saved: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&path)
            .with_context(|| format!("{}: {what} is not trained", dir.display()))?,
    )
    .with_context(|| path.display().to_string())?;
    serde_json::from_value(saved[key].clone())
        .with_context(|| format!("{}: not a {what} config", path.display()))
}

/// The model of baseline `kind` in folder `d` (its config.json and last checkpoint; a
/// prior's in `stage1/`), with the speech width and condition width it was trained with.
pub(super) fn load_model(
    kind: BaselineKind,
    d: &Path,
    device: &Device,
) -> Result<(Model, usize, usize)> {
    let what = kind.display_name();
    let last = d.join("last.bpk");
    fn load<M: Module>(m: M, path: &Path, what: &str) -> Result<M> {
        load_module(path, m).with_context(|| format!("loading {what} from {}", path.display()))
    }
    let prior_last = d.join("stage1").join("last.bpk");
    Ok(match kind {
        BaselineKind::FaceFormer => {
            let c: FaceFormerConfig = read_config(d, kind.name(), what)?;
            let m = load_faceformer(&last, &c, device)
                .with_context(|| format!("loading {what} from {}", last.display()))?;
            (Model::FaceFormer(m.valid()), c.speech_dim, c.n_ids.max(1))
        }
        BaselineKind::CodeTalker | BaselineKind::CodeTalkerNd => {
            let c: CodeTalkerConfig = read_config(d, kind.config_key(), what)?;
            let prior = load(c.prior.init(device), &prior_last, what)?;
            let m = load(c.init(device), &last, what)?;
            let model = Model::CodeTalker(prior.valid(), m.valid());
            (model, c.speech_dim, c.n_ids.max(1))
        }
        BaselineKind::BFaceDiffuser | BaselineKind::FaceDiffuser => {
            let c: FaceDiffuserConfig = read_config(d, kind.config_key(), what)?;
            let m = load(c.init(device), &last, what)?;
            let (s, n) = (c.speech_dim, c.style_dim);
            (Model::FaceDiffuser(m.valid(), c), s, n)
        }
        BaselineKind::ProbTalk3D => {
            let c: ProbTalk3DConfig = read_config(d, kind.name(), what)?;
            let prior = load(c.prior.init(device), &prior_last, what)?;
            let m = load(c.init(device), &last, what)?;
            let (s, n) = (c.speech_dim, c.style_dim);
            (Model::ProbTalk3D(prior.valid(), m.valid(), c), s, n)
        }
    })
}

impl Baseline {
    /// Loads baseline `kind` in `space` of `run`, trained from `seed` ([`seeded_dir`]),
    /// checking it takes `speech_dim`-wide features (the run's). The sizes come from its
    /// config.json, whatever the preset was.
    pub fn load(
        run: &Path,
        (kind, space, seed): (BaselineKind, Space, Option<u64>),
        speech_dim: usize,
        device: &Device,
    ) -> Result<Self> {
        check_space(kind, space)?;
        let d = seeded_dir(run, kind, space, seed);
        let what = kind.display_name();
        if !d.join("config.json").is_file() {
            bail!(
                "{}: {what} is not trained beside this run; `cli train --model {kind} --space \
                 {} --beside {}` trains it (as does `cli eval --table1 --baselines`)",
                d.display(),
                space.name(),
                run.display()
            );
        }
        let (model, trained_speech, cond_dim) = load_model(kind, &d, device)?;
        if trained_speech != speech_dim {
            bail!(
                "{}: {what} was trained on {trained_speech}-d speech features, the run gives {speech_dim}",
                d.display()
            );
        }
        let scale = if scales_motion(kind, space) {
            read_scale(&d).with_context(|| {
                format!(
                    "{}: no valid {SCALE_FILE} (the motion scale it was trained with)",
                    d.display()
                )
            })?
        } else {
            1.0
        };
        Ok(Self {
            kind,
            space,
            model,
            speech_dim,
            cond_dim,
            scale,
            device: device.clone(),
        })
    }

    pub fn stochastic(&self) -> bool {
        self.kind.stochastic()
    }

    pub fn output(&self) -> Output {
        if self.space == Space::Vertices {
            Output::Offsets
        } else {
            Output::Params
        }
    }

    /// `samples` motions `(frames, ·)` for speech features `(S ≥ frames, speech_dim)` and the
    /// clip's condition ([`condition`]): 103 parameters per frame, or vertex offsets from the
    /// neutral face ([`Baseline::output`]). Deterministic models give one and ignore `seed`.
    pub fn generate(
        &self,
        speech: &[f32],
        frames: usize,
        cond: &[f32],
        samples: usize,
        seed: u64,
    ) -> Result<Vec<Vec<f32>>> {
        let dim = self.speech_dim;
        if frames == 0 || speech.len() < frames * dim {
            bail!(
                "{}: {} speech values for {frames} frames of {dim}",
                self.kind.display_name(),
                speech.len()
            );
        }
        let s = speech.len() / dim;
        let speech = Tensor::<3>::from_data(
            TensorData::new(speech[..s * dim].to_vec(), [1, s, dim]),
            &self.device,
        );
        let mut cond = cond.to_vec();
        cond.resize(self.cond_dim, 0.0);
        let cond = Tensor::<2>::from_data(TensorData::new(cond, [1, self.cond_dim]), &self.device);
        let out = match &self.model {
            Model::FaceFormer(m) => vec![m.generate(speech, cond, frames)],
            Model::CodeTalker(prior, m) if self.kind == BaselineKind::CodeTalkerNd => {
                let tau = CODETALKER_ND_TAU * prior.quantizer.width() as f64 / 64.0;
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                (0..samples.max(1))
                    .map(|_| {
                        let inputs = (speech.clone(), cond.clone());
                        vqvae2::host(m.generate_sampled(prior, inputs, frames, tau, &mut rng))
                    })
                    .collect()
            }
            Model::CodeTalker(prior, m) => {
                vec![vqvae2::host(m.generate(prior, speech, cond, frames))]
            }
            Model::FaceDiffuser(m, c) => {
                m.generate(c.sampler, speech, cond, frames, samples.max(1), seed)
            }
            Model::ProbTalk3D(prior, m, c) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                (0..samples.max(1))
                    .map(|_| {
                        let scaled = vqvae2::host(m.generate(
                            prior,
                            speech.clone(),
                            cond.clone(),
                            frames,
                            c.tau,
                            Some(&mut rng),
                        ));
                        c.params.unscale(&scaled)
                    })
                    .collect()
            }
        };
        Ok(if self.scale == 1.0 {
            out
        } else {
            out.into_iter()
                .map(|m| m.into_iter().map(|x| x * self.scale).collect())
                .collect()
        })
    }
}
