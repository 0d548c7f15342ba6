//! The model's threads: each loads the run once and takes jobs from one bounded queue, so
//! requests share a loaded model and a flood of requests waits in (or is refused by) the
//! queue instead of growing memory.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use flame::FlameModel;
use tokio::sync::oneshot;
use vqface::baselines::{Baseline, BaselineKind};
use vqface::live::{Frames, Session};
use vqface::service::{KeyedText, Request, Service, Source};

use crate::ApiError;

/// What an offline generation asks for (the query of `POST /v1/generate`).
#[derive(Debug, Clone)]
pub struct GenerateJob {
    pub audio: Vec<u8>,
    pub query: GenerateQuery,
    pub deadline: Instant,
    pub max_audio_s: f64,
    /// The largest answer in bytes (`--max-response-mib`).
    pub max_response: usize,
}

/// What `POST /v1/generate` asks for, checked (`api::parse_query`).
#[derive(Debug, Clone)]
pub struct GenerateQuery {
    pub texts: Vec<KeyedText>,
    pub subject: Option<String>,
    pub samples: usize,
    pub seed: u64,
    pub format: Format,
    pub verts: bool,
    /// A Table 1 baseline trained beside the run instead of vqface, with an optional
    /// emotion label for the emotion-conditioned ones (as `generate --baseline --emotion`).
    pub baseline: Option<BaselineKind>,
    pub emotion: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Npy,
    Glb,
    Json,
}

/// A response body with its content type.
pub struct Output {
    pub content_type: &'static str,
    pub body: Vec<u8>,
    pub frames: usize,
}

pub struct StreamStart {
    pub texts: Vec<KeyedText>,
    pub subject: Option<String>,
    pub seed: u64,
}

/// A stream push's answer: the session back, and the frames that became final with their
/// blendshape weights (when the server has targets).
pub type Pushed = (
    Box<Session>,
    Result<(Frames, Option<Vec<Vec<f32>>>), ApiError>,
);

pub enum Job {
    Generate(Box<GenerateJob>, oneshot::Sender<Result<Output, ApiError>>),
    StreamStart(StreamStart, oneshot::Sender<Result<Box<Session>, ApiError>>),
    StreamPush {
        session: Box<Session>,
        samples: Vec<f32>,
        end: bool,
        reply: oneshot::Sender<Pushed>,
    },
    /// The neutral rig (`GET /v1/rig.glb`).
    Rig(oneshot::Sender<Result<Output, ApiError>>),
}

/// The sending side of the queue.
#[derive(Clone)]
pub struct Queue {
    tx: SyncSender<Job>,
}

impl Queue {
    /// Queues a job; `Err(job)` when the queue is full.
    pub fn try_send(&self, job: Job) -> Result<(), Job> {
        self.tx.try_send(job).map_err(|e| match e {
            TrySendError::Full(j) | TrySendError::Disconnected(j) => j,
        })
    }
}

/// What every worker loads.
#[derive(Debug, Clone)]
pub struct ModelSpec {
    pub run: PathBuf,
    pub flame: Option<PathBuf>,
    pub windowing: vqface::service::Windowing,
    pub stream_window: usize,
    pub stream_overlap: usize,
    pub max_stream_samples: usize,
    pub targets: Option<PathBuf>,
}

/// Starts `workers` threads; returns the queue once every worker has loaded the run (or the
/// first load error).
pub fn start(spec: &ModelSpec, workers: usize, queue: usize) -> vqface::Result<Queue> {
    if workers == 0 {
        return Err(vqface::Error::msg("no worker to start: at least one"));
    }
    let (tx, rx) = std::sync::mpsc::sync_channel::<Job>(queue);
    let rx = Arc::new(Mutex::new(rx));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    for i in 0..workers {
        let (spec, rx, ready) = (spec.clone(), rx.clone(), ready_tx.clone());
        std::thread::Builder::new()
            .name(format!("vqface-worker-{i}"))
            .spawn(move || match Worker::load(&spec) {
                Ok(w) => {
                    let _ = ready.send(Ok(()));
                    w.run(&rx);
                }
                Err(e) => {
                    let _ = ready.send(Err(e));
                }
            })
            .map_err(|e| vqface::Error::msg(format!("starting a worker thread: {e}")))?;
    }
    drop(ready_tx);
    for _ in 0..workers {
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(vqface::Error::msg("a worker thread died while loading")),
        }
    }
    Ok(Queue { tx })
}

