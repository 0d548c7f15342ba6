//! The HTTP routes.

use std::sync::Arc;
use std::time::Instant;

use axum::Json;
use axum::body::Body;
use axum::extract::{DefaultBodyLimit, RawQuery, State as AxState};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{any, get, post};
use tokio::sync::oneshot;
use vqface::service::KeyedText;

use crate::worker::{Format, GenerateJob, GenerateQuery, Job, Output};
use crate::{ApiError, State};

pub fn router(state: Arc<State>) -> axum::Router {
    axum::Router::new()
        .route("/v1/health", get(health))
        .route("/v1/info", get(info))
        .route("/v1/generate", post(generate))
        .route("/v1/rig.glb", get(rig))
        .route("/v1/stream", any(crate::ws::stream))
        .merge(crate::studio::routes())
        .fallback(|| async {
            ApiError::new(StatusCode::NOT_FOUND, "no such route: see GET /v1/info")
        })
        .method_not_allowed_fallback(|| async {
            ApiError::new(
                StatusCode::METHOD_NOT_ALLOWED,
                "this route does not take that method (the Allow header names those it does): \
                 see GET /v1/info",
            )
        })
        // Bodies are read under our own limit (a JSON 413 instead of a plain-text one).
        .layer(DefaultBodyLimit::disable())
        .with_state(state)
}

async fn health() -> Json<serde_json::Value> {
    Json(serde_json::json!({"status": "ok"}))
}

async fn info(AxState(s): AxState<Arc<State>>) -> Json<serde_json::Value> {
    Json(s.info.clone())
}

/// Sends a job and waits for its answer within the request timeout.
pub(crate) async fn submit<T>(
    s: &State,
    job: impl FnOnce(oneshot::Sender<Result<T, ApiError>>) -> Job,
) -> Result<T, ApiError> {
    let (tx, rx) = oneshot::channel();
    if s.queue.try_send(job(tx)).is_err() {
        return Err(ApiError::busy());
    }
    match tokio::time::timeout(s.timeout(), rx).await {
        Ok(Ok(r)) => r,
        Ok(Err(_)) => Err(ApiError::internal("the worker dropped the request")),
        Err(_) => Err(ApiError::new(
            StatusCode::GATEWAY_TIMEOUT,
            format!("timed out after {} s", s.config.timeout_s),
        )),
    }
}

fn body(o: Output) -> Response {
    (
        [
            (header::CONTENT_TYPE, o.content_type.to_string()),
            (
                header::HeaderName::from_static("x-vqface-frames"),
                o.frames.to_string(),
            ),
        ],
        o.body,
    )
        .into_response()
}

async fn rig(AxState(s): AxState<Arc<State>>) -> Result<Response, ApiError> {
    let _permit = s
        .admitted
        .clone()
        .try_acquire_owned()
        .map_err(|_| ApiError::busy())?;
    Ok(body(submit(&s, Job::Rig).await?))
}

/// `%XY` escapes and `+` of a query component decoded strictly: a `%` without two hex digits
/// or bytes that are not UTF-8 are refused (a lenient decoder passed them on as they were).
fn decode_component(raw: &str) -> Result<String, ApiError> {
    let b = raw.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'+' => out.push(b' '),
            b'%' => {
                let hex = b
                    .get(i + 1..i + 3)
                    .and_then(|h| std::str::from_utf8(h).ok());
                let Some(v) = hex.and_then(|h| u8::from_str_radix(h, 16).ok()) else {
                    return Err(ApiError::bad(format!(
                        "query {raw:?}: '%' must start an escape of two hex digits"
                    )));
                };
                out.push(v);
                i += 2;
            }
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8(out)
        .map_err(|_| ApiError::bad(format!("query {raw:?}: the escapes are not UTF-8 text")))
}

/// A raw query string → its `key=value` pairs, decoded strictly ([`decode_component`]).
pub(crate) fn query_pairs(raw: Option<&str>) -> Result<Vec<(String, String)>, ApiError> {
    let Some(raw) = raw.filter(|r| !r.is_empty()) else {
        return Ok(Vec::new());
    };
    raw.split('&')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let (k, v) = p.split_once('=').unwrap_or((p, ""));
            Ok((decode_component(k)?, decode_component(v)?))
        })
        .collect()
}

