//! A job's outputs: the result JSON, the model, and every artifact, downloadable with ETag
//! (the SHA-256 of the bytes) and single byte ranges.

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::auth::Caller;
use super::error::ApiError;
use super::jobs::load;
use crate::jobs::pipeline::{MODEL_ARTIFACT, RESULT_ARTIFACT};
use crate::jobs::{JobRecord, JobStatus};
use crate::storage::ArtifactMeta;

fn require_succeeded(job: &JobRecord, what: &str) -> Result<(), ApiError> {
    if job.status == JobStatus::Succeeded {
        return Ok(());
    }
    Err(ApiError::new(
        409,
        "job-not-succeeded",
        "The job has not succeeded",
        format!(
            "job {} is {} (stage {}); its {what} exists once it has succeeded",
            job.id,
            job.status.as_str(),
            job.stage
        ),
    ))
}

pub async fn result(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let job = load(&state, &caller, &id).await?;
    require_succeeded(&job, "result")?;
    serve(&state, &job, RESULT_ARTIFACT, &headers).await
}

pub async fn model(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let job = load(&state, &caller, &id).await?;
    require_succeeded(&job, "model")?;
    serve(&state, &job, MODEL_ARTIFACT, &headers).await
}

pub async fn list(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<Json<Vec<ArtifactMeta>>, ApiError> {
    let job = load(&state, &caller, &id).await?;
    Ok(Json(state.service.store.list_artifacts(&job.id).await?))
}

pub async fn download(
    State(state): State<AppState>,
    caller: Caller,
    Path((id, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let job = load(&state, &caller, &id).await?;
    serve(&state, &job, &name, &headers).await
}

/// A byte range `[start, end]` (inclusive) of a body of `len` bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ByteRange {
    pub start: u64,
    pub end: u64,
}

/// A `Range` that selects no byte of the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unsatisfiable;

/// Parse a `Range` header for a body of `len` bytes. `Ok(None)`: serve the whole body (no
/// header, a unit other than bytes, or several ranges); `Err(())`: unsatisfiable.
pub fn parse_range(value: &str, len: u64) -> Result<Option<ByteRange>, Unsatisfiable> {
    let Some(spec) = value.trim().strip_prefix("bytes=") else { return Ok(None) };
    if spec.contains(',') {
        return Ok(None);
    }
    let (a, b) = spec.split_once('-').ok_or(Unsatisfiable)?;
    let (a, b) = (a.trim(), b.trim());
    let range = if a.is_empty() {
        let n: u64 = b.parse().map_err(|_| Unsatisfiable)?;
        if n == 0 || len == 0 {
            return Err(Unsatisfiable);
        }
        ByteRange { start: len.saturating_sub(n), end: len - 1 }
    } else {
        let start: u64 = a.parse().map_err(|_| Unsatisfiable)?;
        let end: u64 = if b.is_empty() {
            len.saturating_sub(1)
        } else {
            b.parse().map_err(|_| Unsatisfiable)?
        };
        if start >= len || end < start {
            return Err(Unsatisfiable);
        }
        ByteRange { start, end: end.min(len - 1) }
    };
    Ok(Some(range))
}

async fn serve(
    state: &AppState,
    job: &JobRecord,
    name: &str,
    headers: &HeaderMap,
) -> Result<Response, ApiError> {
    let store = &state.service.store;
    let meta = store
        .artifact_meta(&job.id, name)
        .await?
        .ok_or_else(|| ApiError::not_found(&format!("artifact {name:?} of job {}", job.id)))?;
    let etag = format!("\"{}\"", meta.sha256);
    let len = u64::try_from(meta.bytes).unwrap_or(0);
    let if_none_match = headers.get(header::IF_NONE_MATCH).and_then(|v| v.to_str().ok());
    if if_none_match.is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*")) {
        return Ok(with_common(
            (StatusCode::NOT_MODIFIED, Body::empty()).into_response(),
            &meta,
            &etag,
        ));
    }
    let if_range_ok = headers
        .get(header::IF_RANGE)
        .and_then(|v| v.to_str().ok())
        .is_none_or(|v| v.trim() == etag);
    // A JSON document is always sent whole: a byte range of it is no JSON, yet would be labelled
    // `application/json` (HTTP lets a server ignore `Range`).
    let whole_only = meta.media_type == "application/json";
    let range = match headers.get(header::RANGE).and_then(|v| v.to_str().ok()) {
        Some(r) if if_range_ok && !whole_only => match parse_range(r, len) {
            Ok(range) => range,
            Err(Unsatisfiable) => {
                let mut e = ApiError::new(
                    416,
                    "range-not-satisfiable",
                    "Range not satisfiable",
                    format!("{r} is outside 0..{len}"),
                );
                e.retry_after_s = None;
                let mut response = e.into_response();
                if let Ok(v) = HeaderValue::from_str(&format!("bytes */{len}")) {
                    response.headers_mut().insert(header::CONTENT_RANGE, v);
                }
                return Ok(response);
            }
        },
        _ => None,
    };
    let (status, start, count) = match range {
        Some(r) => (StatusCode::PARTIAL_CONTENT, r.start, r.end - r.start + 1),
        None => (StatusCode::OK, 0, len),
    };
    let bytes = store
        .artifact_bytes(&job.id, name, start, count)
        .await?
        .ok_or_else(|| ApiError::not_found(&format!("artifact {name:?} of job {}", job.id)))?;
    let mut response = with_common((status, bytes).into_response(), &meta, &etag);
    if let Some(r) = range
        && let Ok(v) = HeaderValue::from_str(&format!("bytes {}-{}/{len}", r.start, r.end))
    {
        response.headers_mut().insert(header::CONTENT_RANGE, v);
    }
    Ok(response)
}

fn with_common(mut response: Response, meta: &ArtifactMeta, etag: &str) -> Response {
    let h = response.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&meta.media_type) {
        h.insert(header::CONTENT_TYPE, v);
    }
    if let Ok(v) = HeaderValue::from_str(etag) {
        h.insert(header::ETAG, v);
    }
    h.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, max-age=0, must-revalidate"),
    );
    if let Ok(v) =
        HeaderValue::from_str(&format!("attachment; filename=\"{}\"", meta.name.replace('"', "")))
    {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_follow_rfc_9110() {
        let r = |s, e| Ok(Some(ByteRange { start: s, end: e }));
        assert_eq!(parse_range("bytes=0-9", 100), r(0, 9));
        assert_eq!(parse_range("bytes=90-", 100), r(90, 99));
        assert_eq!(parse_range("bytes=-10", 100), r(90, 99));
        assert_eq!(parse_range("bytes=95-200", 100), r(95, 99));
        assert_eq!(parse_range("bytes=-200", 100), r(0, 99));
        assert_eq!(parse_range("bytes=100-", 100), Err(Unsatisfiable));
        assert_eq!(parse_range("bytes=5-2", 100), Err(Unsatisfiable));
        assert_eq!(parse_range("bytes=0-1,5-6", 100), Ok(None));
        assert_eq!(parse_range("items=0-1", 100), Ok(None));
        assert_eq!(parse_range("bytes=x-1", 100), Err(Unsatisfiable));
    }
}
