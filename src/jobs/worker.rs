//! The worker pool: N OS threads that claim queued jobs under a lease, run their pipeline off the
//! async runtime, renew the lease by heartbeat, and record the outcome. A panicking pipeline
//! fails its job and the thread goes on; a dead process's jobs are recovered by lease expiry or
//! at the next start.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use tokio::runtime::Handle;

use super::pipeline::{Artifact, InputFile, JobContext, JobInputs, JobSink, PipelineError};
use super::service::JobService;
use crate::domain::{JobId, JobRecord, JobStatus, now_ms};
use crate::problem::Problem;
use crate::storage::NewArtifact;

/// The running pool; stop it with [`WorkerPool::shutdown`].
pub struct WorkerPool {
    threads: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    service: Arc<JobService>,
}

impl WorkerPool {
    /// Start `service.workers` threads.
    pub fn start(service: Arc<JobService>, runtime: Handle) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..service.workers)
            .map(|i| {
                let (service, runtime, stop) = (service.clone(), runtime.clone(), stop.clone());
                std::thread::Builder::new()
                    .name(format!("avrecon-worker-{i}"))
                    .spawn(move || {
                        let worker = format!("{}/{i}", service.process_id);
                        let mut backoff = Backoff::default();
                        while !stop.load(Ordering::SeqCst) {
                            match run_next(&service, &runtime, &worker) {
                                Claim::Ran => backoff.reset(),
                                Claim::Empty => {
                                    backoff.reset();
                                    runtime.block_on(async {
                                        let _ = tokio::time::timeout(
                                            Duration::from_secs(1),
                                            service.wake.notified(),
                                        )
                                        .await;
                                    });
                                }
                                Claim::Failed => std::thread::sleep(backoff.next()),
                            }
                        }
                    })
                    .expect("spawning a worker thread")
            })
            .collect();
        Self { threads, stop, service }
    }

    /// Stop taking jobs and give running ones `grace` to finish. A job still running after that
    /// is left to the lease: the next start (or another process's reaper) re-queues it.
    pub async fn shutdown(self, grace: Duration) {
        self.stop.store(true, Ordering::SeqCst);
        self.service.wake_workers();
        let threads = self.threads;
        let joined = tokio::task::spawn_blocking(move || {
            for t in threads {
                let _ = t.join();
            }
        });
        if tokio::time::timeout(grace, joined).await.is_err() {
            tracing::warn!("jobs still running at shutdown; they resume at the next start");
        }
    }
}

/// Every half lease, put jobs whose lease ran out back in the queue (runs as a task for the
/// service's lifetime, with or without workers).
pub async fn reap_expired_leases(service: Arc<JobService>) {
    let period = (service.limits.lease() / 2).max(Duration::from_millis(100));
    loop {
        tokio::time::sleep(period).await;
        match service.store.recover_running(Some(now_ms()), service.limits.max_attempts).await {
            Ok(changed) => {
                for job in &changed {
                    tracing::warn!(job = %job.id, status = job.status.as_str(), "lease expired; job recovered");
                    service.hub.publish(job);
                }
                if !changed.is_empty() {
                    service.wake_workers();
                }
            }
            Err(e) => tracing::error!(error = %e, "lease reaper failed"),
        }
    }
}

/// Delete finished jobs older than the configured time to live and reclaim their space, every
/// quarter of that time (at most every minute). Runs until aborted; does nothing without a TTL.
pub async fn expire_finished_jobs(service: Arc<JobService>) {
    let Some(ttl) = service.limits.job_ttl() else { return };
    let period = (ttl / 4).clamp(Duration::from_millis(100), Duration::from_secs(60));
    loop {
        tokio::time::sleep(period).await;
        let ttl_ms = i64::try_from(ttl.as_millis()).unwrap_or(i64::MAX);
        match service.store.delete_finished_before(now_ms().saturating_sub(ttl_ms)).await {
            Ok(0) => {}
            Ok(deleted) => {
                let reclaimed = service.store.reclaim_space().await;
                tracing::info!(deleted, reclaimed_bytes = ?reclaimed.ok(), "expired finished jobs");
            }
            Err(e) => tracing::error!(error = %e, "expiring finished jobs failed"),
        }
    }
}

