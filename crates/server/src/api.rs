//! The HTTP routes.

use std::sync::Arc;
use std::time::Instant;

use axum::Json;
use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Query, State as AxState};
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

pub(crate) fn parse_query(pairs: &[(String, String)]) -> Result<GenerateQuery, ApiError> {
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
                if !vqface::baselines::BUILT.contains(&v.as_str()) {
                    return Err(ApiError::bad(format!(
                        "baseline={v:?}: one of {}",
                        vqface::baselines::BUILT.join(", ")
                    )));
                }
                baseline = Some(v.clone())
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

async fn generate(
    AxState(s): AxState<Arc<State>>,
    query: Result<Query<Vec<(String, String)>>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    req_body: Body,
) -> Result<Response, ApiError> {
    let started = Instant::now();
    let Query(pairs) = query.map_err(|e| ApiError::bad(format!("bad query: {e}")))?;
    let query = parse_query(&pairs)?;
    // Admission first: a full server refuses before reading a body.
    let _permit = s
        .admitted
        .clone()
        .try_acquire_owned()
        .map_err(|_| ApiError::busy())?;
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
    let audio = axum::body::to_bytes(req_body, limit)
        .await
        .map_err(|_| too_big())?;
    let max_audio_s = s.config.max_audio_s;
    let out = submit(&s, |tx| {
        Job::Generate(
            Box::new(GenerateJob {
                audio: audio.to_vec(),
                query,
                deadline: started + s.timeout(),
                max_audio_s,
            }),
            tx,
        )
    })
    .await?;
    Ok(body(out))
}