struct Worker {
    service: Service,
    /// The same run with the streaming windowing.
    stream_service: Service,
    model: FlameModel,
    max_stream_samples: usize,
    blendshapes: Option<(retarget::Targets, retarget::Solver)>,
    /// Baselines loaded on first use (a worker owns its thread: no locking).
    baselines: std::cell::RefCell<std::collections::HashMap<BaselineKind, std::rc::Rc<Baseline>>>,
}

impl Worker {
    fn load(spec: &ModelSpec) -> vqface::Result<Self> {
        let model = vqface::assets::load_flame(spec.flame.as_deref())?;
        let blendshapes = match &spec.targets {
            Some(p) => {
                let t = vqface::assets::load_targets(p, &model)?;
                let solver = retarget::Solver::new(&t, 0.0);
                Some((t, solver))
            }
            None => None,
        };
        // The run and its encoders load once; the streaming windowing shares them.
        let service = Service::load(&spec.run, spec.windowing)?;
        let stream_service = service.windowed(spec.stream_window, spec.stream_overlap)?;
        Ok(Self {
            service,
            stream_service,
            model,
            max_stream_samples: spec.max_stream_samples,
            blendshapes,
            baselines: Default::default(),
        })
    }

    /// Blendshape weights of `(frames, 103)` parameters, when the server has targets.
    fn blendshapes(
        &self,
        params: &[f32],
        device: &burn::tensor::Device,
    ) -> Result<Option<Vec<Vec<f32>>>, ApiError> {
        let Some((t, solver)) = &self.blendshapes else {
            return Ok(None);
        };
        if params.is_empty() {
            return Ok(Some(Vec::new()));
        }
        let shape = vqface::assets::zero_shape(&self.model);
        let verts = flame::FlameLayer::new(&self.model, device)
            .decode_sequence_host(params, &shape)
            .map_err(ApiError::internal)?;
        let solved = solver
            .solve_sequence(t, &verts, corpus::FPS as f64)
            .map_err(ApiError::internal)?;
        Ok(Some(solved.weights))
    }

