//! Queries on `jobs`, `job_transitions` and `idempotency_keys`: creating a job with its inputs in
//! one transaction, listing with cursor pagination, claiming with a lease, heartbeats, progress,
//! finishing, cancelling, deleting and recovering jobs whose worker died.

use super::{Backend, NewInput, StorageError, Store, on_pool, sha256_hex};
use crate::domain::{JobId, JobRecord, JobStatus, now_ms};
use crate::problem::Problem;

/// The columns every job query returns, the fields of [`JobRow`].
macro_rules! job_columns {
    () => {
        "id, kind, name, owner, status, stage, progress, created_at_ms, started_at_ms, \
         finished_at_ms, attempts, error, cancel_requested"
    };
}

/// A `jobs` row as both drivers decode it; [`JobRow::into_record`] checks it.
#[derive(sqlx::FromRow)]
struct JobRow {
    id: String,
    kind: String,
    name: Option<String>,
    owner: String,
    status: String,
    stage: String,
    progress: f64,
    created_at_ms: i64,
    started_at_ms: Option<i64>,
    finished_at_ms: Option<i64>,
    attempts: i64,
    error: Option<String>,
    cancel_requested: i64,
}

impl JobRow {
    fn into_record(self) -> Result<JobRecord, StorageError> {
        let JobRow { id, status, error, .. } = &self;
        Ok(JobRecord {
            id: JobId::parse(id).ok_or_else(|| StorageError::Corrupt(format!("job id {id:?}")))?,
            status: JobStatus::parse(status)
                .ok_or_else(|| StorageError::Corrupt(format!("job status {status:?}")))?,
            error: match error {
                Some(json) => Some(
                    serde_json::from_str::<Problem>(json)
                        .map_err(|e| StorageError::Corrupt(format!("job error: {e}")))?,
                ),
                None => None,
            },
            kind: self.kind,
            name: self.name,
            owner: self.owner,
            stage: self.stage,
            progress: self.progress,
            created_at_ms: self.created_at_ms,
            started_at_ms: self.started_at_ms,
            finished_at_ms: self.finished_at_ms,
            attempts: self.attempts.try_into().unwrap_or(u32::MAX),
            cancel_requested: self.cancel_requested != 0,
        })
    }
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
     VALUES ($1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_transitions WHERE job_id = $1), $2, $3, $4)";

