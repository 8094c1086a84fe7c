//! Queries on `artifacts`: every intermediate a pipeline writes, plus `result.json` and
//! `model.glb`, each row written with its bytes in one statement.

use super::{StorageError, Store, sha256_hex};
use crate::domain::{JobId, now_ms};

/// An artifact to store.
#[derive(Debug, Clone)]
pub struct NewArtifact {
    pub name: String,
    pub media_type: String,
    pub stage: String,
    pub data: Vec<u8>,
}

/// What `GET …/artifacts` lists.
#[derive(Debug, Clone, PartialEq, serde::Serialize, sqlx::FromRow)]
pub struct ArtifactMeta {
    pub name: String,
    pub media_type: String,
    pub bytes: i64,
    pub sha256: String,
    pub stage: String,
    #[serde(skip)]
    pub created_at_ms: i64,
}

impl Store {
    /// Store (or replace, on a retried attempt) one artifact of a running job.
    pub async fn put_artifact(
        &self,
        job: &JobId,
        artifact: &NewArtifact,
    ) -> Result<(), StorageError> {
        sqlx::query(
            "INSERT INTO artifacts (job_id, name, media_type, stage, bytes, sha256, created_at_ms, data) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?) \
             ON CONFLICT (job_id, name) DO UPDATE SET media_type = excluded.media_type, \
               stage = excluded.stage, bytes = excluded.bytes, sha256 = excluded.sha256, \
               created_at_ms = excluded.created_at_ms, data = excluded.data",
        )
        .bind(job.as_str())
        .bind(&artifact.name)
        .bind(&artifact.media_type)
        .bind(&artifact.stage)
        .bind(artifact.data.len() as i64)
        .bind(sha256_hex(&artifact.data))
        .bind(now_ms())
        .bind(&artifact.data)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Drop the artifacts of an earlier attempt before a job runs again.
    pub async fn clear_artifacts(&self, job: &JobId) -> Result<(), StorageError> {
        sqlx::query("DELETE FROM artifacts WHERE job_id = ?")
            .bind(job.as_str())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn list_artifacts(&self, job: &JobId) -> Result<Vec<ArtifactMeta>, StorageError> {
        Ok(sqlx::query_as(
            "SELECT name, media_type, bytes, sha256, stage, created_at_ms FROM artifacts \
             WHERE job_id = ? ORDER BY created_at_ms, name",
        )
        .bind(job.as_str())
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn artifact_meta(
        &self,
        job: &JobId,
        name: &str,
    ) -> Result<Option<ArtifactMeta>, StorageError> {
        Ok(sqlx::query_as(
            "SELECT name, media_type, bytes, sha256, stage, created_at_ms FROM artifacts \
             WHERE job_id = ? AND name = ?",
        )
        .bind(job.as_str())
        .bind(name)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// `len` bytes of an artifact from byte `start`, read by SQLite without loading the rest.
    pub async fn artifact_bytes(
        &self,
        job: &JobId,
        name: &str,
        start: u64,
        len: u64,
    ) -> Result<Option<Vec<u8>>, StorageError> {
        Ok(sqlx::query_scalar(
            "SELECT substr(data, ? + 1, ?) FROM artifacts WHERE job_id = ? AND name = ?",
        )
        .bind(start as i64)
        .bind(len as i64)
        .bind(job.as_str())
        .bind(name)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// `(sha256, data)` of every artifact of a job, for integrity checks.
    pub async fn artifact_digests(
        &self,
        job: &JobId,
    ) -> Result<Vec<(String, String, Vec<u8>)>, StorageError> {
        Ok(sqlx::query_as("SELECT name, sha256, data FROM artifacts WHERE job_id = ?")
            .bind(job.as_str())
            .fetch_all(&self.pool)
            .await?)
    }
}
