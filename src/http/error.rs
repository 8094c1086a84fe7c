//! `ApiError`: the one place an error becomes an HTTP response, always RFC 9457
//! `application/problem+json`. Internal errors are logged here, once, and answered with a
//! generic 500 that leaks nothing.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::problem::{FieldError, Problem};
use crate::storage::StorageError;

/// A problem to answer with, plus any extra headers (e.g. `Retry-After`).
#[derive(Debug)]
pub struct ApiError {
    pub problem: Problem,
    pub retry_after_s: Option<u64>,
}

impl ApiError {
    pub fn new(status: u16, slug: &str, title: &str, detail: impl Into<String>) -> Self {
        Problem::new(status, slug, title, detail).into()
    }

    pub fn not_found(what: &str) -> Self {
        Self::new(404, "not-found", "Not found", format!("{what} does not exist"))
    }

    /// A 400 for a bad query parameter or header, naming it.
    pub fn bad_parameter(field: &str, message: impl Into<String>) -> Self {
        let message = message.into();
        Problem::new(400, "bad-request", "Bad request", format!("{field}: {message}"))
            .with_errors(vec![FieldError::new(field, message)])
            .into()
    }
}

impl From<Problem> for ApiError {
    fn from(problem: Problem) -> Self {
        Self { problem, retry_after_s: None }
    }
}

/// `Retry-After` of a 503 while the database does not answer, seconds.
const DATABASE_RETRY_AFTER_S: u64 = 5;

impl From<StorageError> for ApiError {
    fn from(e: StorageError) -> Self {
        if e.is_unavailable() {
            tracing::warn!(error = %e, "database unavailable");
            let mut err = Self::new(
                503,
                "database-unavailable",
                "Database unavailable",
                "the service cannot reach its database just now; retry after the given seconds",
            );
            err.retry_after_s = Some(DATABASE_RETRY_AFTER_S);
            return err;
        }
        tracing::error!(error = %e, "storage error");
        Self::new(500, "internal", "Internal error", "the service could not complete the request")
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status =
            StatusCode::from_u16(self.problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_vec(&self.problem).unwrap_or_default();
        let mut response = (status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/problem+json"));
        if let Some(s) = self.retry_after_s {
            headers.insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        response
    }
}
