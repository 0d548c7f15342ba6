//! vqface live: an HTTP + WebSocket server over a trained run (axum on tokio) and the browser
//! studio it serves at `/`.
//!
//! - `POST /v1/generate?text=…&subject=…&samples=1&seed=0&format=npy|glb|json[&verts=1]`:
//!   the audio file as the body; the same numbers as `cli generate` for the same inputs.
//! - `GET /v1/stream` (WebSocket): a JSON start message, PCM16 mono binary messages, then
//!   `{"end": true}`; face frames come back as soon as they are final ([`vqface::live`]).
//! - `GET /v1/health`, `GET /v1/info`, `GET /v1/rig.glb` (the neutral rig for live playback).
//!
//! The run loads once per worker thread; every request is a job on one bounded queue (503
//! with `Retry-After` when it is full), with a body limit, an audio-length limit and a
//! timeout, and every bad input gets a JSON error naming the problem.

mod api;
mod studio;
pub mod worker;
mod ws;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

pub use worker::{Format, ModelSpec};

/// How the server runs (`cli serve`'s flags are converted into one); [`Config::for_run`]
/// gives the defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub run: vqface::run::RunChoice,
    /// Address to listen on; localhost unless told otherwise.
    pub addr: SocketAddr,
    /// FLAME model for .glb / vertices (default: the synthetic head in data/).
    pub flame: Option<PathBuf>,
    /// Model threads, each with its own copy of the run (each already uses every core).
    pub workers: usize,
    /// Jobs waiting beyond the running ones before requests get 503.
    pub queue: usize,
    /// Largest request body in bytes.
    pub max_body: usize,
    /// Longest audio, offline or streamed, in seconds.
    pub max_audio_s: f64,
    /// Seconds a request may wait and run before 504.
    pub timeout_s: f64,
    /// Seconds a client may take to send a request's headers, and again its body, before
    /// the connection is closed (headers) or answered 408 (body): a client that sends a few
    /// bytes and stops holds nothing for long.
    pub body_timeout_s: f64,
    /// Seconds a WebSocket stream may stay silent (no message while the server waits for
    /// one) before it is closed with an error.
    pub idle_timeout_s: f64,
    /// Request bodies read at once (each up to --max-body); more get 503 once their body
    /// has been read and discarded.
    pub max_uploads: usize,
    /// WebSocket streams open at once; more are closed at once with code 1013 and a reason.
    pub max_streams: usize,
    /// Largest answer in MiB: `format=json&verts=1` grows with the audio (110 s answered
    /// 836 MB); larger answers are refused with 413 before they are made.
    pub max_response_mib: usize,
    /// TCP connections open at once; more are closed on arrival.
    pub max_connections: usize,
    /// Offline windowing (as `cli generate`).
    pub windowing: vqface::service::Windowing,
    /// Streaming windowing: the look-ahead is between overlap + 3 and window + 2 frames.
    pub stream_window: usize,
    pub stream_overlap: usize,
    /// A rig's blendshape targets (OBJ folder or .glb, the FLAME model's topology): JSON
    /// answers and streamed frames then carry its weights.
    pub targets: Option<PathBuf>,
    /// Also drive Unreal's Live Link from every WebSocket stream (and so the studio's live
    /// mode): the ARKit weights of --targets, UDP to HOST:PORT in the Live Link Face app's
    /// format (docs/livelink.md), each frame as soon as it is final.
    pub livelink: Option<String>,
    pub livelink_subject: String,
    pub livelink_device_id: String,
    /// Live Link frame rate: 30 or 60.
    pub livelink_fps: u32,
}

/// Most model threads `serve` starts: each holds its own copy of the run.
pub const MAX_WORKERS: usize = 64;
/// Smallest `--max-body`: a WAV header's 44 bytes (no audio file is smaller).
pub const MIN_BODY: usize = 44;
/// Most uploads, streams or connections the limits may allow.
pub const MAX_SLOTS: usize = 100_000;
/// Longest `--timeout-s`: a day.
pub const MAX_TIMEOUT_S: f64 = 86_400.0;

