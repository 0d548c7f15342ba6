//! `GET /v1/stream`: streaming generation over a WebSocket.
//!
//! Client → server: one JSON start message
//! `{"text": "A man feels calm." | ["…@0", "…@2.5"], "subject": "M003", "sample_rate": 16000,
//! "seed": 0, "rig": false}`, then binary messages of little-endian PCM16 mono of any size,
//! then `{"end": true}`. Server → client: `{"start": {window, overlap, lookahead_frames}}`,
//! then `{"frame": i, "params": [103], "audio_samples": n}` for every frame as soon as it is
//! final (with `"weights": [109], "jaw": [x, y, z, w]` for the rig when `"rig": true`;
//! `audio_samples` is how much audio had arrived when it was computed; `"blendshapes": [K]`
//! when the server has targets), and
//! `{"done": true, "frames": N}` at the end. A bad message gets `{"error": "…"}` and the
//! connection closes.

use std::sync::Arc;
use std::time::Duration;

use axum::extract::State as AxState;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::http::StatusCode;
use axum::response::Response;
use serde::Deserialize;
use tokio::sync::oneshot;
use vqface::live::{Frames, Session};
use vqface::service::KeyedText;

use crate::worker::{Job, Pushed, StreamStart};
use crate::{ApiError, State};

#[derive(Deserialize)]
#[serde(untagged)]
enum Texts {
    One(String),
    Keys(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Start {
    text: Texts,
    #[serde(default)]
    subject: Option<String>,
    #[serde(default = "default_rate")]
    sample_rate: u32,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    rig: bool,
}

fn default_rate() -> u32 {
    speech::SPEECH_RATE
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct End {
    end: bool,
}

pub async fn stream(
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
    AxState(s): AxState<Arc<State>>,
) -> Response {
    use axum::response::IntoResponse;
    let ws = match ws {
        Ok(ws) => ws,
        // A plain request to the stream route gets the JSON error shape too.
        Err(e) => {
            let msg = format!("GET /v1/stream is a WebSocket: {e}");
            return ApiError::new(e.status(), msg).into_response();
        }
    };
    ws.max_message_size(s.config.max_body)
        .max_frame_size(s.config.max_body)
        .on_upgrade(move |socket| async move { run(socket, s).await })
}

/// The close code of an error answer (RFC 6455 §7.4.1): 1013 try again later for a full
/// server, 1009 for a message too big, 1011 for the server's own failure, 1008 otherwise.
fn close_code(status: StatusCode) -> u16 {
    match status {
        StatusCode::SERVICE_UNAVAILABLE | StatusCode::GATEWAY_TIMEOUT => 1013,
        StatusCode::PAYLOAD_TOO_LARGE => 1009,
        StatusCode::INTERNAL_SERVER_ERROR => 1011,
        _ => 1008,
    }
}

/// What the next message from the client is, within the idle timeout.
async fn next(socket: &mut WebSocket, s: &State) -> Result<Option<Message>, ApiError> {
    match tokio::time::timeout(s.idle_timeout(), socket.recv()).await {
        Err(_) => Err(ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            format!(
                "no message for {} s (--idle-timeout-s): the stream is closed",
                s.config.idle_timeout_s
            ),
        )),
        Ok(None) => Ok(None),
        Ok(Some(Ok(m))) => Ok(Some(m)),
        Ok(Some(Err(e))) => {
            let text = e.to_string();
            if text.contains("Space limit exceeded") || text.to_lowercase().contains("capacity") {
                Err(ApiError::new(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    format!(
                        "a message over {} bytes (--max-body): send the audio in smaller \
                         messages",
                        s.config.max_body
                    ),
                ))
            } else {
                Ok(None) // the connection broke: nobody to answer
            }
        }
    }
}

async fn send_json(socket: &mut WebSocket, v: serde_json::Value) -> bool {
    socket
        .send(Message::Text(v.to_string().into()))
        .await
        .is_ok()
}

/// Sends the error as JSON and a close frame with its code and reason, then waits briefly
/// for the client's close so that it reads both (an abrupt drop reached it as a reset).
async fn fail(socket: &mut WebSocket, e: ApiError) {
    let _ = send_json(
        socket,
        serde_json::json!({"error": e.message, "status": e.status.as_u16()}),
    )
    .await;
    // A close reason is at most 123 bytes.
    let mut reason = e.message.clone();
    while reason.len() > 120 {
        reason.pop();
    }
    let frame = CloseFrame {
        code: close_code(e.status),
        reason: reason.into(),
    };
    let _ = socket.send(Message::Close(Some(frame))).await;
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        while let Some(Ok(m)) = socket.recv().await {
            if matches!(m, Message::Close(_)) {
                break;
            }
        }
    })
    .await;
}

