//! Queries on `jobs`, `job_transitions` and `idempotency_keys`: creating a job with its inputs in
//! one transaction, listing with cursor pagination, claiming with a lease, heartbeats, progress,
//! finishing, cancelling, deleting and recovering jobs whose worker died.

use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use super::{NewInput, StorageError, Store};
use crate::domain::{JobId, JobRecord, JobStatus, now_ms};
use crate::problem::Problem;

/// The columns every job query returns, in the order [`job_from_row`] reads them.
macro_rules! job_columns {
    () => {
        "id, kind, name, owner, status, stage, progress, created_at_ms, started_at_ms, \
         finished_at_ms, attempts, error, cancel_requested"
    };
}

fn job_from_row(row: &SqliteRow) -> Result<JobRecord, StorageError> {
    let status: String = row.try_get("status")?;
    let error: Option<String> = row.try_get("error")?;
    let id: String = row.try_get("id")?;
    Ok(JobRecord {
        id: JobId::parse(&id).ok_or_else(|| StorageError::Corrupt(format!("job id {id:?}")))?,
        kind: row.try_get("kind")?,
        name: row.try_get("name")?,
        owner: row.try_get("owner")?,
        status: JobStatus::parse(&status)
            .ok_or_else(|| StorageError::Corrupt(format!("job status {status:?}")))?,
        stage: row.try_get("stage")?,
        progress: row.try_get("progress")?,
        created_at_ms: row.try_get("created_at_ms")?,
        started_at_ms: row.try_get("started_at_ms")?,
        finished_at_ms: row.try_get("finished_at_ms")?,
        attempts: row.try_get::<i64, _>("attempts")?.try_into().unwrap_or(u32::MAX),
        error: match error {
            Some(json) => Some(
                serde_json::from_str::<Problem>(&json)
                    .map_err(|e| StorageError::Corrupt(format!("job error: {e}")))?,
            ),
            None => None,
        },
        cancel_requested: row.try_get::<i64, _>("cancel_requested")? != 0,
    })
}

/// A job to create, with its inputs already validated and read into memory.
#[derive(Debug)]
pub struct NewJob {
    pub id: JobId,
    pub kind: String,
    pub name: Option<String>,
    pub owner: String,
    pub manifest: Vec<u8>,
    pub inputs: Vec<NewInput>,
    /// `(Idempotency-Key, SHA-256 of the request)`.
    pub idempotency: Option<(String, String)>,
}

#[derive(Debug)]
pub enum CreateOutcome {
    Created(JobRecord),
    /// The same key and request were seen before: the earlier job.
    Existing(JobRecord),
    /// The same key was used for a different request.
    KeyReused {
        job_id: JobId,
    },
    /// The queue already holds `max_queue` jobs.
    QueueFull {
        depth: u64,
    },
}

#[derive(Debug)]
pub enum CancelOutcome {
    /// A queued job, now cancelled.
    Cancelled(JobRecord),
    /// A running job, flagged; its worker stops at its next check.
    Requested(JobRecord),
    /// Already final: nothing to cancel.
    AlreadyFinal(JobRecord),
    NotFound,
}

/// Filters and page of `GET /v1/jobs`. The cursor is the `(created_at_ms, id)` of the last job of
/// the previous page.
#[derive(Debug, Clone, Default)]
pub struct JobFilter {
    pub owner: String,
    pub status: Option<JobStatus>,
    pub kind: Option<String>,
    pub after: Option<(i64, String)>,
    pub limit: u32,
}

/// Jobs per status, and the number waiting.
#[derive(Debug, Clone, Default)]
pub struct StatusCounts {
    pub by_status: Vec<(JobStatus, i64)>,
}

impl StatusCounts {
    pub fn get(&self, status: JobStatus) -> i64 {
        self.by_status.iter().find(|(s, _)| *s == status).map_or(0, |(_, n)| *n)
    }
}

const INSERT_TRANSITION: &str = "INSERT INTO job_transitions (job_id, seq, at_ms, status, detail) \
     VALUES (?1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_transitions WHERE job_id = ?1), ?2, ?3, ?4)";

