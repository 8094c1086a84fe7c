//! The job service: what the HTTP layer and the CLI call. It owns the store, the registry, the
//! event hub, the cancellation flags of running jobs and the queue's wake-up signal.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::Notify;

use super::events::EventHub;
use super::intake;
use super::pipeline::{Registry, UploadedPart};
use crate::config::Limits;
use crate::domain::{JobId, JobRecord};
use crate::metrics::Metrics;
use crate::problem::Problem;
use crate::storage::{CancelOutcome, CreateOutcome, NewJob, StorageError, Store};

/// Shared by every request handler and worker.
pub struct JobService {
    pub store: Store,
    pub registry: Registry,
    pub hub: EventHub,
    pub limits: Limits,
    pub metrics: Arc<Metrics>,
    pub workers: usize,
    /// Workers running a job now.
    pub busy: AtomicUsize,
    /// Unique per process: lease owners are `{process}/{worker}/{claim}`, and the process's
    /// row in `nodes` has this id.
    pub process_id: String,
    pub started_at_ms: i64,
    pub(super) wake: Notify,
    cancels: Mutex<HashMap<JobId, Arc<AtomicBool>>>,
}

/// Why a job could not be created.
#[derive(Debug)]
pub enum CreateError {
    Rejected(Problem),
    QueueFull { depth: u64 },
    Storage(StorageError),
}

impl From<StorageError> for CreateError {
    fn from(e: StorageError) -> Self {
        Self::Storage(e)
    }
}

/// A create request: the manifest bytes, the parts in their temp files, and the idempotency
/// key with the request's digest.
pub struct CreateRequest<'a> {
    pub owner: &'a str,
    pub manifest: &'a [u8],
    pub parts: &'a [UploadedPart],
    pub idempotency: Option<(String, String)>,
}

impl JobService {
    pub fn new(
        store: Store,
        registry: Registry,
        limits: Limits,
        workers: usize,
        metrics: Arc<Metrics>,
    ) -> Self {
        let hub = if store.is_shared() { EventHub::from_database() } else { EventHub::local() };
        Self {
            started_at_ms: crate::domain::now_ms(),
            store,
            registry,
            hub,
            limits,
            metrics,
            workers,
            busy: AtomicUsize::new(0),
            process_id: uuid::Uuid::now_v7().simple().to_string(),
            wake: Notify::new(),
            cancels: Mutex::new(HashMap::new()),
        }
    }

    /// Validate and store a job. Returns the job and whether it is new (`false`: an earlier job
    /// with the same idempotency key and request).
    ///
    /// # Errors
    /// [`CreateError`].
    pub async fn create(
        &self,
        request: CreateRequest<'_>,
    ) -> Result<(JobRecord, bool), CreateError> {
        let registry = self.registry.clone();
        let limits = self.limits.clone();
        let manifest = request.manifest.to_vec();
        let parts = request.parts.to_vec();
        // Header reads and file loads are blocking I/O; keep them off the async threads.
        let manifest_for_check = manifest.clone();
        let accepted = tokio::task::spawn_blocking(move || {
            intake::accept(&registry, &manifest_for_check, &parts, &limits)
        })
        .await
        .map_err(|e| {
            CreateError::Rejected(Problem::new(500, "internal", "Internal error", e.to_string()))
        })?
        .map_err(CreateError::Rejected)?;
        let job = NewJob {
            id: JobId::new(),
            kind: accepted.kind,
            name: accepted.name,
            owner: request.owner.to_owned(),
            manifest,
            inputs: accepted.inputs,
            idempotency: request.idempotency,
        };
        match self.store.create_job(job, self.limits.max_queue).await? {
            CreateOutcome::Created(job) => {
                self.hub.publish(&job);
                self.wake_workers();
                Ok((job, true))
            }
            CreateOutcome::Existing(job) => Ok((job, false)),
            CreateOutcome::KeyReused { job_id } => Err(CreateError::Rejected(
                Problem::new(
                    422,
                    "idempotency-key-reused",
                    "Idempotency-Key reused for a different request",
                    format!("this key created job {job_id} from a different request body"),
                )
                .with_errors(vec![crate::problem::FieldError::new(
                    "Idempotency-Key",
                    "already used with a different request",
                )]),
            )),
            CreateOutcome::QueueFull { depth } => Err(CreateError::QueueFull { depth }),
        }
    }

    /// Cancel a job: a queued one at once, a running one at its next check.
    ///
    /// # Errors
    /// Database errors.
    pub async fn cancel(&self, id: &JobId, owner: &str) -> Result<CancelOutcome, StorageError> {
        let outcome = self.store.cancel_job(id, owner).await?;
        match &outcome {
            CancelOutcome::Cancelled(job) => self.hub.publish(job),
            CancelOutcome::Requested(job) => {
                self.raise_cancel(id);
                self.hub.publish(job);
            }
            CancelOutcome::AlreadyFinal(_) | CancelOutcome::NotFound => {}
        }
        Ok(outcome)
    }

    /// Delete a job and everything it owns; a running job is stopped first.
    ///
    /// # Errors
    /// Database errors.
    pub async fn delete(&self, id: &JobId, owner: &str) -> Result<bool, StorageError> {
        let existed = self.store.delete_job(id, owner).await?;
        if existed {
            self.raise_cancel(id);
        }
        Ok(existed)
    }

    pub(super) fn cancel_flag(&self, id: &JobId) -> Arc<AtomicBool> {
        self.cancels
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry(id.clone())
            .or_default()
            .clone()
    }

    pub(super) fn forget_cancel_flag(&self, id: &JobId) {
        self.cancels.lock().unwrap_or_else(PoisonError::into_inner).remove(id);
    }

    /// Wake this process's idle workers to look at the queue.
    pub fn wake_workers(&self) {
        self.wake.notify_waiters();
        self.wake.notify_one();
    }

    /// Stop the job `id` if one of this process's workers runs it.
    pub fn raise_cancel(&self, id: &JobId) {
        if let Some(flag) = self.cancels.lock().unwrap_or_else(PoisonError::into_inner).get(id) {
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    }
}
