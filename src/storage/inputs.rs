//! Queries on `inputs`: the uploaded files of a job, stored with the job row (the insert is part
//! of [`Store::create_job`]'s transaction).

use super::{StorageError, Store, on_pool, sha256_hex};
use crate::domain::JobId;

/// One uploaded file to store: the multipart part name, its position among parts of that name,
/// the sniffed media type and the bytes.
#[derive(Debug, Clone)]
pub struct NewInput {
    pub part: String,
    pub index: u32,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// A stored input as a pipeline receives it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredInput {
    pub part: String,
    pub index: u32,
    pub media_type: String,
    pub sha256: String,
    pub data: Vec<u8>,
}

impl Store {
    /// All inputs of a job, in part-name then index order.
    pub async fn job_inputs(&self, job: &JobId) -> Result<Vec<StoredInput>, StorageError> {
        let rows: Vec<(String, i64, String, String, Vec<u8>)> = on_pool!(self, |pool| {
            sqlx::query_as(
                "SELECT part, idx, media_type, sha256, data FROM inputs WHERE job_id = $1 \
                 ORDER BY part, idx",
            )
            .bind(job.as_str())
            .fetch_all(pool)
            .await?
        });
        rows.into_iter()
            .map(|(part, index, media_type, sha256, data)| {
                if sha256_hex(&data) != sha256 {
                    return Err(StorageError::Corrupt(format!(
                        "input {part}[{index}] of job {job} does not match its SHA-256"
                    )));
                }
                Ok(StoredInput {
                    part,
                    index: index.try_into().unwrap_or(0),
                    media_type,
                    sha256,
                    data,
                })
            })
            .collect()
    }
}
