//! The event hub: every change of a job (stage, progress, status) reaches the hub's subscribers,
//! the SSE endpoint and the tests' wait helpers.
//!
//! Where the changes come from depends on the database. On a file only this process writes
//! (SQLite), the process publishes its own changes. On a shared database (PostgreSQL) any
//! process may make them, so the database announces every change (`LISTEN/NOTIFY`) and
//! [`follow_database`] delivers them — this process's own included, once — while `publish` is
//! a no-op. The same notifications wake this process's workers for a queued job and stop a job
//! it runs that was cancelled or deleted elsewhere.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::broadcast;

use super::service::JobService;
use crate::domain::{JobRecord, JobStatus};
use crate::storage::JobChange;

/// A broadcast of job snapshots; cheap to clone.
#[derive(Debug, Clone)]
pub struct EventHub {
    tx: broadcast::Sender<JobRecord>,
    /// The database announces changes; local publishes would deliver them twice.
    from_database: bool,
}

impl EventHub {
    /// A hub fed by this process's own publishes (one process on its database).
    pub fn local() -> Self {
        Self { tx: broadcast::channel(1024).0, from_database: false }
    }

    /// A hub fed by the database's announcements through [`follow_database`].
    pub fn from_database() -> Self {
        Self { tx: broadcast::channel(1024).0, from_database: true }
    }

    /// A change this process made.
    pub fn publish(&self, job: &JobRecord) {
        if !self.from_database {
            self.deliver(job);
        }
    }

    /// Hand a snapshot to every subscriber.
    pub fn deliver(&self, job: &JobRecord) {
        // No subscriber is not an error.
        let _ = self.tx.send(job.clone());
    }

    pub fn subscribe(&self) -> broadcast::Receiver<JobRecord> {
        self.tx.subscribe()
    }
}

/// Follow the database's job changes for the service's lifetime (nothing to do on SQLite): each
/// changed job is read and delivered to the hub; a queued one wakes the workers; a cancelled or
/// deleted one raises its cancel flag. After a gap in the stream (the listening connection was
/// lost), the workers look at the queue again; the SSE streams re-read their job on their own
/// timer. Reconnects with backoff when the database is away.
pub async fn follow_database(service: Arc<JobService>) {
    let mut backoff = Duration::from_millis(200);
    loop {
        let mut changes = match service.store.job_changes().await {
            Ok(Some(changes)) => changes,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for job changes; retrying");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        backoff = Duration::from_millis(200);
        loop {
            match changes.next().await {
                Ok(JobChange::Changed(id, status)) => {
                    if status == JobStatus::Queued {
                        service.wake_workers();
                    }
                    match service.store.job_by_id(&id).await {
                        Ok(Some(job)) => {
                            if job.cancel_requested {
                                service.raise_cancel(&id);
                            }
                            service.hub.deliver(&job);
                        }
                        Ok(None) => service.raise_cancel(&id),
                        Err(e) => tracing::warn!(job = %id, error = %e, "reading a changed job"),
                    }
                }
                Ok(JobChange::Deleted(id)) => service.raise_cancel(&id),
                Ok(JobChange::Gap) => service.wake_workers(),
                Err(e) => {
                    tracing::warn!(error = %e, "job change stream lost; reconnecting");
                    break;
                }
            }
        }
    }
}