/// The claim of the oldest queued job, with the backend's row-locking clause after the inner
/// `SELECT` (PostgreSQL's ` FOR UPDATE SKIP LOCKED`; nothing on SQLite, whose `BEGIN IMMEDIATE`
/// already excludes other writers). Binds: now, lease owner, lease end.
macro_rules! claim_next_sql {
    ($lock:literal) => {
        concat!(
            "UPDATE jobs SET status = 'running', stage = 'starting', progress = 0, \
               attempts = attempts + 1, started_at_ms = COALESCE(started_at_ms, $1), \
               lease_owner = $2, lease_expires_ms = $3, timings = '{}' \
             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' \
                         ORDER BY created_at_ms, id LIMIT 1",
            $lock,
            ") RETURNING ",
            $crate::storage::jobs::job_columns!()
        )
    };
}
pub(super) use {claim_next_sql, job_columns};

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
        on_pool!(self, |pool| {
            let mut tx = pool.begin_exclusive().await?;
            if let Some((key, request_sha)) = &job.idempotency {
                let seen: Option<(String, String)> = sqlx::query_as(
                    "SELECT job_id, request_sha256 FROM idempotency_keys \
                     WHERE owner = $1 AND key = $2",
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
                    let row: JobRow = sqlx::query_as(concat!(
                        "SELECT ",
                        job_columns!(),
                        " FROM jobs WHERE id = $1"
                    ))
                    .bind(job_id.as_str())
                    .fetch_one(&mut *tx)
                    .await?;
                    return Ok(CreateOutcome::Existing(row.into_record()?));
                }
            }
            let depth: i64 =
                sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
                    .fetch_one(&mut *tx)
                    .await?;
            let depth = u64::try_from(depth).unwrap_or(0);
            if depth >= max_queue {
                return Ok(CreateOutcome::QueueFull { depth });
            }
            let now = now_ms();
            let row: JobRow = sqlx::query_as(concat!(
                "INSERT INTO jobs (id, kind, name, owner, status, stage, created_at_ms, manifest) \
                 VALUES ($1, $2, $3, $4, 'queued', 'queued', $5, $6) RETURNING ",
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
            let created = row.into_record()?;
            sqlx::query(INSERT_TRANSITION)
                .bind(job.id.as_str())
                .bind(now)
                .bind("queued")
                .bind(Option::<String>::None)
                .execute(&mut *tx)
                .await?;
            for input in &job.inputs {
                sqlx::query(
                    "INSERT INTO inputs (job_id, part, idx, media_type, bytes, sha256, data) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7)",
                )
                .bind(job.id.as_str())
                .bind(&input.part)
                .bind(i64::from(input.index))
                .bind(&input.media_type)
                .bind(input.data.len() as i64)
                .bind(sha256_hex(&input.data))
                .bind(&input.data)
                .execute(&mut *tx)
                .await?;
            }
            if let Some((key, request_sha)) = &job.idempotency {
                sqlx::query(
                    "INSERT INTO idempotency_keys (owner, key, request_sha256, job_id, created_at_ms) \
                     VALUES ($1, $2, $3, $4, $5)",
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
            Ok(CreateOutcome::Created(created))
        })
    }

    /// The job, if it exists and belongs to `owner`.
    pub async fn get_job(
        &self,
        id: &JobId,
        owner: &str,
    ) -> Result<Option<JobRecord>, StorageError> {
        let row: Option<JobRow> = on_pool!(self, |pool| {
            sqlx::query_as(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE id = $1 AND owner = $2"
            ))
            .bind(id.as_str())
            .bind(owner)
            .fetch_optional(pool)
            .await?
        });
        row.map(JobRow::into_record).transpose()
    }

    /// The job whoever owns it (the event hub's view of a change another process announced).
    pub async fn job_by_id(&self, id: &JobId) -> Result<Option<JobRecord>, StorageError> {
        let row: Option<JobRow> = on_pool!(self, |pool| {
            sqlx::query_as(concat!("SELECT ", job_columns!(), " FROM jobs WHERE id = $1"))
                .bind(id.as_str())
                .fetch_optional(pool)
                .await?
        });
        row.map(JobRow::into_record).transpose()
    }

    /// The stored manifest of a job.
    pub async fn job_manifest(&self, id: &JobId) -> Result<Option<Vec<u8>>, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query_scalar("SELECT manifest FROM jobs WHERE id = $1")
                .bind(id.as_str())
                .fetch_optional(pool)
                .await?
        }))
    }

    /// Newest first, filtered, one page of at most `filter.limit` jobs.
    pub async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StorageError> {
        let (after_ms, after_id) = filter.after.clone().unzip();
        let rows: Vec<JobRow> = on_pool!(self, |pool| {
            sqlx::query_as(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE owner = $1 AND ($2 IS NULL OR status = $2) \
                  AND ($3 IS NULL OR kind = $3) \
                  AND ($4 IS NULL OR (created_at_ms, id) < ($4, $5)) \
                  ORDER BY created_at_ms DESC, id DESC LIMIT $6"
            ))
            .bind(&filter.owner)
            .bind(filter.status.map(JobStatus::as_str))
            .bind(&filter.kind)
            .bind(after_ms)
            .bind(after_id)
            .bind(i64::from(filter.limit))
            .fetch_all(pool)
            .await?
        });
        rows.into_iter().map(JobRow::into_record).collect()
    }

    /// Every job of every owner, oldest first (`avrecon check`).
    pub async fn all_jobs(&self) -> Result<Vec<JobRecord>, StorageError> {
        let rows: Vec<JobRow> = on_pool!(self, |pool| {
            sqlx::query_as(concat!("SELECT ", job_columns!(), " FROM jobs ORDER BY created_at_ms"))
                .fetch_all(pool)
                .await?
        });
        rows.into_iter().map(JobRow::into_record).collect()
    }

    /// Take the oldest queued job under the lease `lease_owner` until `lease_until_ms`. The
    /// owner names one claim (a worker makes a new one for every job it takes), so it fences
    /// the attempt: once the lease has passed to another claim, every write under the old owner
    /// is refused.
    pub async fn claim_next(
        &self,
        lease_owner: &str,
        lease_until_ms: i64,
    ) -> Result<Option<JobRecord>, StorageError> {
        on_pool!(self, |pool| {
            let mut tx = pool.begin_write().await?;
            let now = now_ms();
            let row: Option<JobRow> = sqlx::query_as(pool.claim_next_sql())
                .bind(now)
                .bind(lease_owner)
                .bind(lease_until_ms)
                .fetch_optional(&mut *tx)
                .await?;
            let Some(row) = row else {
                return Ok(None);
            };
            let job = row.into_record()?;
            sqlx::query(INSERT_TRANSITION)
                .bind(job.id.as_str())
                .bind(now)
                .bind("running")
                .bind(format!("attempt {} on {lease_owner}", job.attempts))
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(Some(job))
        })
    }

    /// Extend the lease of a running job. Returns `Some(cancel_requested)` while the lease is
    /// still `lease_owner`'s, `None` when it was lost (the job was re-queued or deleted).
    pub async fn renew_lease(
        &self,
        id: &JobId,
        lease_owner: &str,
        lease_until_ms: i64,
    ) -> Result<Option<bool>, StorageError> {
        let flag: Option<i64> = on_pool!(self, |pool| {
            sqlx::query_scalar(
                "UPDATE jobs SET lease_expires_ms = $1 WHERE id = $2 AND lease_owner = $3 \
                 AND status = 'running' RETURNING cancel_requested",
            )
            .bind(lease_until_ms)
            .bind(id.as_str())
            .bind(lease_owner)
            .fetch_optional(pool)
            .await?
        });
        Ok(flag.map(|f| f != 0))
    }

    /// Record stage and progress of a running job held by `lease_owner`; `timings` is the JSON
    /// object of finished stage durations. Returns the updated job, `None` if the lease was lost.
    pub async fn set_progress(
        &self,
        id: &JobId,
        lease_owner: &str,
        stage: &str,
        progress: f64,
        timings: &str,
    ) -> Result<Option<JobRecord>, StorageError> {
        let row: Option<JobRow> = on_pool!(self, |pool| {
            sqlx::query_as(concat!(
                "UPDATE jobs SET stage = $1, progress = $2, timings = $3 \
                 WHERE id = $4 AND lease_owner = $5 AND status = 'running' RETURNING ",
                job_columns!()
            ))
            .bind(stage)
            .bind(progress.clamp(0.0, 1.0))
            .bind(timings)
            .bind(id.as_str())
            .bind(lease_owner)
            .fetch_optional(pool)
            .await?
        });
        row.map(JobRow::into_record).transpose()
    }

    /// End a running job held by `lease_owner` in a final state. Returns `None` if the lease was
    /// lost (the outcome of a superseded attempt is dropped, never written over the new one's).
    pub async fn finish_job(
        &self,
        id: &JobId,
        lease_owner: &str,
        status: JobStatus,
        error: Option<&Problem>,
        timings: &str,
    ) -> Result<Option<JobRecord>, StorageError> {
        debug_assert!(status.is_final());
        let error = error.map(|p| serde_json::to_string(p).unwrap_or_default());
        on_pool!(self, |pool| {
            let mut tx = pool.begin_write().await?;
            let now = now_ms();
            let row: Option<JobRow> = sqlx::query_as(concat!(
                "UPDATE jobs SET status = $1, error = $2, finished_at_ms = $3, timings = $4, \
                   progress = CASE WHEN $1 = 'succeeded' THEN 1.0 ELSE progress END, \
                   lease_owner = NULL, lease_expires_ms = NULL \
                 WHERE id = $5 AND lease_owner = $6 AND status = 'running' RETURNING ",
                job_columns!()
            ))
            .bind(status.as_str())
            .bind(&error)
            .bind(now)
            .bind(timings)
            .bind(id.as_str())
            .bind(lease_owner)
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
            row.into_record().map(Some)
        })
    }

    /// Cancel a queued job at once, or flag a running one for its worker.
    pub async fn cancel_job(&self, id: &JobId, owner: &str) -> Result<CancelOutcome, StorageError> {
        on_pool!(self, |pool| {
            let mut tx = pool.begin_exclusive().await?;
            let row: Option<JobRow> = sqlx::query_as(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE id = $1 AND owner = $2"
            ))
            .bind(id.as_str())
            .bind(owner)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(row) = row else {
                return Ok(CancelOutcome::NotFound);
            };
            let job = row.into_record()?;
            let now = now_ms();
            let outcome = match job.status {
                s if s.is_final() => return Ok(CancelOutcome::AlreadyFinal(job)),
                JobStatus::Queued => {
                    let row: JobRow = sqlx::query_as(concat!(
                        "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, \
                           finished_at_ms = $1, lease_owner = NULL, lease_expires_ms = NULL \
                         WHERE id = $2 RETURNING ",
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
                    CancelOutcome::Cancelled(row.into_record()?)
                }
                _ => {
                    let row: JobRow = sqlx::query_as(concat!(
                        "UPDATE jobs SET cancel_requested = 1 WHERE id = $1 RETURNING ",
                        job_columns!()
                    ))
                    .bind(id.as_str())
                    .fetch_one(&mut *tx)
                    .await?;
                    CancelOutcome::Requested(row.into_record()?)
                }
            };
            tx.commit().await?;
            Ok(outcome)
        })
    }

    /// Delete a job and, through the foreign keys, everything it owns. Returns whether it existed.
    pub async fn delete_job(&self, id: &JobId, owner: &str) -> Result<bool, StorageError> {
        let deleted = on_pool!(self, |pool| {
            sqlx::query("DELETE FROM jobs WHERE id = $1 AND owner = $2")
                .bind(id.as_str())
                .bind(owner)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(deleted > 0)
    }

    /// Delete every finished job (succeeded, failed, cancelled) that finished before `cutoff_ms`,
    /// with its inputs and artifacts. Returns how many were deleted.
    pub async fn delete_finished_before(&self, cutoff_ms: i64) -> Result<u64, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query(
                "DELETE FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') \
                 AND finished_at_ms IS NOT NULL AND finished_at_ms < $1",
            )
            .bind(cutoff_ms)
            .execute(pool)
            .await?
            .rows_affected()
        }))
    }

    /// Put running jobs back in the queue: all of them (`expired_before_ms = None`, at the
    /// start of the only process on an SQLite file, when no worker holds a lease yet) or those
    /// whose lease ran out. A job that has used up `max_attempts` fails instead; a job whose
    /// cancel was requested is cancelled. Returns the jobs changed.
    pub async fn recover_running(
        &self,
        expired_before_ms: Option<i64>,
        max_attempts: u32,
    ) -> Result<Vec<JobRecord>, StorageError> {
        let lost = Problem::new(
            500,
            "worker-lost",
            "The job's worker stopped repeatedly",
            format!("the worker running this job died {max_attempts} times; giving up"),
        );
        let lost = serde_json::to_string(&lost).unwrap_or_default();
        on_pool!(self, |pool| {
            let mut tx = pool.begin_exclusive().await?;
            let ids: Vec<String> = sqlx::query_scalar(
                "SELECT id FROM jobs WHERE status = 'running' \
                 AND ($1 IS NULL OR lease_expires_ms IS NULL OR lease_expires_ms < $1)",
            )
            .bind(expired_before_ms)
            .fetch_all(&mut *tx)
            .await?;
            let now = now_ms();
            let mut changed = Vec::with_capacity(ids.len());
            for id in ids {
                let row: Option<JobRow> = sqlx::query_as(concat!(
                    "UPDATE jobs SET \
                       status = CASE WHEN cancel_requested = 1 THEN 'cancelled' \
                                     WHEN attempts >= $1 THEN 'failed' ELSE 'queued' END, \
                       error = CASE WHEN cancel_requested = 0 AND attempts >= $1 THEN $2 ELSE error END, \
                       finished_at_ms = CASE WHEN cancel_requested = 1 OR attempts >= $1 THEN $3 END, \
                       stage = CASE WHEN cancel_requested = 1 OR attempts >= $1 THEN stage ELSE 'queued' END, \
                       progress = CASE WHEN cancel_requested = 1 OR attempts >= $1 THEN progress ELSE 0 END, \
                       lease_owner = NULL, lease_expires_ms = NULL \
                     WHERE id = $4 AND status = 'running' \
                       AND ($5 IS NULL OR lease_expires_ms IS NULL OR lease_expires_ms < $5) \
                     RETURNING ",
                    job_columns!()
                ))
                .bind(i64::from(max_attempts))
                .bind(&lost)
                .bind(now)
                .bind(&id)
                .bind(expired_before_ms)
                .fetch_optional(&mut *tx)
                .await?;
                // PostgreSQL: its worker may have finished (or renewed) it since the SELECT.
                let Some(row) = row else { continue };
                let job = row.into_record()?;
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
        })
    }

    /// Number of jobs per status.
    pub async fn status_counts(&self) -> Result<StatusCounts, StorageError> {
        let rows: Vec<(String, i64)> = on_pool!(self, |pool| {
            sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                .fetch_all(pool)
                .await?
        });
        let by_status =
            rows.into_iter().filter_map(|(s, n)| JobStatus::parse(&s).map(|s| (s, n))).collect();
        Ok(StatusCounts { by_status })
    }

    /// Stage durations of a job's last attempt, as the stored JSON object.
    pub async fn job_timings(&self, id: &JobId) -> Result<Option<String>, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query_scalar("SELECT timings FROM jobs WHERE id = $1")
                .bind(id.as_str())
                .fetch_optional(pool)
                .await?
        }))
    }

    /// The recorded transitions of a job: `(at_ms, status, detail)` in order.
    pub async fn job_transitions(
        &self,
        id: &JobId,
    ) -> Result<Vec<(i64, String, Option<String>)>, StorageError> {
        Ok(on_pool!(self, |pool| {
            sqlx::query_as(
                "SELECT at_ms, status, detail FROM job_transitions WHERE job_id = $1 ORDER BY seq",
            )
            .bind(id.as_str())
            .fetch_all(pool)
            .await?
        }))
    }
}