/// The stream's start message, checked: its sentences and the rest of it; `Ok(None)` when
/// the client left first.
async fn read_start(
    socket: &mut WebSocket,
    s: &State,
) -> Result<Option<(Vec<KeyedText>, Start)>, ApiError> {
    let start = match next(socket, s).await? {
        Some(Message::Text(t)) => serde_json::from_str::<Start>(&t)
            .map_err(|e| ApiError::bad(format!("start message: {e}")))?,
        Some(_) => {
            return Err(ApiError::bad(
                "the first message must be the JSON start message {\"text\": …}",
            ));
        }
        None => return Ok(None),
    };
    if start.sample_rate != speech::SPEECH_RATE {
        return Err(ApiError::bad(format!(
            "sample_rate {}: send 16000 Hz PCM16 mono (resample on the client)",
            start.sample_rate
        )));
    }
    let texts = match &start.text {
        Texts::One(t) => vec![t.clone()],
        Texts::Keys(k) => k.clone(),
    };
    let texts = texts
        .iter()
        .map(|t| KeyedText::parse(t).map_err(ApiError::bad))
        .collect::<Result<Vec<_>, _>>()?;
    vqface::service::check_texts(&texts).map_err(ApiError::bad)?;
    Ok(Some((texts, start)))
}

/// The audio a stream has sent and not yet handed to the model.
struct Upload {
    pending: Vec<f32>,
    /// Samples received in all.
    received: usize,
    ended: bool,
    keys: Vec<KeyedText>,
}

impl Upload {
    /// Takes a client message after the start message; `Ok(false)` when the client left.
    fn take(&mut self, m: Option<Message>, s: &State) -> Result<bool, ApiError> {
        match m {
            Some(Message::Binary(b)) => {
                if b.len() % 2 != 0 {
                    return Err(ApiError::bad(format!(
                        "a binary message of {} bytes: PCM16 needs an even number",
                        b.len()
                    )));
                }
                let pcm = b.chunks_exact(2);
                self.pending
                    .extend(pcm.map(|c| i16::from_le_bytes([c[0], c[1]]) as f32 / 32768.0));
                self.received += b.len() / 2;
                if self.received > (s.config.max_audio_s * speech::SPEECH_RATE as f64) as usize {
                    return Err(ApiError::bad(format!(
                        "the stream exceeds {} s of audio (--max-audio-s)",
                        s.config.max_audio_s
                    )));
                }
            }
            Some(Message::Text(t)) => match serde_json::from_str::<End>(&t) {
                Ok(End { end: true }) => {
                    // As over HTTP: a key after the audio's end would never apply.
                    let frames = vqface::service::Service::frames_of(self.received);
                    vqface::service::check_key_times(&self.keys, frames).map_err(ApiError::bad)?;
                    self.ended = true
                }
                _ => {
                    return Err(ApiError::bad(
                        "after the start message: binary PCM16 audio, or {\"end\": true}",
                    ));
                }
            },
            Some(Message::Ping(_) | Message::Pong(_)) => {}
            Some(Message::Close(_)) | None => return Ok(false),
        }
        Ok(true)
    }
}

/// Hands the pending audio to the model when nothing is in flight; the session comes back
/// with the answer. A full queue keeps the audio and returns `true`: try again shortly.
fn push(
    s: &State,
    session: &mut Option<Box<Session>>,
    up: &mut Upload,
    inflight: &mut Option<oneshot::Receiver<Pushed>>,
) -> bool {
    if inflight.is_some() || session.is_none() || (up.pending.is_empty() && !up.ended) {
        return false;
    }
    let Some(sess) = session.take() else {
        return false;
    };
    let (tx, rx) = oneshot::channel();
    let job = Job::StreamPush {
        session: sess,
        samples: std::mem::take(&mut up.pending),
        end: up.ended,
        reply: tx,
    };
    match s.queue.try_send(job) {
        Ok(()) => {
            *inflight = Some(rx);
            false
        }
        Err(Job::StreamPush {
            session: back,
            samples,
            ..
        }) => {
            *session = Some(back);
            up.pending = samples;
            true
        }
        Err(_) => false,
    }
}