impl Config {
    /// Refuses limits under which nothing could be served (or starting would exhaust
    /// memory), naming the flag.
    pub fn check(&self) -> vqface::Result<()> {
        let positive = |x: f64| x > 0.0 && x.is_finite();
        let fail = |m: String| Err(vqface::Error::msg(m));
        if !positive(self.max_audio_s) {
            return fail(format!(
                "--max-audio-s {}: a positive number of seconds",
                self.max_audio_s
            ));
        }
        if !(positive(self.timeout_s) && self.timeout_s <= MAX_TIMEOUT_S) {
            return fail(format!(
                "--timeout-s {}: more than 0 and at most {MAX_TIMEOUT_S} seconds",
                self.timeout_s
            ));
        }
        if !(1..=MAX_WORKERS).contains(&self.workers) {
            return fail(format!(
                "--workers {}: 1 to {MAX_WORKERS} (each holds a copy of the run)",
                self.workers
            ));
        }
        if self.max_body < MIN_BODY {
            return fail(format!(
                "--max-body {}: at least {MIN_BODY} bytes",
                self.max_body
            ));
        }
        for (flag, v) in [
            ("--body-timeout-s", self.body_timeout_s),
            ("--idle-timeout-s", self.idle_timeout_s),
        ] {
            if !(positive(v) && v <= MAX_TIMEOUT_S) {
                return fail(format!(
                    "{flag} {v}: more than 0 and at most {MAX_TIMEOUT_S} seconds"
                ));
            }
        }
        for (flag, v, max) in [
            ("--max-uploads", self.max_uploads, MAX_SLOTS),
            ("--max-streams", self.max_streams, MAX_SLOTS),
            ("--max-connections", self.max_connections, MAX_SLOTS),
            ("--max-response-mib", self.max_response_mib, 1 << 20),
        ] {
            if !(1..=max).contains(&v) {
                return fail(format!("{flag} {v}: 1 to {max}"));
            }
        }
        self.livelink_target().map(|_| ())
    }

    /// The Live Link target of `--livelink`, checked: it needs `--targets`.
    pub fn livelink_target(&self) -> vqface::Result<Option<retarget::livelink::Target>> {
        let Some(addr) = &self.livelink else {
            return Ok(None);
        };
        if self.targets.is_none() {
            return Err(vqface::Error::msg(
                "--livelink streams blendshape weights: give --targets (a rig with ARKit-named \
                 targets)",
            ));
        }
        let t = retarget::livelink::Target::new(
            addr,
            &self.livelink_subject,
            &self.livelink_device_id,
            self.livelink_fps,
        )?;
        Ok(Some(t))
    }

    /// The defaults for `run`, as `cli serve --run RUN` gives them.
    pub fn for_run(run: PathBuf) -> Self {
        Self {
            run: vqface::run::RunChoice::of(run),
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            flame: None,
            workers: 1,
            queue: 8,
            max_body: 20 * 1024 * 1024,
            max_audio_s: 120.0,
            timeout_s: 60.0,
            body_timeout_s: 10.0,
            idle_timeout_s: 10.0,
            max_uploads: 64,
            max_streams: 16,
            max_response_mib: 128,
            max_connections: 512,
            windowing: vqface::service::Windowing::default(),
            stream_window: 32,
            stream_overlap: 8,
            targets: None,
            livelink: None,
            livelink_subject: vqface::generate::LIVELINK_NAME.into(),
            livelink_device_id: vqface::generate::LIVELINK_NAME.into(),
            livelink_fps: vqface::generate::LIVELINK_FPS,
        }
    }
}

/// An error answer: the status and a JSON body `{"error": "…"}`.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub message: String,
    pub retry_after: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        Self {
            status,
            message: message.into(),
            retry_after: None,
        }
    }
    /// A client's error; `e` with its causes (`{:#}`: a library error says why).
    pub fn bad(e: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::BAD_REQUEST, format!("{e:#}"))
    }
    pub fn internal(e: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, format!("{e:#}"))
    }
    pub fn timeout() -> Self {
        Self::new(
            StatusCode::GATEWAY_TIMEOUT,
            "the request timed out before the model reached it",
        )
    }
    pub fn busy() -> Self {
        Self {
            retry_after: Some(1),
            ..Self::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "the work queue is full: retry shortly",
            )
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut r = (
            self.status,
            Json(serde_json::json!({"error": self.message, "status": self.status.as_u16()})),
        )
            .into_response();
        if let Some(s) = self.retry_after {
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        r
    }
}