impl Store {
    /// Create a job, its inputs and its idempotency key in one transaction, unless the key was
    /// seen before or the queue is full.
    ///
    /// # Errors
    /// Database errors only; the business outcomes are [`CreateOutcome`] variants.
    pub async fn create_job(
        &self,
        job: NewJob,
        max_queue: u64,
    ) -> Result<CreateOutcome, StorageError> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        if let Some((key, request_sha)) = &job.idempotency {
            let seen: Option<(String, String)> = sqlx::query_as(
                "SELECT job_id, request_sha256 FROM idempotency_keys WHERE owner = ? AND key = ?",
            )
            .bind(&job.owner)
            .bind(key)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some((job_id, seen_sha)) = seen {
                let job_id = JobId::parse(&job_id)
                    .ok_or_else(|| StorageError::Corrupt(format!("job id {job_id:?}")))?;
                if &seen_sha != request_sha {
                    return Ok(CreateOutcome::KeyReused { job_id });
                }
                let row =
                    sqlx::query(concat!("SELECT ", job_columns!(), " FROM jobs WHERE id = ?"))
                        .bind(job_id.as_str())
                        .fetch_one(&mut *tx)
                        .await?;
                return Ok(CreateOutcome::Existing(job_from_row(&row)?));
            }
        }
        let depth: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
            .fetch_one(&mut *tx)
            .await?;
        let depth = u64::try_from(depth).unwrap_or(0);
        if depth >= max_queue {
            return Ok(CreateOutcome::QueueFull { depth });
        }
        let now = now_ms();
        let row = sqlx::query(concat!(
            "INSERT INTO jobs (id, kind, name, owner, status, stage, created_at_ms, manifest) \
             VALUES (?, ?, ?, ?, 'queued', 'queued', ?, ?) RETURNING ",
            job_columns!()
        ))
        .bind(job.id.as_str())
        .bind(&job.kind)
        .bind(&job.name)
        .bind(&job.owner)
        .bind(now)
        .bind(&job.manifest)
        .fetch_one(&mut *tx)
        .await?;
        let record = job_from_row(&row)?;
        sqlx::query(INSERT_TRANSITION)
            .bind(job.id.as_str())
            .bind(now)
            .bind("queued")
            .bind(Option::<String>::None)
            .execute(&mut *tx)
            .await?;
        for input in &job.inputs {
            Self::insert_input(&mut tx, &job.id, input).await?;
        }
        if let Some((key, request_sha)) = &job.idempotency {
            sqlx::query(
                "INSERT INTO idempotency_keys (owner, key, request_sha256, job_id, created_at_ms) \
                 VALUES (?, ?, ?, ?, ?)",
            )
            .bind(&job.owner)
            .bind(key)
            .bind(request_sha)
            .bind(job.id.as_str())
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(CreateOutcome::Created(record))
    }