pub(crate) fn parse_query(pairs: &[(String, String)]) -> Result<GenerateQuery, ApiError> {
    // Only `text` may repeat (its keys over time); `samples=1&samples=5` took the last.
    for (i, (k, _)) in pairs.iter().enumerate() {
        if k != "text" && pairs[..i].iter().any(|(p, _)| p == k) {
            return Err(ApiError::bad(format!(
                "{k}= given twice: each parameter but text= once"
            )));
        }
    }
    let mut texts = Vec::new();
    let (mut subject, mut samples, mut seed, mut format, mut verts) =
        (None, 1usize, 0u64, Format::Npy, false);
    let (mut baseline, mut emotion) = (None, None);
    for (k, v) in pairs {
        match k.as_str() {
            "text" => texts.push(KeyedText::parse(v).map_err(ApiError::bad)?),
            "subject" if !v.is_empty() => subject = Some(v.clone()),
            "subject" => {}
            "samples" => {
                samples = v
                    .parse()
                    .map_err(|_| ApiError::bad(format!("samples={v:?}: not a whole number")))?
            }
            "seed" => {
                seed = v
                    .parse()
                    .map_err(|_| ApiError::bad(format!("seed={v:?}: not a whole number ≥ 0")))?
            }
            "format" => {
                format = match v.as_str() {
                    "npy" => Format::Npy,
                    "glb" => Format::Glb,
                    "json" => Format::Json,
                    _ => return Err(ApiError::bad(format!("format={v:?}: npy, glb or json"))),
                }
            }
            "verts" => verts = matches!(v.as_str(), "1" | "true" | "yes"),
            "baseline" => {
                baseline = Some(v.parse::<vqface::baselines::BaselineKind>().map_err(|_| {
                    ApiError::bad(format!(
                        "baseline={v:?}: one of {}",
                        vqface::baselines::BaselineKind::names()
                    ))
                })?)
            }
            "emotion" => {
                vqface::baselines::parse_emotion(v).map_err(ApiError::bad)?;
                emotion = Some(v.clone())
            }
            _ => return Err(ApiError::bad(format!("unknown parameter {k:?}"))),
        }
    }
    vqface::service::check_texts(&texts).map_err(ApiError::bad)?;
    let max = vqface::generate::MAX_SAMPLES;
    if !(1..=max).contains(&samples) {
        return Err(ApiError::bad(format!("samples={samples}: 1 to {max}")));
    }
    if verts && format != Format::Json {
        return Err(ApiError::bad("verts=1 needs format=json"));
    }
    if emotion.is_some() && baseline.is_none() {
        return Err(ApiError::bad(
            "emotion= is for an emotion-conditioned baseline; vqface reads the sentence",
        ));
    }
    Ok(GenerateQuery {
        texts,
        subject,
        samples,
        seed,
        format,
        verts,
        baseline,
        emotion,
    })
}

/// Reads a request body within `--max-body` and `--body-timeout-s`.
async fn read_body(s: &State, headers: &HeaderMap, body: Body) -> Result<Vec<u8>, ApiError> {
    let limit = s.config.max_body;
    let too_big = || {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("the body exceeds {limit} bytes (--max-body)"),
        )
    };
    if let Some(n) = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok())
        && n > limit
    {
        return Err(too_big());
    }
    match tokio::time::timeout(s.body_timeout(), axum::body::to_bytes(body, limit)).await {
        Ok(Ok(b)) => Ok(b.to_vec()),
        Ok(Err(_)) => Err(too_big()),
        Err(_) => Err(ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            format!(
                "the body did not arrive within {} s (--body-timeout-s)",
                s.config.body_timeout_s
            ),
        )),
    }
}

/// Reads and discards a body (within the same limits) before a refusal, so that the client,
/// still sending, reads the answer instead of a broken pipe.
async fn drain(s: &State, body: Body) {
    use futures_util::StreamExt;
    let mut body = body.into_data_stream();
    let limit = s.config.max_body;
    let _ = tokio::time::timeout(s.body_timeout(), async move {
        let mut seen = 0usize;
        while let Some(Ok(chunk)) = body.next().await {
            seen += chunk.len();
            if seen > limit {
                break;
            }
        }
    })
    .await;
}

async fn generate(
    AxState(s): AxState<Arc<State>>,
    RawQuery(raw): RawQuery,
    headers: HeaderMap,
    req_body: Body,
) -> Result<Response, ApiError> {
    let started = Instant::now();
    let query = match query_pairs(raw.as_deref()).and_then(|p| parse_query(&p)) {
        Ok(q) => q,
        Err(e) => {
            drain(&s, req_body).await;
            return Err(e);
        }
    };
    // Bodies are read under their own bound (memory), before admission to the model's
    // queue: a client that sends slowly holds an upload slot for --body-timeout-s at most,
    // never the model's slots.
    let Ok(upload) = s.uploads.clone().try_acquire_owned() else {
        drain(&s, req_body).await;
        return Err(ApiError::busy());
    };
    let audio = read_body(&s, &headers, req_body).await?;
    drop(upload);
    let _permit = s
        .admitted
        .clone()
        .try_acquire_owned()
        .map_err(|_| ApiError::busy())?;
    let max_audio_s = s.config.max_audio_s;
    let max_response = s.max_response();
    let out = submit(&s, |tx| {
        Job::Generate(
            Box::new(GenerateJob {
                audio,
                query,
                deadline: started + s.timeout(),
                max_audio_s,
                max_response,
            }),
            tx,
        )
    })
    .await?;
    Ok(body(out))
}