async fn run(mut socket: WebSocket, s: Arc<State>) {
    // Streams have slots of their own: idle streams never hold the offline requests' slots.
    let Ok(_permit) = s.streams.clone().try_acquire_owned() else {
        let busy = ApiError {
            message: format!(
                "{} streams are open (--max-streams): retry shortly",
                s.config.max_streams
            ),
            ..ApiError::busy()
        };
        return fail(&mut socket, busy).await;
    };
    let Some((mut up, session, rig)) = open(&mut socket, &s).await else {
        return;
    };
    let mut session = Some(session);
    let mut live = match &s.livelink {
        Some((target, names)) => {
            match retarget::livelink::Live::new(target, names, corpus::FPS as f64) {
                Ok(l) => Some(l),
                Err(e) => return fail(&mut socket, ApiError::internal(e)).await,
            }
        }
        None => None,
    };
    let mut inflight: Option<oneshot::Receiver<Pushed>> = None;
    loop {
        let retry = push(&s, &mut session, &mut up, &mut inflight);
        tokio::select! {
            r = async { inflight.as_mut().expect("in flight").await }, if inflight.is_some() => {
                inflight = None;
                let Ok(r) = r else {
                    return fail(&mut socket, ApiError::internal("the worker dropped the stream")).await;
                };
                match deliver(&mut socket, r, rig, live.as_mut()).await {
                    Some(sess) => session = Some(sess),
                    None => return,
                }
            }
            m = next(&mut socket, &s), if !up.ended => {
                match m.and_then(|m| up.take(m, &s)) {
                    Ok(true) => {}
                    Ok(false) => return,
                    Err(e) => return fail(&mut socket, e).await,
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(5)), if retry => {}
        }
    }
}

/// The stream's start: its first message read, its session opened on a worker and the
/// `start` answer sent; the upload state, the session and whether frames carry the rig.
/// `None` when the stream ended (an error was sent, or the client left).
async fn open(socket: &mut WebSocket, s: &State) -> Option<(Upload, Box<Session>, bool)> {
    let (texts, start) = match read_start(socket, s).await {
        Ok(Some(st)) => st,
        Ok(None) => return None,
        Err(e) => {
            fail(socket, e).await;
            return None;
        }
    };
    let up = Upload {
        pending: Vec::new(),
        received: 0,
        ended: false,
        keys: texts.clone(),
    };
    let job = StreamStart {
        texts,
        subject: start.subject,
        seed: start.seed,
    };
    let session = match crate::api::submit(s, |tx| Job::StreamStart(job, tx)).await {
        Ok(sess) => sess,
        Err(e) => {
            fail(socket, e).await;
            return None;
        }
    };
    if !send_json(socket, serde_json::json!({"start": &s.info["stream"]})).await {
        return None;
    }
    Some((up, session, start.rig))
}

/// Sends a worker's answer: the frames that became final (and to Live Link, if it is on),
/// then `done` and a normal close once the clip has ended. The session back, or `None` when
/// the stream is over (done, failed, or the client left).
async fn deliver(
    socket: &mut WebSocket,
    (sess, r): Pushed,
    rig: bool,
    live: Option<&mut retarget::livelink::Live>,
) -> Option<Box<Session>> {
    let (frames, blend) = match r {
        Ok(fb) => fb,
        Err(e) => {
            fail(socket, e).await;
            return None;
        }
    };
    if !send_frames(socket, &frames, rig, blend.as_deref()).await {
        return None;
    }
    // Unreal's Live Link gets each frame as soon as it is final too.
    if let (Some(l), Some(b)) = (live, blend.as_deref())
        && let Err(e) = l.push(b, sess.is_finished())
    {
        fail(socket, ApiError::internal(e)).await;
        return None;
    }
    if sess.is_finished() {
        let n = sess.emitted();
        let _ = send_json(socket, serde_json::json!({"done": true, "frames": n})).await;
        let done = CloseFrame {
            code: 1000,
            reason: "done".into(),
        };
        let _ = socket.send(Message::Close(Some(done))).await;
        return None;
    }
    Some(sess)
}

async fn send_frames(
    socket: &mut WebSocket,
    frames: &Frames,
    rig: bool,
    blendshapes: Option<&[Vec<f32>]>,
) -> bool {
    let fd = corpus::FRAME_DIM;
    let (weights, jaw) = if rig && !frames.params.is_empty() {
        flame::rig::Rig::animation(&frames.params)
    } else {
        (Vec::new(), Vec::new())
    };
    let nw = weights.len() / (frames.params.len() / fd).max(1);
    for (i, p) in frames.params.chunks_exact(fd).enumerate() {
        let mut m = serde_json::json!({
            "frame": frames.first + i,
            "params": p,
            "audio_samples": frames.audio_samples,
        });
        if rig {
            m["weights"] = serde_json::json!(&weights[i * nw..(i + 1) * nw]);
            m["jaw"] = serde_json::json!(&jaw[i * 4..(i + 1) * 4]);
        }
        if let Some(b) = blendshapes.and_then(|b| b.get(i)) {
            m["blendshapes"] = serde_json::json!(b);
        }
        if !send_json(socket, m).await {
            return false;
        }
    }
    true
}
