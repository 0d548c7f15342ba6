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
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::Response;
use serde::Deserialize;
use tokio::sync::oneshot;
use vqface::live::Frames;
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

pub async fn stream(ws: WebSocketUpgrade, AxState(s): AxState<Arc<State>>) -> Response {
    ws.max_message_size(s.config.max_body)
        .on_upgrade(move |socket| async move { run(socket, s).await })
}

async fn send_json(socket: &mut WebSocket, v: serde_json::Value) -> bool {
    socket
        .send(Message::Text(v.to_string().into()))
        .await
        .is_ok()
}

async fn fail(socket: &mut WebSocket, e: ApiError) {
    let _ = send_json(
        socket,
        serde_json::json!({"error": e.message, "status": e.status.as_u16()}),
    )
    .await;
    let _ = socket.send(Message::Close(None)).await;
}

async fn run(mut socket: WebSocket, s: Arc<State>) {
    let Ok(_permit) = s.admitted.clone().try_acquire_owned() else {
        return fail(&mut socket, ApiError::busy()).await;
    };
    let start = match tokio::time::timeout(s.timeout(), socket.recv()).await {
        Ok(Some(Ok(Message::Text(t)))) => serde_json::from_str::<Start>(&t)
            .map_err(|e| ApiError::bad(format!("start message: {e}"))),
        Ok(Some(Ok(_))) => Err(ApiError::bad(
            "the first message must be the JSON start message {\"text\": …}",
        )),
        Ok(_) => return,
        Err(_) => Err(ApiError::bad("no start message in time")),
    };
    let start = match start {
        Ok(st) => st,
        Err(e) => return fail(&mut socket, e).await,
    };
    if start.sample_rate != speech::SPEECH_RATE {
        return fail(
            &mut socket,
            ApiError::bad(format!(
                "sample_rate {}: send 16000 Hz PCM16 mono (resample on the client)",
                start.sample_rate
            )),
        )
        .await;
    }
    let texts = match start.text {
        Texts::One(t) => vec![t],
        Texts::Keys(k) => k,
    };
    let texts: Result<Vec<KeyedText>, ApiError> = texts
        .iter()
        .map(|t| KeyedText::parse(t).map_err(ApiError::bad))
        .collect();
    let texts = match texts.and_then(|t| {
        vqface::service::check_texts(&t).map_err(ApiError::bad)?;
        Ok(t)
    }) {
        Ok(t) => t,
        Err(e) => return fail(&mut socket, e).await,
    };
    let job = StreamStart {
        texts,
        subject: start.subject,
        seed: start.seed,
    };
    let mut session = match crate::api::submit(&s, |tx| Job::StreamStart(job, tx)).await {
        Ok(sess) => Some(sess),
        Err(e) => return fail(&mut socket, e).await,
    };
    let stream = &s.info["stream"];
    if !send_json(&mut socket, serde_json::json!({"start": stream})).await {
        return;
    }
    let rig = start.rig;
    let mut pending: Vec<f32> = Vec::new();
    let mut ended = false;
    let mut inflight: Option<oneshot::Receiver<Pushed>> = None;
    let mut retry = false;
    loop {
        if inflight.is_none()
            && let Some(sess) = session.take()
        {
            if pending.is_empty() && !ended {
                session = Some(sess);
            } else {
                let (tx, rx) = oneshot::channel();
                let job = Job::StreamPush {
                    session: sess,
                    samples: std::mem::take(&mut pending),
                    end: ended,
                    reply: tx,
                };
                match s.queue.try_send(job) {
                    Ok(()) => {
                        inflight = Some(rx);
                        retry = false;
                    }
                    Err(Job::StreamPush {
                        session: back,
                        samples,
                        ..
                    }) => {
                        // The queue is full: keep the audio and try again shortly.
                        session = Some(back);
                        pending = samples;
                        retry = true;
                    }
                    Err(_) => return,
                }
            }
        }
        tokio::select! {
            r = async { inflight.as_mut().expect("in flight").await }, if inflight.is_some() => {
                inflight = None;
                match r {
                    Ok((sess, Ok((frames, blend)))) => {
                        if !send_frames(&mut socket, &frames, rig, blend.as_deref()).await {
                            return;
                        }
                        if sess.is_finished() {
                            let n = sess.emitted();
                            let _ = send_json(&mut socket, serde_json::json!({"done": true, "frames": n})).await;
                            let _ = socket.send(Message::Close(None)).await;
                            return;
                        }
                        session = Some(sess);
                    }
                    Ok((_, Err(e))) => return fail(&mut socket, e).await,
                    Err(_) => return fail(&mut socket, ApiError::internal("the worker dropped the stream")).await,
                }
            }
            m = socket.recv(), if !ended => {
                match m {
                    Some(Ok(Message::Binary(b))) => {
                        if b.len() % 2 != 0 {
                            return fail(&mut socket, ApiError::bad(format!(
                                "a binary message of {} bytes: PCM16 needs an even number", b.len()))).await;
                        }
                        pending.extend(b.chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]]) as f32 / 32768.0));
                        if pending.len() > (s.config.max_audio_s * speech::SPEECH_RATE as f64) as usize {
                            return fail(&mut socket, ApiError::bad(format!(
                                "the stream exceeds {} s of audio (--max-audio-s)", s.config.max_audio_s))).await;
                        }
                    }
                    Some(Ok(Message::Text(t))) => match serde_json::from_str::<End>(&t) {
                        Ok(End { end: true }) => ended = true,
                        _ => return fail(&mut socket, ApiError::bad(
                            "after the start message: binary PCM16 audio, or {\"end\": true}")).await,
                    },
                    Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                    Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(5)), if retry => {}
        }
    }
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