    fn run(&self, rx: &Mutex<Receiver<Job>>) {
        loop {
            let job = match rx.lock() {
                Ok(r) => match r.recv() {
                    Ok(j) => j,
                    Err(_) => return,
                },
                Err(_) => return,
            };
            // A job must never take the worker down: a panic becomes a 500 for that job.
            let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.handle(job)));
        }
    }

    fn handle(&self, job: Job) {
        match job {
            Job::Generate(g, reply) => {
                if reply.is_closed() {
                    return;
                }
                let r = if Instant::now() > g.deadline {
                    Err(ApiError::timeout())
                } else {
                    caught(|| self.generate(&g))
                };
                let _ = reply.send(r);
            }
            Job::StreamStart(s, reply) => {
                let r = caught(|| {
                    let ids = self
                        .stream_service
                        .identity(s.subject.as_deref(), true)
                        .map_err(ApiError::bad)?;
                    let condition = self
                        .stream_service
                        .condition(&s.texts)
                        .map_err(ApiError::bad)?;
                    Session::new(
                        &self.stream_service,
                        &ids,
                        &condition,
                        s.seed,
                        self.max_stream_samples,
                    )
                    .map(Box::new)
                    .map_err(ApiError::bad)
                });
                let _ = reply.send(r);
            }
            Job::StreamPush {
                mut session,
                samples,
                end,
                reply,
            } => {
                let r = caught(|| {
                    let frames = session
                        .push(&self.stream_service, &samples, end)
                        .map_err(ApiError::bad)?;
                    vqface::service::check_finite(&frames.params, &self.stream_service.run)
                        .map_err(ApiError::internal)?;
                    let b = self.blendshapes(&frames.params, &self.stream_service.device)?;
                    Ok((frames, b))
                });
                let _ = reply.send((session, r));
            }
            Job::Rig(reply) => {
                let r = caught(|| {
                    let shape = vqface::assets::zero_shape(&self.model);
                    let zeros = vec![0.0; corpus::FRAME_DIM];
                    let body = vqface::assets::rig_glb(&self.model, &shape, &zeros, 1, None)
                        .map_err(ApiError::internal)?;
                    Ok(Output {
                        content_type: "model/gltf-binary",
                        body,
                        frames: 1,
                    })
                });
                let _ = reply.send(r);
            }
        }
    }

    /// Baseline `kind` of the run, loaded once per worker; a baseline not trained beside the
    /// run is the client's error.
    fn baseline(
        &self,
        kind: BaselineKind,
        samples: usize,
    ) -> Result<std::rc::Rc<Baseline>, ApiError> {
        kind.check_samples(samples).map_err(ApiError::bad)?;
        if let Some(m) = self.baselines.borrow().get(&kind) {
            return Ok(m.clone());
        }
        let m = std::rc::Rc::new(
            self.service
                .baseline(kind, samples)
                .map_err(ApiError::bad)?,
        );
        self.baselines.borrow_mut().insert(kind, m.clone());
        Ok(m)
    }

    fn generate(&self, g: &GenerateJob) -> Result<Output, ApiError> {
        let s = &self.service;
        let q = &g.query;
        let audio = decode_upload(&g.audio)?;
        let seconds = audio.len() as f64 / speech::SPEECH_RATE as f64;
        if seconds > g.max_audio_s {
            return Err(ApiError::new(
                axum::http::StatusCode::PAYLOAD_TOO_LARGE,
                format!(
                    "{seconds:.1} s of audio: at most {} s (--max-audio-s)",
                    g.max_audio_s
                ),
            ));
        }
        let frames = Service::check_audio(audio.len(), "the audio").map_err(ApiError::bad)?;
        self.check_answer_size(q, frames, g.max_response)?;
        let baseline = (q.baseline)
            .map(|kind| self.baseline(kind, q.samples))
            .transpose()?;
        let source = match &baseline {
            Some(m) => Source::baseline(m, q.emotion.as_deref(), &q.texts, q.samples)
                .map_err(ApiError::bad)?,
            None => Source::Vqface,
        };
        let checked = s
            .check(Request {
                audio: speech::Samples::Memory(&audio),
                audio_name: "the audio",
                texts: &q.texts,
                subject: q.subject.as_deref(),
                samples: q.samples,
                seed: q.seed,
                cached: false,
                strict_subject: true,
            })
            .map_err(ApiError::bad)?;
        let samples = s
            .generate(&checked, &source)
            .map_err(ApiError::internal)?
            .samples;
        let shape = vqface::assets::zero_shape(&self.model);
        let body = match q.format {
            Format::Npy => {
                let mut out = Vec::new();
                formats::npy::NpyArray::from_f32(
                    vec![q.samples, frames, corpus::FRAME_DIM],
                    samples.concat(),
                )
                .write_to(&mut out)
                .map_err(ApiError::internal)?;
                out
            }
            Format::Glb => vqface::assets::rig_glb(&self.model, &shape, &samples[0], frames, None)
                .map_err(ApiError::internal)?,
            Format::Json => self.json_answer(q, &samples, frames, &shape)?,
        };
        Ok(Output {
            content_type: match q.format {
                Format::Npy => "application/octet-stream",
                Format::Glb => "model/gltf-binary",
                Format::Json => "application/json",
            },
            body,
            frames,
        })
    }
}

/// Bytes one number takes at most in a JSON answer (`-1.2345678e-12,`).
const JSON_NUMBER_BYTES: usize = 16;

/// Rows of `width` numbers, serialised as nested arrays straight from the slice (a
/// `serde_json::Value` of them took about 32 bytes a number, 2.5 GB for one answer).
struct Rows<'a>(&'a [f32], usize);