/// Waits between retries of a database that does not answer: 0.2 s doubling to 5 s.
#[derive(Debug, Default)]
struct Backoff {
    failures: u32,
}

impl Backoff {
    fn next(&mut self) -> Duration {
        self.failures = self.failures.saturating_add(1);
        (Duration::from_millis(200) * 2u32.saturating_pow(self.failures - 1).min(25))
            .min(Duration::from_secs(5))
    }

    fn reset(&mut self) {
        self.failures = 0;
    }
}

/// Call `call` (which blocks on the runtime) until it succeeds, fails for a reason other than
/// an unreachable database, or `patience` has passed, waiting [`Backoff`] between tries.
fn retry_unavailable<T>(
    what: &str,
    patience: Duration,
    mut call: impl FnMut() -> Result<T, crate::storage::StorageError>,
) -> Result<T, crate::storage::StorageError> {
    let deadline = std::time::Instant::now() + patience;
    let mut backoff = Backoff::default();
    loop {
        match call() {
            Err(e) if e.is_unavailable() && std::time::Instant::now() < deadline => {
                let wait = backoff.next();
                tracing::warn!(error = %e, retry_in_ms = wait.as_millis() as u64, "{what}: database unavailable");
                std::thread::sleep(wait);
            }
            other => return other,
        }
    }
}

/// What one call of [`run_next`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    /// Claimed a job and ran it to its end.
    Ran,
    /// The queue was empty.
    Empty,
    /// The database did not answer; try again after a pause.
    Failed,
}

/// Claim the oldest queued job and run it to its end on this thread. Must be called outside the
/// async runtime (a worker thread, or `spawn_blocking`). The lease is held under a name unique
/// to this claim (`{worker}/{claim}`), so a write of this attempt after another took over the
/// job is refused.
pub fn run_next(service: &Arc<JobService>, runtime: &Handle, worker: &str) -> Claim {
    let lease_ms = i64::try_from(service.limits.lease().as_millis()).unwrap_or(i64::MAX);
    let lease = format!("{worker}/{}", uuid::Uuid::now_v7().simple());
    let worker = lease.as_str();
    let claimed = runtime.block_on(service.store.claim_next(worker, now_ms() + lease_ms));
    let job = match claimed {
        Ok(Some(job)) => job,
        Ok(None) => return Claim::Empty,
        Err(e) => {
            tracing::error!(error = %e, "claiming a job failed");
            return Claim::Failed;
        }
    };
    service.hub.publish(&job);
    service.busy.fetch_add(1, Ordering::SeqCst);
    let outcome = run_claimed(service, runtime, worker, &job);
    service.busy.fetch_sub(1, Ordering::SeqCst);
    let Some((status, error, timings)) = outcome else {
        // Abandoned: the lease is someone else's, or the database stayed away longer than the
        // lease. Writing an outcome would be refused or would fail; the job's next attempt (after
        // the reaper takes the lease back) decides it.
        tracing::warn!(job = %job.id, "attempt abandoned; the job runs again once its lease expires");
        service.forget_cancel_flag(&job.id);
        return Claim::Ran;
    };
    let timings_json = serde_json::to_string(&timings).unwrap_or_else(|_| "{}".into());
    for (stage, ms) in &timings {
        service.metrics.observe_stage(&job.kind, stage, *ms as f64 / 1000.0);
    }
    let finished = retry_unavailable("recording a job's outcome", service.limits.lease(), || {
        runtime.block_on(service.store.finish_job(
            &job.id,
            worker,
            status,
            error.as_ref(),
            &timings_json,
        ))
    });
    match finished {
        Ok(Some(done)) => {
            service.metrics.job_finished(&done.kind, done.status.as_str());
            tracing::info!(job = %done.id, kind = %done.kind, status = done.status.as_str(), "job finished");
            service.hub.publish(&done);
        }
        Ok(None) => {
            tracing::warn!(job = %job.id, "lease lost before the job finished; outcome dropped")
        }
        // The lease runs out and the job is run again: nothing is lost.
        Err(e) => {
            tracing::error!(job = %job.id, error = %e, "recording a job's outcome failed; the job will run again once its lease expires")
        }
    }
    service.forget_cancel_flag(&job.id);
    Claim::Ran
}

type Outcome = (JobStatus, Option<Problem>, BTreeMap<String, u64>);