/// What every handler shares.
pub struct State {
    pub queue: worker::Queue,
    pub config: Config,
    pub info: serde_json::Value,
    /// Requests admitted (queued or running): bounds the work waiting for the model.
    pub admitted: Arc<tokio::sync::Semaphore>,
    /// Request bodies being read (`--max-uploads`): bounds the memory of uploads.
    pub uploads: Arc<tokio::sync::Semaphore>,
    /// Open WebSocket streams (`--max-streams`).
    pub streams: Arc<tokio::sync::Semaphore>,
    /// Where streams' ARKit weights go (`--livelink`), with the targets' names.
    pub livelink: Option<(retarget::livelink::Target, Vec<String>)>,
}

/// Seconds → a `Duration`; `Config::check` keeps them in (0, a day], and a `State` built
/// around it gets a day.
fn seconds(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs_f64(MAX_TIMEOUT_S))
}

impl State {
    fn timeout(&self) -> Duration {
        seconds(self.config.timeout_s)
    }
    fn body_timeout(&self) -> Duration {
        seconds(self.config.body_timeout_s)
    }
    fn idle_timeout(&self) -> Duration {
        seconds(self.config.idle_timeout_s)
    }
    /// The largest answer in bytes (`--max-response-mib`).
    fn max_response(&self) -> usize {
        self.config.max_response_mib.saturating_mul(1 << 20)
    }
}

/// The Live Link target of `--livelink` with the names of `--targets`, which must hold ARKit
/// names (checked at start, not at the first stream).
fn livelink_of(
    config: &Config,
) -> vqface::Result<Option<(retarget::livelink::Target, Vec<String>)>> {
    Ok(match (config.livelink_target()?, &config.targets) {
        (Some(t), Some(p)) => {
            let names = retarget::Targets::load(p)?.names;
            retarget::arkit_columns(&names)
                .map_err(|e| vqface::Error::msg(format!("--livelink: {}: {e}", p.display())))?;
            Some((t, names))
        }
        _ => None,
    })
}

/// Loads the run (every worker) and builds the application.
pub fn build(config: Config) -> vqface::Result<(axum::Router, Arc<State>)> {
    config.check()?;
    let run = config.run.resolve()?;
    let spec = ModelSpec {
        run: run.clone(),
        flame: config.flame.clone(),
        windowing: config.windowing,
        stream_window: config.stream_window,
        stream_overlap: config.stream_overlap,
        max_stream_samples: (config.max_audio_s * speech::SPEECH_RATE as f64) as usize,
        targets: config.targets.clone(),
    };
    let queue = worker::start(&spec, config.workers, config.queue)?;
    let cfg = vqface::run::RunConfig::read(&run.join("run.json"))?;
    let (lo, hi) = vqface::live::lookahead(config.stream_window, config.stream_overlap);
    let info = serde_json::json!({
        "run": run.display().to_string(),
        "preset": cfg.preset,
        "speech": cfg.speech,
        "text": cfg.text,
        "subjects": cfg.subjects,
        "fps": corpus::FPS,
        "frame_dim": corpus::FRAME_DIM,
        "sample_rate": speech::SPEECH_RATE,
        "window": config.windowing.window,
        "overlap": config.windowing.overlap,
        "stream": {
            "window": config.stream_window,
            "overlap": config.stream_overlap,
            "lookahead_frames": [lo, hi],
            "right_margin_frames": vqface::live::RIGHT_MARGIN,
            "feature_context_frames": vqface::live::FEATURE_CONTEXT,
        },
        "limits": {
            "max_body_bytes": config.max_body,
            "max_audio_s": config.max_audio_s,
            "timeout_s": config.timeout_s,
            "workers": config.workers,
            "queue": config.queue,
            "body_timeout_s": config.body_timeout_s,
            "idle_timeout_s": config.idle_timeout_s,
            "max_uploads": config.max_uploads,
            "max_streams": config.max_streams,
            "max_response_bytes": config.max_response_mib.saturating_mul(1 << 20),
            "max_connections": config.max_connections,
            "max_message_bytes": config.max_body,
            "max_samples": vqface::generate::MAX_SAMPLES,
            "max_text_chars": vqface::service::MAX_TEXT_CHARS,
        },
        "synthetic": cfg.synthetic,
        "blendshapes": config.targets.as_ref().map(|t| t.display().to_string()),
        "livelink": config.livelink.as_ref().map(|a| serde_json::json!({
            "addr": a, "subject": config.livelink_subject, "fps": config.livelink_fps,
        })),
    });
    let livelink = livelink_of(&config)?;
    let state = Arc::new(State {
        livelink,
        queue,
        admitted: Arc::new(tokio::sync::Semaphore::new(config.queue + config.workers)),
        uploads: Arc::new(tokio::sync::Semaphore::new(config.max_uploads)),
        streams: Arc::new(tokio::sync::Semaphore::new(config.max_streams)),
        config,
        info,
    });
    Ok((api::router(state.clone()), state))
}

