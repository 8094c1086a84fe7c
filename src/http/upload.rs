//! Receiving `POST /v1/jobs`: the multipart body streamed part by part into temporary files
//! while byte counts are enforced per part and per request, and a digest of the whole request
//! is taken for `Idempotency-Key`. Client file names are never used on disk.

use std::path::Path;

use axum::extract::Multipart;
use axum::extract::multipart::MultipartError;
use sha2::{Digest, Sha256};
use tokio::io::AsyncWriteExt;

use super::error::ApiError;
use crate::config::Limits;
use crate::core::formats::sniff_media_type;
use crate::jobs::pipeline::UploadedPart;
use crate::problem::{FieldError, Problem};
use crate::storage::hex;

/// A received request: the manifest, the file parts in a temporary folder that is removed when
/// this is dropped, and the request digest.
pub struct Received {
    pub manifest: Vec<u8>,
    pub parts: Vec<UploadedPart>,
    pub sha256: String,
    _dir: tempfile::TempDir,
}

fn too_large(field: &str, message: String) -> ApiError {
    Problem::new(413, "too-large", "Upload too large", format!("{field}: {message}"))
        .with_errors(vec![FieldError::new(field, message)])
        .into()
}

/// The two clocks of an upload: the whole request has `upload_timeout_seconds`, and each read
/// (the next part, the next chunk) has `upload_stall_seconds`, so a client that stops sending
/// cannot hold a connection, a temporary file and an upload slot for ever.
struct Clock {
    deadline: tokio::time::Instant,
    stall: std::time::Duration,
    limits: (u64, u64),
}

impl Clock {
    fn start(limits: &Limits) -> Self {
        let total = std::time::Duration::from_secs(limits.upload_timeout_seconds);
        Self {
            deadline: tokio::time::Instant::now() + total,
            stall: std::time::Duration::from_secs(limits.upload_stall_seconds),
            limits: (limits.upload_stall_seconds, limits.upload_timeout_seconds),
        }
    }

    async fn within<T>(&self, field: &str, read: impl Future<Output = T>) -> Result<T, ApiError> {
        let until = self.deadline.min(tokio::time::Instant::now() + self.stall);
        tokio::time::timeout_at(until, read).await.map_err(|_| {
            let message = if tokio::time::Instant::now() >= self.deadline {
                format!("the upload took longer than {} s", self.limits.1)
            } else {
                format!("nothing was received for {} s", self.limits.0)
            };
            Problem::new(408, "upload-timeout", "Upload timed out", format!("{field}: {message}"))
                .with_errors(vec![FieldError::new(field, message)])
                .into()
        })
    }
}

fn malformed(field: &str, e: &MultipartError, limits: &Limits) -> ApiError {
    if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
        return too_large(
            field,
            format!("the request is over the limit of {} bytes", limits.max_upload_bytes),
        );
    }
    Problem::new(
        400,
        "malformed-multipart",
        "Malformed multipart body",
        format!("{field}: {}", e.body_text()),
    )
    .with_errors(vec![FieldError::new(field, e.body_text())])
    .into()
}

/// Stream every part of `multipart` to disk under `tmp_root`.
///
/// # Errors
/// 400 for a malformed body or part without a name, 413 for a part or request over its limit,
/// 422 for a missing manifest or an empty file.
pub async fn receive(
    mut multipart: Multipart,
    limits: &Limits,
    tmp_root: &Path,
) -> Result<Received, ApiError> {
    let internal = |e: std::io::Error| {
        tracing::error!(error = %e, "cannot write upload to disk");
        ApiError::new(500, "internal", "Internal error", "the upload could not be stored")
    };
    tokio::fs::create_dir_all(tmp_root).await.map_err(internal)?;
    let dir = tempfile::Builder::new().prefix("upload-").tempdir_in(tmp_root).map_err(internal)?;
    let mut digest = Sha256::new();
    let mut manifest: Option<Vec<u8>> = None;
    let mut parts: Vec<UploadedPart> = Vec::new();
    let mut total: u64 = 0;
    let clock = Clock::start(limits);
    loop {
        let next = clock
            .within("body", multipart.next_field())
            .await?
            .map_err(|e| malformed("body", &e, limits))?;
        let Some(mut field) = next else { break };
        let Some(name) = field.name().map(str::to_owned) else {
            return Err(ApiError::bad_parameter("body", "a multipart part has no name"));
        };
        if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            || name.len() > 64
        {
            return Err(ApiError::bad_parameter(
                "body",
                format!("part name {name:?} is not a valid field name"),
            ));
        }
        if name == "manifest" {
            if manifest.is_some() {
                return Err(
                    Problem::invalid("manifest", "exactly one manifest part is expected").into()
                );
            }
            let mut bytes = Vec::new();
            while let Some(chunk) = clock
                .within("manifest", field.chunk())
                .await?
                .map_err(|e| malformed("manifest", &e, limits))?
            {
                total += chunk.len() as u64;
                if bytes.len() + chunk.len() > limits.max_manifest_bytes as usize {
                    return Err(too_large(
                        "manifest",
                        format!(
                            "the manifest is over the limit of {} bytes",
                            limits.max_manifest_bytes
                        ),
                    ));
                }
                bytes.extend_from_slice(&chunk);
            }
            digest.update(b"manifest\0");
            digest.update((bytes.len() as u64).to_le_bytes());
            digest.update(&bytes);
            manifest = Some(bytes);
            continue;
        }
        if parts.len() >= limits.max_parts {
            return Err(too_large(
                &name,
                format!("more than {} file parts in one request", limits.max_parts),
            ));
        }
        let index = parts.iter().filter(|p| p.part == name).count() as u32;
        let label = if index == 0 { name.clone() } else { format!("{name}[{index}]") };
        let path = dir.path().join(format!("part-{}", parts.len()));
        let mut file = tokio::fs::File::create(&path).await.map_err(internal)?;
        let mut part_digest = Sha256::new();
        let mut bytes: u64 = 0;
        let mut prefix: Vec<u8> = Vec::with_capacity(64);
        while let Some(chunk) =
            clock.within(&label, field.chunk()).await?.map_err(|e| malformed(&label, &e, limits))?
        {
            bytes += chunk.len() as u64;
            total += chunk.len() as u64;
            if bytes > limits.max_part_bytes {
                return Err(too_large(
                    &label,
                    format!(
                        "the file is over the limit of {} bytes per part",
                        limits.max_part_bytes
                    ),
                ));
            }
            if total > limits.max_upload_bytes {
                return Err(too_large(
                    &label,
                    format!("the request is over the limit of {} bytes", limits.max_upload_bytes),
                ));
            }
            if prefix.len() < 64 {
                let take = (64 - prefix.len()).min(chunk.len());
                prefix.extend_from_slice(&chunk[..take]);
            }
            part_digest.update(&chunk);
            file.write_all(&chunk).await.map_err(internal)?;
        }
        file.flush().await.map_err(internal)?;
        if bytes == 0 {
            return Err(Problem::invalid(label, "the file is empty").into());
        }
        digest.update(name.as_bytes());
        digest.update(b"\0");
        digest.update(part_digest.finalize());
        parts.push(UploadedPart {
            part: name,
            index,
            path,
            bytes,
            media_type: sniff_media_type(&prefix).to_owned(),
        });
    }
    let manifest = manifest.ok_or_else(|| {
        ApiError::from(Problem::invalid("manifest", "the manifest part is missing"))
    })?;
    Ok(Received { manifest, parts, sha256: hex(&digest.finalize()), _dir: dir })
}
