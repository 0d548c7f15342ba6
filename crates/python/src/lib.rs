//! `vqface` for Python (PyO3): the published metrics on NumPy arrays, the FLAME vertex layer
//! and a trained run's generator. Shapes and units are in the docstrings and in
//! `python/vqface/_vqface.pyi`; every error is a Python exception with the Rust message, and
//! the GIL is released while the model or the metrics run.

use std::path::PathBuf;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;
use vqface::baselines::{Baseline, BaselineKind};
use vqface::service::{Request, Source};

/// A library error as the Python exception a user expects: a missing file is
/// `FileNotFoundError`, anything else the caller gave is `ValueError`.
fn py_err(e: impl std::fmt::Display) -> PyErr {
    let msg = format!("{e:#}");
    if msg.contains("No such file or directory") || msg.contains("cannot open") {
        PyFileNotFoundError::new_err(msg)
    } else {
        PyValueError::new_err(msg)
    }
}

/// A float32 array of `rank` dimensions (the last ones given where `Some`), C-contiguous: its
/// shape and values.
fn array(
    a: &PyReadonlyArrayDyn<f32>,
    what: &str,
    dims: &[Option<usize>],
) -> PyResult<(Vec<usize>, Vec<f32>)> {
    let shape = a.shape().to_vec();
    let fits = shape.len() == dims.len()
        && shape
            .iter()
            .zip(dims)
            .all(|(s, d)| d.is_none_or(|d| *s == d));
    if !fits {
        let want: Vec<String> = dims
            .iter()
            .map(|d| d.map_or("N".into(), |d| d.to_string()))
            .collect();
        return Err(PyValueError::new_err(format!(
            "{what}: shape {shape:?}, expected ({})",
            want.join(", ")
        )));
    }
    let values = a
        .as_slice()
        .map(<[f32]>::to_vec)
        .unwrap_or_else(|_| a.as_array().iter().copied().collect());
    if let Some(i) = values.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}: non-finite value at flat index {i}"
        )));
    }
    Ok((shape, values))
}

/// One clip's metrics from the crate's [`metrics::Evaluator`]: the same code `eval` runs.
fn clip_metrics(
    gt: Vec<f32>,
    samples: Vec<Vec<f32>>,
    template: Vec<f32>,
    lips: Vec<usize>,
    upper: Vec<usize>,
    seed: u64,
) -> Result<(metrics::ClipMetrics, metrics::Report), metrics::MetricsError> {
    let mut ev = metrics::Evaluator::new(template, lips, upper, seed)?;
    let refs: Vec<&[f32]> = samples.iter().map(Vec::as_slice).collect();
    let clip = ev.add_clip(&gt, &refs)?;
    Ok((clip, ev.finish()?))
}

/// The inputs of one metric call, checked: `(T, V, 3)` ground truth, `(S, T, V, 3)` or
/// `(T, V, 3)` predictions, the vertex sets.
struct Inputs {
    gt: Vec<f32>,
    samples: Vec<Vec<f32>>,
    template: Vec<f32>,
    lips: Vec<usize>,
    upper: Vec<usize>,
}

fn inputs(
    gt: &PyReadonlyArrayDyn<f32>,
    pred: &PyReadonlyArrayDyn<f32>,
    many: bool,
    template: Option<&PyReadonlyArrayDyn<f32>>,
    lips: Option<Vec<usize>>,
    upper: Option<Vec<usize>>,
) -> PyResult<Inputs> {
    let (gs, g) = array(gt, "gt", &[None, None, Some(3)])?;
    let (t, v) = (gs[0], gs[1]);
    let dims: Vec<Option<usize>> = if many {
        vec![None, Some(t), Some(v), Some(3)]
    } else {
        vec![Some(t), Some(v), Some(3)]
    };
    let (ps, p) = array(pred, if many { "samples" } else { "pred" }, &dims)?;
    let s = if many { ps[0] } else { 1 };
    if s == 0 || t == 0 {
        return Err(PyValueError::new_err("no frames or no samples"));
    }
    let per = t * v * 3;
    let template = match template {
        Some(a) => array(a, "template", &[Some(v), Some(3)])?.1,
        None => g[..v * 3].to_vec(),
    };
    Ok(Inputs {
        gt: g,
        samples: p.chunks_exact(per).map(<[f32]>::to_vec).collect(),
        template,
        lips: lips.unwrap_or_else(|| vec![0]),
        upper: upper.unwrap_or_else(|| vec![0]),
    })
}

