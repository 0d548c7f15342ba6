//! The browser studio and the viewer it builds on, compiled into the binary (no files to
//! find at run time, no CDN).

use std::sync::Arc;

use axum::extract::Path;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use crate::State;

macro_rules! asset {
    ($path:literal, $mime:literal) => {
        (
            $path,
            $mime,
            include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../viewer/", $path)) as &[u8],
        )
    };
}

/// Every file the studio serves under `/viewer/`.
const ASSETS: &[(&str, &str, &[u8])] = &[
    asset!("studio.html", "text/html; charset=utf-8"),
    asset!("studio.js", "text/javascript"),
    asset!("index.html", "text/html; charset=utf-8"),
    asset!("viewer.js", "text/javascript"),
    asset!("viewer.css", "text/css"),
    asset!("vendor/three/build/three.module.js", "text/javascript"),
    asset!("vendor/three/build/three.core.js", "text/javascript"),
    asset!(
        "vendor/three/examples/jsm/loaders/GLTFLoader.js",
        "text/javascript"
    ),
    asset!(
        "vendor/three/examples/jsm/utils/BufferGeometryUtils.js",
        "text/javascript"
    ),
    asset!(
        "vendor/three/examples/jsm/utils/SkeletonUtils.js",
        "text/javascript"
    ),
    asset!("vendor/three/LICENSE", "text/plain"),
];

fn file(path: &str) -> Response {
    match ASSETS.iter().find(|(p, _, _)| *p == path) {
        Some((_, mime, body)) => ([(header::CONTENT_TYPE, *mime)], *body).into_response(),
        None => crate::ApiError::new(StatusCode::NOT_FOUND, format!("no studio file {path:?}"))
            .into_response(),
    }
}

pub fn routes() -> axum::Router<Arc<State>> {
    axum::Router::new()
        .route("/", get(|| async { file("studio.html") }))
        .route(
            "/viewer/{*path}",
            get(|Path(p): Path<String>| async move { file(&p) }),
        )
}
