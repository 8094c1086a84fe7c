//! Queries on `inputs`: the uploaded files of a job, stored with the job row.

use sqlx::{Sqlite, Transaction};

use super::{StorageError, Store, sha256_hex};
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
    pub(super) async fn insert_input(
        tx: &mut Transaction<'static, Sqlite>,
        job: &JobId,
        input: &NewInput,
    ) -> Result<(), StorageError> {
        sqlx::query(
            "INSERT INTO inputs (job_id, part, idx, media_type, bytes, sha256, data) \
             VALUES (?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(job.as_str())
        .bind(&input.part)
        .bind(i64::from(input.index))
        .bind(&input.media_type)
        .bind(input.data.len() as i64)
        .bind(sha256_hex(&input.data))
        .bind(&input.data)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    /// All inputs of a job, in part-name then index order.
    pub async fn job_inputs(&self, job: &JobId) -> Result<Vec<StoredInput>, StorageError> {
        let rows: Vec<(String, i64, String, String, Vec<u8>)> = sqlx::query_as(
            "SELECT part, idx, media_type, sha256, data FROM inputs WHERE job_id = ? \
             ORDER BY part, idx",
        )
        .bind(job.as_str())
        .fetch_all(&self.pool)
        .await?;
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