fn run(py: Python<'_>, i: Inputs, seed: u64) -> PyResult<(metrics::ClipMetrics, metrics::Report)> {
    py.detach(|| clip_metrics(i.gt, i.samples, i.template, i.lips, i.upper, seed))
        .map_err(py_err)
}

/// Mean vertex error (m): mean over frames and vertices of ‖gt − pred‖₂. `gt`, `pred`:
/// float32 `(T, V, 3)` in metres.
#[pyfunction]
fn mve(
    py: Python<'_>,
    gt: PyReadonlyArrayDyn<f32>,
    pred: PyReadonlyArrayDyn<f32>,
) -> PyResult<f64> {
    Ok(run(py, inputs(&gt, &pred, false, None, None, None)?, 0)?
        .0
        .mve)
}

/// Lip vertex error (m²): mean over frames of the max over `lips` of ‖gt − pred‖₂².
#[pyfunction]
fn lve(
    py: Python<'_>,
    gt: PyReadonlyArrayDyn<f32>,
    pred: PyReadonlyArrayDyn<f32>,
    lips: Vec<usize>,
) -> PyResult<f64> {
    Ok(
        run(py, inputs(&gt, &pred, false, None, Some(lips), None)?, 0)?
            .0
            .lve,
    )
}

/// Upper-face dynamics deviation. `variant="sequence"` (CodeTalker/ProbTalk3D, m²): mean over
/// `upper` of std over time of ‖x − template‖², ground truth minus prediction; `"pooled"`
/// (the paper's code, m): mean over `upper` vertices and coordinates of |std_gt − std_pred|
/// of (x − template) over frames. `template`: `(V, 3)`.
#[pyfunction]
#[pyo3(signature = (gt, pred, template, upper, variant="pooled"))]
fn fdd(
    py: Python<'_>,
    gt: PyReadonlyArrayDyn<f32>,
    pred: PyReadonlyArrayDyn<f32>,
    template: PyReadonlyArrayDyn<f32>,
    upper: Vec<usize>,
    variant: &str,
) -> PyResult<f64> {
    let i = inputs(&gt, &pred, false, Some(&template), None, Some(upper))?;
    let (clip, report) = run(py, i, 0)?;
    match variant {
        "pooled" => Ok(report.fdd_pooled),
        "sequence" => Ok(clip.fdd_sequence),
        v => Err(PyValueError::new_err(format!(
            "variant={v:?}: \"pooled\" or \"sequence\""
        ))),
    }
}

/// A metric of `samples` `(S, T, V, 3)` against `gt` on the lips: MEE or CE.
fn of_samples(
    py: Python<'_>,
    gt: PyReadonlyArrayDyn<f32>,
    samples: PyReadonlyArrayDyn<f32>,
    lips: Vec<usize>,
    pick: fn(&metrics::ClipMetrics) -> Option<f64>,
) -> PyResult<Option<f64>> {
    let i = inputs(&gt, &samples, true, None, Some(lips), None)?;
    Ok(pick(&run(py, i, 0)?.0))
}

/// Mean estimation error (m²): the LVE of the mean of `samples` `(S, T, V, 3)`.
#[pyfunction]
fn mee(
    py: Python<'_>,
    gt: PyReadonlyArrayDyn<f32>,
    samples: PyReadonlyArrayDyn<f32>,
    lips: Vec<usize>,
) -> PyResult<Option<f64>> {
    of_samples(py, gt, samples, lips, |c| c.mee)
}

/// Closest expectation (m²): the smallest LVE among `samples` `(S, T, V, 3)`.
#[pyfunction]
fn ce(
    py: Python<'_>,
    gt: PyReadonlyArrayDyn<f32>,
    samples: PyReadonlyArrayDyn<f32>,
    lips: Vec<usize>,
) -> PyResult<Option<f64>> {
    of_samples(py, gt, samples, lips, |c| c.ce)
}