/// Run a claimed job's pipeline; its outcome, or `None` when the attempt was abandoned (the
/// lease lost, or the database unreachable for longer than the lease): a job never fails
/// because the database was away.
fn run_claimed(
    service: &Arc<JobService>,
    runtime: &Handle,
    worker: &str,
    job: &JobRecord,
) -> Option<Outcome> {
    let fail = |p: Problem| Some((JobStatus::Failed, Some(p), BTreeMap::new()));
    let Some(pipeline) = service.registry.get(&job.kind) else {
        return fail(Problem::new(
            422,
            "kind-unavailable",
            "Kind not available",
            format!("no pipeline for kind {:?} in this build", job.kind),
        ));
    };
    let loaded = retry_unavailable("loading a job's inputs", service.limits.lease(), || {
        runtime.block_on(async {
            let manifest = service.store.job_manifest(&job.id).await?;
            let inputs = service.store.job_inputs(&job.id).await?;
            service.store.clear_artifacts(&job.id).await?;
            Ok::<_, crate::storage::StorageError>((manifest, inputs))
        })
    });
    let (manifest, inputs) = match loaded {
        Ok((Some(m), inputs)) => (m, inputs),
        Ok((None, _)) => return Some((JobStatus::Cancelled, None, BTreeMap::new())),
        Err(e) if e.is_unavailable() => return None,
        Err(e) => {
            return fail(Problem::new(500, "storage", "Stored inputs unreadable", e.to_string()));
        }
    };
    let manifest = match serde_json::from_slice(&manifest) {
        Ok(m) => m,
        Err(e) => {
            return fail(Problem::new(500, "storage", "Stored manifest unreadable", e.to_string()));
        }
    };
    let inputs = JobInputs {
        manifest,
        files: inputs
            .into_iter()
            .map(|i| InputFile {
                part: i.part,
                index: i.index,
                media_type: i.media_type,
                data: i.data,
            })
            .collect(),
    };
    let cancel = service.cancel_flag(&job.id);
    if job.cancel_requested {
        cancel.store(true, Ordering::SeqCst);
    }
    let lost = Arc::new(AtomicBool::new(false));
    let heartbeat = runtime.spawn(heartbeat(
        service.clone(),
        job.id.clone(),
        worker.to_owned(),
        cancel.clone(),
        lost.clone(),
    ));
    let sink = StoreSink { service, runtime, id: &job.id, worker, cancel: &cancel, lost: &lost };
    let ctx = JobContext::new(&sink);
    let result = catch_unwind(AssertUnwindSafe(|| pipeline.run(&inputs, &ctx)));
    heartbeat.abort();
    if lost.load(Ordering::SeqCst) {
        return None;
    }
    let timings = ctx.finish_timings();
    let stage = ctx.current_stage();
    let (status, error) = match result {
        Ok(Ok(())) if ctx.wrote_result() => (JobStatus::Succeeded, None),
        Ok(Ok(())) => (
            JobStatus::Failed,
            Some(Problem::new(
                500,
                "no-result",
                "The pipeline produced no result",
                format!("kind {} ended without writing result.json", job.kind),
            )),
        ),
        Ok(Err(PipelineError::Cancelled)) => (JobStatus::Cancelled, None),
        Ok(Err(PipelineError::Failed(problem))) => (JobStatus::Failed, Some(problem)),
        Ok(Err(PipelineError::Storage(message))) => (
            JobStatus::Failed,
            Some(Problem::new(500, "storage", "Could not store the job's output", message)),
        ),
        Err(panic) => {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            tracing::error!(job = %job.id, stage = %stage, panic = %message, "pipeline panicked");
            (
                JobStatus::Failed,
                Some(Problem::new(
                    500,
                    "pipeline-panic",
                    "The reconstruction crashed",
                    format!("internal error in stage {stage}: {message}"),
                )),
            )
        }
    };
    Some((status, error, timings))
}