/// How connections are accepted: the limits of [`Config`] that act below the routes.
#[derive(Debug, Clone, Copy)]
struct Connections {
    max: usize,
    header_timeout: Duration,
}

impl Connections {
    fn of(c: &Config) -> Self {
        Self {
            max: c.max_connections,
            header_timeout: seconds(c.body_timeout_s),
        }
    }
}

/// Accepts connections until the listener fails for good, each served by hyper's HTTP/1
/// with upgrades (the WebSocket stream). Written out instead of `axum::serve` for the two
/// limits it lacks: a header-read timeout (so a client trickling its headers is cut off) and a
/// cap on open connections. Frames are small messages sent as soon as they are final:
/// without TCP_NODELAY, Nagle's algorithm holds each one back until the previous is
/// acknowledged, and the client's delayed ACK adds about 40 ms.
async fn accept_loop(listener: tokio::net::TcpListener, app: axum::Router, limits: Connections) {
    let open = Arc::new(tokio::sync::Semaphore::new(limits.max));
    loop {
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            // Out of file descriptors and the like: wait, then accept again.
            Err(_) => {
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(permit) = open.clone().try_acquire_owned() else {
            continue; // dropped: closed on arrival
        };
        let _ = stream.set_nodelay(true);
        let service = hyper_util::service::TowerToHyperService::new(app.clone());
        tokio::spawn(async move {
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(hyper_util::rt::TokioTimer::new())
                .header_read_timeout(limits.header_timeout)
                .serve_connection(hyper_util::rt::TokioIo::new(stream), service)
                .with_upgrades();
            let _ = conn.await;
            drop(permit);
        });
    }
}

/// Serves on a thread of its own (with its own tokio runtime) until the process ends, for
/// embedding the server in a program that is not async: binds `config.addr` (port 0 picks a
/// free one) and returns the address it listens on once it accepts connections.
pub fn spawn(config: Config) -> vqface::Result<SocketAddr> {
    let addr = config.addr;
    let limits = Connections::of(&config);
    let (app, _) = build(config)?;
    let listener = std::net::TcpListener::bind(addr)
        .and_then(|l| l.set_nonblocking(true).map(|()| l))
        .map_err(|e| vqface::Error::msg(format!("cannot listen on {addr}: {e}")))?;
    let bound = listener
        .local_addr()
        .map_err(|e| vqface::Error::msg(format!("listening on {addr}: {e}")))?;
    let rt = tokio::runtime::Runtime::new()
        .map_err(|e| vqface::Error::msg(format!("tokio runtime: {e}")))?;
    std::thread::spawn(move || {
        rt.block_on(async move {
            match tokio::net::TcpListener::from_std(listener) {
                Ok(l) => accept_loop(l, app, limits).await,
                Err(e) => eprintln!("vqface server on {bound}: {e}"),
            }
        })
    });
    Ok(bound)
}

/// Serves until the process ends.
pub async fn serve(config: Config) -> vqface::Result<()> {
    let addr = config.addr;
    let limits = Connections::of(&config);
    let (app, _) = build(config)?;
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| vqface::Error::msg(format!("cannot listen on {addr}: {e}")))?;
    eprintln!("vqface serving on http://{addr}/ (studio) and http://{addr}/v1/");
    accept_loop(listener, app, limits).await;
    Ok(())
}
