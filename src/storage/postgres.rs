//! The shared backend: a PostgreSQL server that any number of API nodes and worker processes
//! use at once. Workers claim with `FOR UPDATE SKIP LOCKED` (two workers never wait on, or take,
//! the same job); read-then-write transactions hold a transaction-scoped advisory lock, the
//! equivalent of SQLite's single writer for those few statements; a trigger announces every
//! visible job change on the channel `avrecon_jobs` (migrations/postgres), which every process
//! `LISTEN`s to.

use std::time::Duration;

use sqlx::postgres::{PgListener, PgPool, PgPoolOptions};
use sqlx::{Postgres, Transaction};

use super::{Backend, StorageError, jobs};
use crate::domain::{JobId, JobStatus};

/// The channel of job changes (the trigger in migrations/postgres/0001_jobs.sql).
const CHANNEL: &str = "avrecon_jobs";

/// The advisory lock key of [`Backend::begin_exclusive`] ("avrc").
const EXCLUSIVE_LOCK: i64 = 0x6176_7263;

/// How long a call waits for a connection before it fails as unavailable (503 on the API).
const ACQUIRE_TIMEOUT: Duration = Duration::from_secs(5);

pub(super) async fn open(url: &str) -> Result<PgPool, sqlx::Error> {
    PgPoolOptions::new()
        .max_connections(16)
        .min_connections(1)
        .acquire_timeout(ACQUIRE_TIMEOUT)
        .connect(url)
        .await
}

impl Backend for PgPool {
    type Db = Postgres;

    async fn begin_exclusive(&self) -> Result<Transaction<'static, Postgres>, sqlx::Error> {
        let mut tx = self.begin().await?;
        sqlx::query("SELECT pg_advisory_xact_lock($1)")
            .bind(EXCLUSIVE_LOCK)
            .execute(&mut *tx)
            .await?;
        Ok(tx)
    }

    async fn begin_write(&self) -> Result<Transaction<'static, Postgres>, sqlx::Error> {
        self.begin().await
    }

    fn claim_next_sql(&self) -> &'static str {
        jobs::claim_next_sql!(" FOR UPDATE SKIP LOCKED")
    }
}

pub(super) async fn size_bytes(pool: &PgPool) -> Result<i64, StorageError> {
    Ok(sqlx::query_scalar("SELECT pg_database_size(current_database())").fetch_one(pool).await?)
}

/// One change of a job, as the database announced it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobChange {
    /// Created, or its status, stage, progress or cancel flag changed; now in `status`.
    Changed(JobId, JobStatus),
    Deleted(JobId),
    /// The listening connection was lost and re-established: changes in between are unknown.
    Gap,
}

/// The `LISTEN` connection; [`JobChanges::next`] waits for the next change.
pub struct JobChanges {
    listener: PgListener,
}

pub(super) async fn listen(pool: &PgPool) -> Result<JobChanges, StorageError> {
    let mut listener = PgListener::connect_with(pool).await?;
    listener.listen(CHANNEL).await?;
    Ok(JobChanges { listener })
}

impl JobChanges {
    /// The next change. A lost connection is re-opened (by sqlx) and reported as
    /// [`JobChange::Gap`]; a payload this build cannot read is skipped.
    ///
    /// # Errors
    /// When the connection cannot be re-opened; call again to retry.
    pub async fn next(&mut self) -> Result<JobChange, StorageError> {
        loop {
            let Some(note) = self.listener.try_recv().await? else {
                return Ok(JobChange::Gap);
            };
            let Some((id, what)) = note.payload().split_once(' ') else { continue };
            let Some(id) = JobId::parse(id) else { continue };
            if what == "deleted" {
                return Ok(JobChange::Deleted(id));
            }
            if let Some(status) = JobStatus::parse(what) {
                return Ok(JobChange::Changed(id, status));
            }
        }
    }
}
