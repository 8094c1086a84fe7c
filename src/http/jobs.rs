//! `/v1/jobs`: create (multipart upload), list, get, cancel, delete.

use axum::Json;
use axum::extract::multipart::MultipartRejection;
use axum::extract::{Multipart, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use super::AppState;
use super::auth::Caller;
use super::error::ApiError;
use super::upload;
use crate::jobs::service::{CreateError, CreateRequest};
use crate::jobs::{JobId, JobRecord, JobStatus, JobView};
use crate::storage::{CancelOutcome, JobFilter, hex};

/// Parse the `{id}` of a path; an id that is not ours is simply not found.
pub fn parse_id(id: &str) -> Result<JobId, ApiError> {
    JobId::parse(id).ok_or_else(|| ApiError::not_found(&format!("job {id:?}")))
}

/// The job, if it exists for this caller.
pub async fn load(state: &AppState, caller: &Caller, id: &str) -> Result<JobRecord, ApiError> {
    let id = parse_id(id)?;
    state
        .service
        .store
        .get_job(&id, &caller.0)
        .await?
        .ok_or_else(|| ApiError::not_found(&format!("job {id}")))
}

fn job_response(status: StatusCode, job: &JobRecord) -> Response {
    let view = JobView::from(job);
    let mut response = (status, Json(&view)).into_response();
    if let Ok(location) = HeaderValue::from_str(&view.links.self_) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    response
}

pub async fn create(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, ApiError> {
    let multipart = multipart.map_err(|e| {
        ApiError::new(
            415,
            "unsupported-media-type",
            "Expected multipart/form-data",
            format!("Content-Type: {e}"),
        )
    })?;
    let key = match headers.get("idempotency-key") {
        None => None,
        Some(v) => {
            let key = v.to_str().ok().filter(|k| {
                !k.is_empty() && k.len() <= 255 && k.chars().all(|c| c.is_ascii_graphic())
            });
            Some(
                key.ok_or_else(|| {
                    ApiError::bad_parameter(
                        "Idempotency-Key",
                        "must be 1–255 visible ASCII characters",
                    )
                })?
                .to_owned(),
            )
        }
    };
    refuse_when_disk_is_low(&state)?;
    let _slot = state.uploads.clone().try_acquire_owned().map_err(|_| {
        let mut e = ApiError::new(
            429,
            "too-many-uploads",
            "Too many uploads at once",
            format!(
                "{} uploads are being received; try again shortly",
                state.service.limits.max_concurrent_uploads
            ),
        );
        e.retry_after_s = Some(1);
        e
    })?;
    let received = upload::receive(multipart, &state.service.limits, &state.upload_dir).await?;
    let request = CreateRequest {
        owner: &caller.0,
        manifest: &received.manifest,
        parts: &received.parts,
        idempotency: key.map(|k| (k, received.sha256.clone())),
    };
    let outcome = state.service.create(request).await;
    created_response(&state, outcome)
}

/// The answer to a create request, from an upload or an example: 202 with the Job (marked
/// `Idempotent-Replayed` when an earlier job was returned), or the problem.
pub fn created_response(
    state: &AppState,
    outcome: Result<(JobRecord, bool), CreateError>,
) -> Result<Response, ApiError> {
    match outcome {
        Ok((job, true)) => Ok(job_response(StatusCode::ACCEPTED, &job)),
        Ok((job, false)) => {
            let mut response = job_response(StatusCode::ACCEPTED, &job);
            response.headers_mut().insert("idempotent-replayed", HeaderValue::from_static("true"));
            Ok(response)
        }
        Err(CreateError::Rejected(problem)) => Err(problem.into()),
        Err(CreateError::Storage(e)) => Err(e.into()),
        Err(CreateError::QueueFull { depth }) => {
            let workers = state.service.workers.max(1) as u64;
            let mut e = ApiError::new(
                429,
                "queue-full",
                "The queue is full",
                format!("{depth} jobs are waiting; try again later"),
            );
            e.retry_after_s = Some((depth / workers).clamp(1, 60));
            Err(e)
        }
    }
}

/// 507 while the disk holding the data folder has less free space than the watermark, checked
/// before any byte of the upload is stored.
pub fn refuse_when_disk_is_low(state: &AppState) -> Result<(), ApiError> {
    let watermark = state.service.limits.min_free_bytes;
    let free = match fs4::available_space(&state.config.data_dir) {
        Ok(free) => free,
        Err(e) => {
            tracing::warn!(error = %e, "cannot read the free disk space; accepting the upload");
            return Ok(());
        }
    };
    if free >= watermark {
        return Ok(());
    }
    let mut e = ApiError::new(
        507,
        "insufficient-storage",
        "Not enough disk space",
        format!(
            "the data folder's disk has {free} bytes free, below the watermark of {watermark} \
             bytes (AVRECON_MIN_FREE_BYTES); finished jobs can be deleted to make room"
        ),
    );
    e.retry_after_s = Some(60);
    Err(e)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    status: Option<String>,
    kind: Option<String>,
    limit: Option<String>,
    cursor: Option<String>,
}

/// One page of jobs.
#[derive(Debug, serde::Serialize)]
pub struct JobPage {
    pub items: Vec<JobView>,
    pub next_cursor: Option<String>,
}

pub const DEFAULT_PAGE: u32 = 20;
pub const MAX_PAGE: u32 = 100;

fn decode_cursor(cursor: &str) -> Option<(i64, String)> {
    let bytes: Option<Vec<u8>> = (0..cursor.len())
        .step_by(2)
        .map(|i| cursor.get(i..i + 2).and_then(|h| u8::from_str_radix(h, 16).ok()))
        .collect();
    let text = String::from_utf8(bytes?).ok()?;
    let (ms, id) = text.split_once(':')?;
    Some((ms.parse().ok()?, JobId::parse(id)?.to_string()))
}

pub async fn list(
    State(state): State<AppState>,
    caller: Caller,
    query: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<JobPage>, ApiError> {
    let Query(q) = query.map_err(|e| ApiError::bad_parameter("query", e.body_text()))?;
    let status = match q.status.as_deref() {
        None => None,
        Some(s) => Some(JobStatus::parse(s).ok_or_else(|| {
            ApiError::bad_parameter(
                "status",
                format!("{s:?} is not one of queued, running, succeeded, failed, cancelled"),
            )
        })?),
    };
    let limit = match q.limit.as_deref() {
        None => DEFAULT_PAGE,
        Some(l) => {
            l.parse::<u32>().ok().filter(|l| (1..=MAX_PAGE).contains(l)).ok_or_else(|| {
                ApiError::bad_parameter("limit", format!("must be an integer from 1 to {MAX_PAGE}"))
            })?
        }
    };
    let after = match q.cursor.as_deref() {
        None => None,
        Some(c) => Some(decode_cursor(c).ok_or_else(|| {
            ApiError::bad_parameter("cursor", "not a cursor this service issued")
        })?),
    };
    let filter =
        JobFilter { owner: caller.0.clone(), status, kind: q.kind, after, limit: limit + 1 };
    let mut jobs = state.service.store.list_jobs(&filter).await?;
    let more = jobs.len() > limit as usize;
    jobs.truncate(limit as usize);
    let next_cursor = if more {
        jobs.last().map(|j| hex(format!("{}:{}", j.created_at_ms, j.id).as_bytes()))
    } else {
        None
    };
    Ok(Json(JobPage { items: jobs.iter().map(JobView::from).collect(), next_cursor }))
}

pub async fn get(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    Ok(Json(JobView::from(&load(&state, &caller, &id).await?)))
}

pub async fn cancel(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    match state.service.cancel(&id, &caller.0).await? {
        CancelOutcome::Cancelled(job) | CancelOutcome::Requested(job) => {
            Ok(job_response(StatusCode::ACCEPTED, &job))
        }
        CancelOutcome::AlreadyFinal(job) => Err(ApiError::new(
            409,
            "job-final",
            "The job has already ended",
            format!("job {} is {}; there is nothing to cancel", job.id, job.status.as_str()),
        )),
        CancelOutcome::NotFound => Err(ApiError::not_found(&format!("job {id}"))),
    }
}

pub async fn delete(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    let id = parse_id(&id)?;
    if state.service.delete(&id, &caller.0).await? {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::not_found(&format!("job {id}")))
    }
}