/// Diversity (m): mean ‖a − b‖₂ over frames and vertices between the first and second half
/// of `samples` `(S ≥ 2, T, V, 3)` in a random order drawn from `seed` (eval's clip 0 stream).
#[pyfunction]
#[pyo3(signature = (samples, seed=0))]
fn diversity(py: Python<'_>, samples: PyReadonlyArrayDyn<f32>, seed: u64) -> PyResult<Option<f64>> {
    let (ss, s) = array(&samples, "samples", &[None, None, None, Some(3)])?;
    let per = ss[1] * ss[2] * 3;
    let gt = s[..per].to_vec();
    let template = gt[..ss[2] * 3].to_vec();
    let samples = s.chunks_exact(per.max(1)).map(<[f32]>::to_vec).collect();
    let i = Inputs {
        gt,
        samples,
        template,
        lips: vec![0],
        upper: vec![0],
    };
    Ok(run(py, i, seed)?.0.diversity)
}

/// Vertices `(…, T, V, 3)` of parameters `(…, T, 103)` on `model` with `shape`.
fn vertices_of<'py>(
    py: Python<'py>,
    model: &flame::FlameModel,
    params: PyReadonlyArrayDyn<f32>,
    shape: Option<PyReadonlyArrayDyn<f32>>,
) -> PyResult<Bound<'py, numpy::PyArrayDyn<f32>>> {
    let mut dims = vec![None; params.ndim().max(2)];
    dims[params.ndim().max(2) - 1] = Some(flame::FRAME_DIM);
    let (ps, p) = array(&params, "params", &dims)?;
    let s = match &shape {
        Some(a) => array(a, "shape", &[None])?.1,
        None => Vec::new(),
    };
    let v = py
        .detach(|| {
            flame::FlameLayer::new(model, &burn::tensor::Device::flex())
                .decode_sequence_host(&p, &s)
        })
        .map_err(py_err)?;
    let mut out: Vec<usize> = ps[..ps.len() - 1].to_vec();
    out.extend([model.n_verts, 3]);
    PyArray1::from_vec(py, v).reshape(out)
}

/// The FLAME vertex layer: the official FLAME 2020 `generic_model.pkl` / `.npz`, or the
/// synthetic head shipped with vqface (`path=None`). A [`Model`] is one too: its head.
#[pyclass(subclass)]
struct Flame {
    model: flame::FlameModel,
}

#[pymethods]
impl Flame {
    #[new]
    #[pyo3(signature = (path=None))]
    fn new(path: Option<PathBuf>) -> PyResult<Self> {
        let model = vqface::assets::load_flame(path.as_deref()).map_err(py_err)?;
        Ok(Self { model })
    }

    /// Vertices `(…, T, V, 3)` float32 in metres of `params` `(…, T, 103)` float32 (100
    /// expression coefficients, then the jaw's axis-angle in radians) and `shape` `(n ≤ 300,)`.
    #[pyo3(signature = (params, shape=None))]
    fn vertices<'py>(
        &self,
        py: Python<'py>,
        params: PyReadonlyArrayDyn<f32>,
        shape: Option<PyReadonlyArrayDyn<f32>>,
    ) -> PyResult<Bound<'py, numpy::PyArrayDyn<f32>>> {
        vertices_of(py, &self.model, params, shape)
    }

    /// Triangles `(F, 3)` of vertex indices.
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArrayDyn<u32>>> {
        let f: Vec<u32> = self.model.faces.iter().flatten().copied().collect();
        PyArray1::from_vec(py, f).reshape(vec![self.model.faces.len(), 3])
    }

    /// Number of vertices.
    #[getter]
    fn n_verts(&self) -> usize {
        self.model.n_verts
    }
}

/// The speech of `audio`: a file path (any format `cli generate` reads), or a float32 NumPy
/// array of samples `(N,)` or `(N, channels)` at `sample_rate` Hz, resampled to 16 kHz as a
/// file would be.
enum AudioArg<'py> {
    Samples(PyReadonlyArrayDyn<'py, f32>),
    Path(PathBuf),
}

impl<'py> AudioArg<'py> {
    /// Refuses anything else by name: another dtype, another type.
    fn of(audio: &Bound<'py, PyAny>) -> PyResult<Self> {
        if let Ok(a) = audio.extract::<PyReadonlyArrayDyn<'py, f32>>() {
            return Ok(AudioArg::Samples(a));
        }
        if let Ok(a) = audio.cast::<numpy::PyUntypedArray>() {
            return Err(PyValueError::new_err(format!(
                "audio: float32 samples, not {} (use audio.astype(numpy.float32))",
                a.dtype()
            )));
        }
        audio.extract::<PathBuf>().map(AudioArg::Path).map_err(|_| {
            PyValueError::new_err(format!(
                "audio: a file path or a float32 NumPy array, not {}",
                audio.get_type()
            ))
        })
    }
}