/// Renew the lease every third of its length; raise `cancel` when a cancel was requested in the
/// database, and `lost` (with `cancel`) when the lease is no longer ours.
async fn heartbeat(
    service: Arc<JobService>,
    id: JobId,
    worker: String,
    cancel: Arc<AtomicBool>,
    lost: Arc<AtomicBool>,
) {
    let lease = service.limits.lease();
    let lease_ms = i64::try_from(lease.as_millis()).unwrap_or(i64::MAX);
    loop {
        tokio::time::sleep(lease / 3).await;
        match service.store.renew_lease(&id, &worker, now_ms() + lease_ms).await {
            Ok(Some(cancel_requested)) => {
                if cancel_requested {
                    cancel.store(true, Ordering::SeqCst);
                }
            }
            Ok(None) => {
                lost.store(true, Ordering::SeqCst);
                cancel.store(true, Ordering::SeqCst);
                return;
            }
            Err(e) => tracing::warn!(job = %id, error = %e, "lease renewal failed; will retry"),
        }
    }
}

/// The service's [`JobSink`]: progress and artifacts go to the database and the event hub.
struct StoreSink<'a> {
    service: &'a Arc<JobService>,
    runtime: &'a Handle,
    id: &'a JobId,
    worker: &'a str,
    cancel: &'a AtomicBool,
    lost: &'a AtomicBool,
}

impl JobSink for StoreSink<'_> {
    fn report(
        &self,
        stage: &str,
        progress: f64,
        timings_ms: &BTreeMap<String, u64>,
    ) -> Result<(), PipelineError> {
        let timings = serde_json::to_string(timings_ms).unwrap_or_else(|_| "{}".into());
        let updated = self.runtime.block_on(self.service.store.set_progress(
            self.id,
            self.worker,
            stage,
            progress,
            &timings,
        ));
        match updated {
            Ok(Some(job)) => self.service.hub.publish(&job),
            Ok(None) => {
                self.lost.store(true, Ordering::SeqCst);
                self.cancel.store(true, Ordering::SeqCst);
            }
            Err(e) => tracing::warn!(job = %self.id, error = %e, "progress update failed"),
        }
        if self.cancelled() { Err(PipelineError::Cancelled) } else { Ok(()) }
    }

    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }

    fn store(&self, artifact: Artifact) -> Result<(), PipelineError> {
        let new = NewArtifact {
            name: artifact.name,
            media_type: artifact.media_type,
            stage: artifact.stage,
            data: artifact.data,
        };
        let written = retry_unavailable("storing an artifact", self.service.limits.lease(), || {
            self.runtime.block_on(self.service.store.put_artifact(self.id, self.worker, &new))
        });
        // Away for longer than the lease: the lease is as good as lost.
        let written = match written {
            Err(e) if !e.is_unavailable() => return Err(PipelineError::Storage(e.to_string())),
            Err(_) => false,
            Ok(written) => written,
        };
        if !written {
            // Another attempt holds the job now; stop without touching its artifacts.
            self.lost.store(true, Ordering::SeqCst);
            self.cancel.store(true, Ordering::SeqCst);
            return Err(PipelineError::Cancelled);
        }
        Ok(())
    }
}

/// Run queued jobs on the calling (blocking) thread until the queue is empty; for tests and for
/// a service started with zero workers. Returns the number of jobs run.
pub fn drain(service: &Arc<JobService>, runtime: &Handle) -> usize {
    let worker = format!("{}/drain", service.process_id);
    let mut n = 0;
    while run_next(service, runtime, &worker) == Claim::Ran {
        n += 1;
    }
    n
}

/// How often a process renews its row in `nodes`; a row older than three beats is not alive.
pub const NODE_BEAT: Duration = Duration::from_secs(5);

/// Renew this process's row in `nodes` every [`NODE_BEAT`] (with its worker threads and how
/// many are busy) and forget rows no process renewed for a minute. Runs until aborted.
pub async fn beat_node(service: Arc<JobService>, role: &'static str) {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_owned())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown".into());
    loop {
        let beat = crate::storage::NodeBeat {
            id: service.process_id.clone(),
            role: role.to_owned(),
            host: host.clone(),
            pid: std::process::id(),
            workers: service.workers,
            busy: service.busy.load(Ordering::SeqCst),
            started_at_ms: service.started_at_ms,
        };
        if let Err(e) = service.store.node_heartbeat(&beat).await {
            tracing::warn!(error = %e, "node heartbeat failed");
        }
        let _ = service.store.forget_nodes("", now_ms().saturating_sub(60_000)).await;
        tokio::time::sleep(NODE_BEAT).await;
    }
}
