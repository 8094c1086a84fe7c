//! Operations endpoints: `/v1/info`, `/healthz`, `/readyz`, `/metrics`, `/openapi.yaml`, the page
//! at `/`, and the problem+json 404 for everything else.

use std::sync::atomic::Ordering;

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{Html, IntoResponse, Response};
use serde::Serialize;

use super::AppState;
use super::error::ApiError;
use crate::config::Limits;
use crate::jobs::JobStatus;
use crate::jobs::worker::NODE_BEAT;
use crate::metrics::Snapshot;
use crate::storage::ClusterCounts;

/// The OpenAPI document, served as written.
pub const OPENAPI_YAML: &str = include_str!("../../openapi.yaml");
const INDEX_HTML: &str = include_str!("../../static/index.html");

#[derive(Debug, Serialize)]
pub struct Info {
    pub service: &'static str,
    pub version: &'static str,
    pub kinds: Vec<&'static str>,
    pub addr: String,
    pub data_dir: String,
    /// Where jobs live, password hidden.
    pub database: String,
    /// This process's worker threads, and how many run a job now.
    pub workers: usize,
    pub busy_workers: usize,
    /// Every process on this database whose heartbeat is recent.
    pub cluster: ClusterCounts,
    pub queue_depth: i64,
    pub jobs: std::collections::BTreeMap<&'static str, i64>,
    pub database_bytes: i64,
    pub limits: Limits,
}

pub async fn info(State(state): State<AppState>) -> Result<Json<Info>, ApiError> {
    let service = &state.service;
    let counts = service.store.status_counts().await?;
    Ok(Json(Info {
        service: "avrecon",
        version: env!("CARGO_PKG_VERSION"),
        kinds: service.registry.kinds(),
        addr: state.config.addr.to_string(),
        data_dir: state.config.data_dir.display().to_string(),
        database: service.store.url().to_string(),
        workers: service.workers,
        busy_workers: service.busy.load(Ordering::SeqCst),
        cluster: cluster(service).await?,
        queue_depth: counts.get(JobStatus::Queued),
        jobs: JobStatus::ALL.iter().map(|s| (s.as_str(), counts.get(*s))).collect(),
        database_bytes: service.store.size_bytes().await?,
        limits: service.limits.clone(),
    }))
}

/// The processes whose heartbeat is younger than three beats.
async fn cluster(service: &crate::jobs::JobService) -> Result<ClusterCounts, ApiError> {
    let window = i64::try_from((NODE_BEAT * 3).as_millis()).unwrap_or(i64::MAX);
    Ok(service.store.cluster_counts(crate::domain::now_ms().saturating_sub(window)).await?)
}

#[derive(Debug, Serialize)]
pub struct Health {
    pub status: &'static str,
}

pub async fn healthz() -> Json<Health> {
    Json(Health { status: "ok" })
}

pub async fn readyz(State(state): State<AppState>) -> Result<Json<Health>, ApiError> {
    if state.service.store.ping().await {
        Ok(Json(Health { status: "ready" }))
    } else {
        Err(ApiError::new(503, "not-ready", "Not ready", "the database does not answer"))
    }
}

pub async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let service = &state.service;
    let counts = service.store.status_counts().await?;
    let snapshot = Snapshot {
        jobs_by_status: JobStatus::ALL.iter().map(|s| (s.as_str(), counts.get(*s))).collect(),
        queue_depth: counts.get(JobStatus::Queued),
        workers: service.workers,
        busy_workers: service.busy.load(Ordering::SeqCst),
        cluster: cluster(service).await?,
        database_bytes: service.store.size_bytes().await?,
    };
    let body = service.metrics.render(&snapshot);
    let mut response = body.into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    Ok(response)
}

pub async fn openapi() -> Response {
    let mut response = OPENAPI_YAML.into_response();
    response
        .headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static("application/yaml"));
    response
}

pub async fn index() -> Html<&'static str> {
    Html(INDEX_HTML)
}

pub async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(&format!("route {}", uri.path()))
}

pub async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        405,
        "method-not-allowed",
        "Method not allowed",
        format!("{method} is not served on {}", uri.path()),
    )
}