impl serde::Serialize for Rows<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.chunks_exact(self.1.max(1)))
    }
}

#[derive(serde::Serialize)]
struct JsonAnswer<'a> {
    fps: u32,
    frames: usize,
    samples: usize,
    seed: u64,
    params: Vec<Rows<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    verts: Option<Rows<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    blendshapes: Option<serde_json::Value>,
}

impl Worker {
    /// Refuses, before any work, an answer larger than `max` bytes: its numbers at their
    /// widest (the vertices of `verts=1` grow with the audio: 110 s answered 836 MB).
    fn check_answer_size(
        &self,
        q: &GenerateQuery,
        frames: usize,
        max: usize,
    ) -> Result<(), ApiError> {
        let params = q.samples * frames * corpus::FRAME_DIM;
        let (numbers, per) = match q.format {
            Format::Npy => (params, 4),
            Format::Glb => (frames * (corpus::FRAME_DIM + 8), 4),
            Format::Json if q.verts => {
                (params + frames * self.model.n_verts * 3, JSON_NUMBER_BYTES)
            }
            Format::Json => (params, JSON_NUMBER_BYTES),
        };
        let bytes = numbers.saturating_mul(per);
        if bytes > max {
            return Err(ApiError::new(
                axum::http::StatusCode::PAYLOAD_TOO_LARGE,
                format!(
                    "the answer would take up to {:.0} MiB ({frames} frames{}), over the \
                     server's {:.0} MiB (--max-response-mib): send shorter audio{}",
                    bytes as f64 / (1 << 20) as f64,
                    if q.verts { " of vertices" } else { "" },
                    max as f64 / (1 << 20) as f64,
                    if q.verts {
                        ", or leave out verts=1 (the parameters decode to them)"
                    } else {
                        ""
                    }
                ),
            ));
        }
        Ok(())
    }

    /// The `format=json` answer, written straight from the numbers.
    fn json_answer(
        &self,
        q: &GenerateQuery,
        samples: &[Vec<f32>],
        frames: usize,
        shape: &[f32],
    ) -> Result<Vec<u8>, ApiError> {
        let s = &self.service;
        let verts = if q.verts {
            let layer = flame::FlameLayer::new(&self.model, &s.device);
            Some(
                layer
                    .decode_sequence_host(&samples[0], shape)
                    .map_err(ApiError::internal)?,
            )
        } else {
            None
        };
        let blendshapes = self.blendshapes(&samples[0], &s.device)?.map(|w| {
            let names = self.blendshapes.as_ref().map(|(t, _)| t.names.clone());
            serde_json::json!({"names": names, "weights": w})
        });
        let answer = JsonAnswer {
            fps: corpus::FPS,
            frames,
            samples: q.samples,
            seed: q.seed,
            params: samples.iter().map(|p| Rows(p, corpus::FRAME_DIM)).collect(),
            verts: verts.as_deref().map(|v| Rows(v, v.len() / frames.max(1))),
            blendshapes,
        };
        serde_json::to_vec(&answer).map_err(ApiError::internal)
    }
}

fn caught<T>(f: impl FnOnce() -> Result<T, ApiError>) -> Result<T, ApiError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .unwrap_or_else(|_| Err(ApiError::internal("the generator failed on this input")))
}

/// An uploaded audio file → 16 kHz mono, through the same decoder as `cli generate`.
pub fn decode_upload(bytes: &[u8]) -> Result<Vec<f32>, ApiError> {
    if bytes.is_empty() {
        return Err(ApiError::bad(
            "the request body is empty: send an audio file",
        ));
    }
    let dir = tempfile::tempdir().map_err(ApiError::internal)?;
    let path = dir
        .path()
        .join(format!("upload.{}", audio::sniff_extension(bytes)));
    std::fs::write(&path, bytes).map_err(ApiError::internal)?;
    let audio = speech::load_16k(&path).map_err(|e| {
        ApiError::bad(
            e.to_string()
                .replace(&path.display().to_string(), "the uploaded audio"),
        )
    })?;
    Ok(audio.samples)
}