    /// The job, if it exists and belongs to `owner`.
    pub async fn get_job(
        &self,
        id: &JobId,
        owner: &str,
    ) -> Result<Option<JobRecord>, StorageError> {
        let row = sqlx::query(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE id = ? AND owner = ?"
        ))
        .bind(id.as_str())
        .bind(owner)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(job_from_row).transpose()
    }

    /// The stored manifest of a job.
    pub async fn job_manifest(&self, id: &JobId) -> Result<Option<Vec<u8>>, StorageError> {
        Ok(sqlx::query_scalar("SELECT manifest FROM jobs WHERE id = ?")
            .bind(id.as_str())
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Newest first, filtered, one page of at most `filter.limit` jobs.
    pub async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StorageError> {
        let (after_ms, after_id) = filter.after.clone().unzip();
        let rows = sqlx::query(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE owner = ?1 AND (?2 IS NULL OR status = ?2) AND (?3 IS NULL OR kind = ?3) \
              AND (?4 IS NULL OR (created_at_ms, id) < (?4, ?5)) \
              ORDER BY created_at_ms DESC, id DESC LIMIT ?6"
        ))
        .bind(&filter.owner)
        .bind(filter.status.map(JobStatus::as_str))
        .bind(&filter.kind)
        .bind(after_ms)
        .bind(after_id)
        .bind(i64::from(filter.limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// Every job of every owner, oldest first (`avrecon check`).
    pub async fn all_jobs(&self) -> Result<Vec<JobRecord>, StorageError> {
        let rows =
            sqlx::query(concat!("SELECT ", job_columns!(), " FROM jobs ORDER BY created_at_ms"))
                .fetch_all(&self.pool)
                .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// Take the oldest queued job for `worker`, holding a lease until `lease_until_ms`.
    pub async fn claim_next(
        &self,
        worker: &str,
        lease_until_ms: i64,
    ) -> Result<Option<JobRecord>, StorageError> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let now = now_ms();
        let row = sqlx::query(concat!(
            "UPDATE jobs SET status = 'running', stage = 'starting', progress = 0, \
               attempts = attempts + 1, started_at_ms = COALESCE(started_at_ms, ?1), \
               lease_owner = ?2, lease_expires_ms = ?3, timings = '{}' \
             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' \
                         ORDER BY created_at_ms, id LIMIT 1) \
             RETURNING ",
            job_columns!()
        ))
        .bind(now)
        .bind(worker)
        .bind(lease_until_ms)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let job = job_from_row(&row)?;
        sqlx::query(INSERT_TRANSITION)
            .bind(job.id.as_str())
            .bind(now)
            .bind("running")
            .bind(format!("attempt {} on {worker}", job.attempts))
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(job))
    }

    /// Extend the lease of a running job. Returns `Some(cancel_requested)` while the lease is
    /// still `worker`'s, `None` when it was lost (the job was re-queued or deleted).
    pub async fn renew_lease(
        &self,
        id: &JobId,
        worker: &str,
        lease_until_ms: i64,
    ) -> Result<Option<bool>, StorageError> {
        let flag: Option<i64> = sqlx::query_scalar(
            "UPDATE jobs SET lease_expires_ms = ? WHERE id = ? AND lease_owner = ? \
             AND status = 'running' RETURNING cancel_requested",
        )
        .bind(lease_until_ms)
        .bind(id.as_str())
        .bind(worker)
        .fetch_optional(&self.pool)
        .await?;
        Ok(flag.map(|f| f != 0))
    }

    /// Record stage and progress of a running job held by `worker`; `timings` is the JSON object
    /// of finished stage durations. Returns the updated job, `None` if the lease was lost.
    pub async fn set_progress(
        &self,
        id: &JobId,
        worker: &str,
        stage: &str,
        progress: f64,
        timings: &str,
    ) -> Result<Option<JobRecord>, StorageError> {
        let row = sqlx::query(concat!(
            "UPDATE jobs SET stage = ?, progress = ?, timings = ? \
             WHERE id = ? AND lease_owner = ? AND status = 'running' RETURNING ",
            job_columns!()
        ))
        .bind(stage)
        .bind(progress.clamp(0.0, 1.0))
        .bind(timings)
        .bind(id.as_str())
        .bind(worker)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(job_from_row).transpose()
    }

    /// End a running job held by `worker` in a final state. Returns `None` if the lease was lost.
    pub async fn finish_job(
        &self,
        id: &JobId,
        worker: &str,
        status: JobStatus,
        error: Option<&Problem>,
        timings: &str,
    ) -> Result<Option<JobRecord>, StorageError> {
        debug_assert!(status.is_final());
        let error = error.map(|p| serde_json::to_string(p).unwrap_or_default());
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let now = now_ms();
        let row = sqlx::query(concat!(
            "UPDATE jobs SET status = ?, error = ?, finished_at_ms = ?, timings = ?, \
               progress = CASE WHEN ? = 'succeeded' THEN 1.0 ELSE progress END, \
               lease_owner = NULL, lease_expires_ms = NULL \
             WHERE id = ? AND lease_owner = ? AND status = 'running' RETURNING ",
            job_columns!()
        ))
        .bind(status.as_str())
        .bind(&error)
        .bind(now)
        .bind(timings)
        .bind(status.as_str())
        .bind(id.as_str())
        .bind(worker)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        sqlx::query(INSERT_TRANSITION)
            .bind(id.as_str())
            .bind(now)
            .bind(status.as_str())
            .bind(&error)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        job_from_row(&row).map(Some)
    }

    /// Cancel a queued job at once, or flag a running one for its worker.
    pub async fn cancel_job(&self, id: &JobId, owner: &str) -> Result<CancelOutcome, StorageError> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let row = sqlx::query(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE id = ? AND owner = ?"
        ))
        .bind(id.as_str())
        .bind(owner)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Ok(CancelOutcome::NotFound);
        };
        let job = job_from_row(&row)?;
        let now = now_ms();
        let outcome = match job.status {
            s if s.is_final() => return Ok(CancelOutcome::AlreadyFinal(job)),
            JobStatus::Queued => {
                let row = sqlx::query(concat!(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at_ms = ?, \
                       lease_owner = NULL, lease_expires_ms = NULL WHERE id = ? RETURNING ",
                    job_columns!()
                ))
                .bind(now)
                .bind(id.as_str())
                .fetch_one(&mut *tx)
                .await?;
                sqlx::query(INSERT_TRANSITION)
                    .bind(id.as_str())
                    .bind(now)
                    .bind("cancelled")
                    .bind("cancelled while queued")
                    .execute(&mut *tx)
                    .await?;
                CancelOutcome::Cancelled(job_from_row(&row)?)
            }
            _ => {
                let row = sqlx::query(concat!(
                    "UPDATE jobs SET cancel_requested = 1 WHERE id = ? RETURNING ",
                    job_columns!()
                ))
                .bind(id.as_str())
                .fetch_one(&mut *tx)
                .await?;
                CancelOutcome::Requested(job_from_row(&row)?)
            }
        };
        tx.commit().await?;
        Ok(outcome)
    }

    /// Delete a job and, through the foreign keys, everything it owns. Returns whether it existed.
    pub async fn delete_job(&self, id: &JobId, owner: &str) -> Result<bool, StorageError> {
        let done = sqlx::query("DELETE FROM jobs WHERE id = ? AND owner = ?")
            .bind(id.as_str())
            .bind(owner)
            .execute(&self.pool)
            .await?;
        Ok(done.rows_affected() > 0)
    }

    /// Delete every finished job (succeeded, failed, cancelled) that finished before `cutoff_ms`,
    /// with its inputs and artifacts. Returns how many were deleted.
    pub async fn delete_finished_before(&self, cutoff_ms: i64) -> Result<u64, StorageError> {
        let done = sqlx::query(
            "DELETE FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') \
             AND finished_at_ms IS NOT NULL AND finished_at_ms < ?",
        )
        .bind(cutoff_ms)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected())
    }

    /// Put running jobs back in the queue: all of them (`expired_before_ms = None`, at start-up,
    /// when no worker of this process holds a lease yet) or those whose lease ran out. A job
    /// that has used up `max_attempts` fails instead; a job whose cancel was requested is
    /// cancelled. Returns the jobs changed.
    pub async fn recover_running(
        &self,
        expired_before_ms: Option<i64>,
        max_attempts: u32,
    ) -> Result<Vec<JobRecord>, StorageError> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let ids: Vec<String> = sqlx::query_scalar(
            "SELECT id FROM jobs WHERE status = 'running' \
             AND (?1 IS NULL OR lease_expires_ms IS NULL OR lease_expires_ms < ?1)",
        )
        .bind(expired_before_ms)
        .fetch_all(&mut *tx)
        .await?;
        let now = now_ms();
        let mut changed = Vec::with_capacity(ids.len());
        for id in ids {
            let lost = Problem::new(
                500,
                "worker-lost",
                "The job's worker stopped repeatedly",
                format!("the worker running this job died {max_attempts} times; giving up"),
            );
            let lost = serde_json::to_string(&lost).unwrap_or_default();
            let row = sqlx::query(concat!(
                "UPDATE jobs SET \
                   status = CASE WHEN cancel_requested = 1 THEN 'cancelled' \
                                 WHEN attempts >= ?1 THEN 'failed' ELSE 'queued' END, \
                   error = CASE WHEN cancel_requested = 0 AND attempts >= ?1 THEN ?2 ELSE error END, \
                   finished_at_ms = CASE WHEN cancel_requested = 1 OR attempts >= ?1 THEN ?3 END, \
                   stage = CASE WHEN cancel_requested = 1 OR attempts >= ?1 THEN stage ELSE 'queued' END, \
                   progress = CASE WHEN cancel_requested = 1 OR attempts >= ?1 THEN progress ELSE 0 END, \
                   lease_owner = NULL, lease_expires_ms = NULL \
                 WHERE id = ?4 RETURNING ",
                job_columns!()
            ))
            .bind(i64::from(max_attempts))
            .bind(&lost)
            .bind(now)
            .bind(&id)
            .fetch_one(&mut *tx)
            .await?;
            let job = job_from_row(&row)?;
            sqlx::query(INSERT_TRANSITION)
                .bind(&id)
                .bind(now)
                .bind(job.status.as_str())
                .bind("worker lost; lease recovered")
                .execute(&mut *tx)
                .await?;
            changed.push(job);
        }
        tx.commit().await?;
        Ok(changed)
    }

    /// Number of jobs per status.
    pub async fn status_counts(&self) -> Result<StatusCounts, StorageError> {
        let rows: Vec<(String, i64)> =
            sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                .fetch_all(&self.pool)
                .await?;
        let by_status =
            rows.into_iter().filter_map(|(s, n)| JobStatus::parse(&s).map(|s| (s, n))).collect();
        Ok(StatusCounts { by_status })
    }

    /// Stage durations of a job's last attempt, as the stored JSON object.
    pub async fn job_timings(&self, id: &JobId) -> Result<Option<String>, StorageError> {
        Ok(sqlx::query_scalar("SELECT timings FROM jobs WHERE id = ?")
            .bind(id.as_str())
            .fetch_optional(&self.pool)
            .await?)
    }

    /// The recorded transitions of a job: `(at_ms, status, detail)` in order.
    pub async fn job_transitions(
        &self,
        id: &JobId,
    ) -> Result<Vec<(i64, String, Option<String>)>, StorageError> {
        let rows = sqlx::query(
            "SELECT at_ms, status, detail FROM job_transitions WHERE job_id = ? ORDER BY seq",
        )
        .bind(id.as_str())
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("at_ms")?, r.try_get("status")?, r.try_get("detail")?)))
            .collect()
    }
}