/// 16 kHz mono samples of `audio` and its name in errors.
fn speech_of(audio: AudioArg<'_>, sample_rate: Option<u32>) -> PyResult<(Vec<f32>, String)> {
    match (audio, sample_rate) {
        (AudioArg::Path(p), None) => {
            let a = speech::load_16k(&p).map_err(py_err)?;
            Ok((a.samples, p.display().to_string()))
        }
        (AudioArg::Path(p), Some(_)) => Err(PyValueError::new_err(format!(
            "{}: sample_rate is for an array of samples (a file names its own rate)",
            p.display()
        ))),
        (AudioArg::Samples(_), None) => Err(PyValueError::new_err(
            "audio: an array of samples needs sample_rate= (Hz)",
        )),
        (AudioArg::Samples(a), Some(rate)) => {
            let (shape, v) = match a.ndim() {
                1 => array(&a, "audio", &[None])?,
                _ => array(&a, "audio", &[None, None])?,
            };
            let channels = shape.get(1).copied().unwrap_or(1);
            if channels == 0 || rate == 0 {
                return Err(PyValueError::new_err(format!(
                    "audio: {channels} channels at {rate} Hz"
                )));
            }
            let s = speech::audio::resample_interleaved(&v, channels, rate, speech::SPEECH_RATE)
                .map_err(py_err)?;
            Ok((s, "audio".into()))
        }
    }
}

/// A trained run (`runs/NAME`, as `cli train` writes it), loaded once: its generator, its
/// encoders and the FLAME head (a `Flame` it extends: `.vertices`, `.faces`), and the
/// baselines beside it as they are asked for.
#[pyclass(extends = Flame)]
struct Model {
    service: vqface::service::Service,
    baselines: std::sync::Mutex<std::collections::HashMap<BaselineKind, Arc<Baseline>>>,
}

impl Model {
    /// Baseline `name` beside the run, loaded on first use.
    fn baseline(&self, py: Python<'_>, name: &str, samples: usize) -> PyResult<Arc<Baseline>> {
        let kind: BaselineKind = name.parse().map_err(py_err)?;
        kind.check_samples(samples).map_err(py_err)?;
        let mut cache = self
            .baselines
            .lock()
            .map_err(|_| PyValueError::new_err("the baseline cache was poisoned"))?;
        if let Some(m) = cache.get(&kind) {
            return Ok(m.clone());
        }
        let m = Arc::new(
            py.detach(|| self.service.baseline(kind, samples))
                .map_err(py_err)?,
        );
        cache.insert(kind, m.clone());
        Ok(m)
    }
}

/// `Model.generate`'s keyword arguments, each with its default. They are read from `**kwargs`
/// (its `text_signature` shows them to `help()`), so that the method needs no more Rust
/// parameters than it has positional ones; an unknown keyword is a `TypeError`, as Python's.
struct GenerateOptions {
    sample_rate: Option<u32>,
    subject: Option<String>,
    samples: usize,
    seed: u64,
    baseline: Option<String>,
    emotion: Option<String>,
}

impl GenerateOptions {
    fn from_kwargs(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut o = Self {
            sample_rate: None,
            subject: None,
            samples: 1,
            seed: 0,
            baseline: None,
            emotion: None,
        };
        let Some(kwargs) = kwargs else { return Ok(o) };
        for (key, value) in kwargs.iter() {
            let key: String = key.extract()?;
            let named = |e: PyErr| PyTypeError::new_err(format!("generate() argument {key}: {e}"));
            match key.as_str() {
                "sample_rate" => o.sample_rate = value.extract().map_err(named)?,
                "subject" => o.subject = value.extract().map_err(named)?,
                "samples" => o.samples = value.extract().map_err(named)?,
                "seed" => o.seed = value.extract().map_err(named)?,
                "baseline" => o.baseline = value.extract().map_err(named)?,
                "emotion" => o.emotion = value.extract().map_err(named)?,
                _ => {
                    return Err(PyTypeError::new_err(format!(
                        "generate() got an unexpected keyword argument '{key}'"
                    )));
                }
            }
        }
        Ok(o)
    }
}

