//! Queries on `artifacts`: every intermediate a pipeline writes, plus `result.json` and
//! `model.glb`, each row written with its bytes in one statement, and only while the writer
//! still holds the job's lease.

use super::{StorageError, Store, on_pool, sha256_hex};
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
    /// Store (or replace, within the same attempt) one artifact of a running job held by
    /// `lease_owner`. Returns `false`, writing nothing, when the lease is no longer the
    /// writer's: a superseded attempt never overwrites the artifacts of the one that took over.
    pub async fn put_artifact(
        &self,
        job: &JobId,
        lease_owner: &str,
        artifact: &NewArtifact,
    ) -> Result<bool, StorageError> {
        let written = on_pool!(self, |pool| {
            sqlx::query(
                "INSERT INTO artifacts (job_id, name, media_type, stage, bytes, sha256, created_at_ms, data) \
                 SELECT $1, $2, $3, $4, $5, $6, $7, $8 WHERE EXISTS \
                   (SELECT 1 FROM jobs WHERE id = $1 AND lease_owner = $9 AND status = 'running') \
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
            .bind(lease_owner)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok(written > 0)
    }

    /// Drop the artifacts of an earlier attempt before a job runs again.
    pub async fn clear_artifacts(&self, job: &JobId) -> Result<(), StorageError> {
        on_pool!(self, |pool| {
            sqlx::query("DELETE FROM artifacts WHERE job_id = $1")
                .bind(job.as_str())
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(())
    }

    pub async fn list_artifacts(&self, job: &JobId) -> Result<Vec<ArtifactMeta>, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query_as(
                "SELECT name, media_type, bytes, sha256, stage, created_at_ms FROM artifacts \
                 WHERE job_id = $1 ORDER BY created_at_ms, name",
            )
            .bind(job.as_str())
            .fetch_all(pool)
            .await?
        }))
    }

    pub async fn artifact_meta(
        &self,
        job: &JobId,
        name: &str,
    ) -> Result<Option<ArtifactMeta>, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query_as(
                "SELECT name, media_type, bytes, sha256, stage, created_at_ms FROM artifacts \
                 WHERE job_id = $1 AND name = $2",
            )
            .bind(job.as_str())
            .bind(name)
            .fetch_optional(pool)
            .await?
        }))
    }

    /// `len` bytes of an artifact from byte `start`, cut by the database without sending the
    /// rest (`substr` on a BLOB and on a BYTEA alike; both count from 1).
    pub async fn artifact_bytes(
        &self,
        job: &JobId,
        name: &str,
        start: u64,
        len: u64,
    ) -> Result<Option<Vec<u8>>, StorageError> {
        let start = i64::try_from(start).unwrap_or(i64::MAX - 1);
        let len = i64::try_from(len).unwrap_or(i64::MAX);
        Ok(on_pool!(self, |pool| {
            sqlx::query_scalar(
                "SELECT substr(data, CAST($1 AS INTEGER) + 1, CAST($2 AS INTEGER)) FROM artifacts \
                 WHERE job_id = $3 AND name = $4",
            )
            .bind(start)
            .bind(len)
            .bind(job.as_str())
            .bind(name)
            .fetch_optional(pool)
            .await?
        }))
    }

    /// `(name, sha256, data)` of every artifact of a job, for integrity checks.
    pub async fn artifact_digests(
        &self,
        job: &JobId,
    ) -> Result<Vec<(String, String, Vec<u8>)>, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query_as("SELECT name, sha256, data FROM artifacts WHERE job_id = $1")
                .bind(job.as_str())
                .fetch_all(pool)
                .await?
        }))
    }
}
