//! The RFC 9457 problem object: the one error shape of the API, used for rejected requests and
//! for the `error` of a failed job. It knows nothing about HTTP frameworks; `http::error` turns
//! it into a response.

use serde::{Deserialize, Serialize};

/// One thing wrong with a request: the multipart part (`top`, `rir[3]`) or JSON pointer into the
/// manifest (`/audio/array/preset`) at fault, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self { field: field.into(), message: message.into() }
    }
}

/// `{type, title, status, detail, errors}` as in SPEC §2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    #[serde(rename = "type")]
    pub type_uri: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    #[serde(default)]
    pub errors: Vec<FieldError>,
}

impl Problem {
    /// A problem of type `/problems/{slug}` (relative to the service; documented in openapi.yaml).
    pub fn new(status: u16, slug: &str, title: &str, detail: impl Into<String>) -> Self {
        Self {
            type_uri: format!("/problems/{slug}"),
            title: title.to_owned(),
            status,
            detail: detail.into(),
            errors: Vec::new(),
        }
    }

    /// 422 with one field at fault: the usual shape of a validation failure.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        let error = FieldError::new(field, message);
        Self::new(
            422,
            "invalid-input",
            "The upload is not valid",
            format!("{}: {}", error.field, error.message),
        )
        .with_errors(vec![error])
    }

    /// 422 with several fields at fault.
    pub fn invalid_fields(errors: Vec<FieldError>) -> Self {
        let detail = match errors.as_slice() {
            [one] => format!("{}: {}", one.field, one.message),
            many => format!("{} problems with the upload; see errors", many.len()),
        };
        Self::new(422, "invalid-input", "The upload is not valid", detail).with_errors(errors)
    }

    pub fn with_errors(mut self, errors: Vec<FieldError>) -> Self {
        self.errors = errors;
        self
    }

    pub fn with_status(mut self, status: u16) -> Self {
        self.status = status;
        self
    }
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}): {}", self.title, self.status, self.detail)
    }
}