#[pymethods]
impl Model {
    /// Opens the run folder `run_dir` and loads its generator and encoders; `flame`: the FLAME
    /// model of `.vertices` (default: the synthetic head shipped with vqface).
    #[staticmethod]
    #[pyo3(signature = (run_dir, flame=None))]
    fn load(py: Python<'_>, run_dir: PathBuf, flame: Option<PathBuf>) -> PyResult<Py<Self>> {
        let (service, head) = py
            .detach(|| -> vqface::Result<_> {
                let w = vqface::service::Windowing::default();
                let service = vqface::service::Service::load(&run_dir, w)?;
                Ok((service, vqface::assets::load_flame(flame.as_deref())?))
            })
            .map_err(py_err)?;
        let model = Self {
            service,
            baselines: Default::default(),
        };
        Py::new(
            py,
            PyClassInitializer::from(Flame { model: head }).add_subclass(model),
        )
    }

    /// Face parameters `(samples, T, 103)` float32 at 25 fps for the speech `audio` (a file
    /// path, or float32 samples `(N,)`/`(N, channels)` at `sample_rate` Hz) and the emotion
    /// sentence `text` (or keys `["A man feels calm.@0", …]`): exactly what `cli generate
    /// --audio AUDIO --text TEXT --subject SUBJECT --samples S --seed SEED [--baseline NAME
    /// --emotion LABEL]` writes to `params.npy`. `baseline`: a Table 1 baseline trained beside
    /// the run (`faceformer`, `codetalker`, `codetalker-nd`, `b-facediffuser`, `facediffuser`,
    /// `probtalk3d`); `emotion`: an
    /// emotion-conditioned baseline's label `NAME` or `NAME:LEVEL`.
    #[pyo3(
        signature = (audio, text, **options),
        text_signature = "(self, audio, text, *, sample_rate=None, subject=None, samples=1, seed=0, baseline=None, emotion=None)"
    )]
    fn generate<'py>(
        &self,
        audio: &Bound<'py, PyAny>,
        text: Vec<String>,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, numpy::PyArrayDyn<f32>>> {
        let py = audio.py();
        let GenerateOptions {
            sample_rate,
            subject,
            samples,
            seed,
            baseline,
            emotion,
        } = GenerateOptions::from_kwargs(options)?;
        if emotion.is_some() && baseline.is_none() {
            return Err(PyValueError::new_err(
                "emotion= is the label of an emotion-conditioned baseline (facediffuser, \
                 probtalk3d); vqface reads the emotion from the sentence (text=)",
            ));
        }
        let texts = vqface::service::KeyedText::parse_all(&text).map_err(py_err)?;
        let (speech, name) = speech_of(AudioArg::of(audio)?, sample_rate)?;
        let model = match &baseline {
            Some(b) => Some(self.baseline(py, b, samples)?),
            None => None,
        };
        let g = py
            .detach(|| -> vqface::Result<_> {
                let source = match &model {
                    Some(m) => Source::baseline(m, emotion.as_deref(), &texts, samples)?,
                    None => Source::Vqface,
                };
                let checked = self.service.check(Request {
                    audio: speech::Samples::Memory(&speech),
                    audio_name: &name,
                    texts: &texts,
                    subject: subject.as_deref(),
                    samples,
                    seed,
                    cached: true,
                    strict_subject: false,
                })?;
                self.service.generate(&checked, &source)
            })
            .map_err(py_err)?;
        let n = g.samples.len();
        PyArray1::from_vec(py, g.samples.concat()).reshape(vec![n, g.frames, flame::FRAME_DIM])
    }

    /// The run folder.
    #[getter]
    fn run_dir(&self) -> PathBuf {
        self.service.run.clone()
    }
}

/// The compiled part of the `vqface` package.
#[pymodule]
fn _vqface(m: &Bound<'_, PyModule>) -> PyResult<()> {
    for f in [
        wrap_pyfunction!(mve, m)?,
        wrap_pyfunction!(lve, m)?,
        wrap_pyfunction!(fdd, m)?,
        wrap_pyfunction!(mee, m)?,
        wrap_pyfunction!(ce, m)?,
        wrap_pyfunction!(diversity, m)?,
    ] {
        m.add_function(f)?;
    }
    m.add_class::<Flame>()?;
    m.add_class::<Model>()?;
    Ok(())
}
