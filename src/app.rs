//! The running service: storage opened and recovered, the worker pool started, the HTTP server
//! bound. `build` then `run_until_stopped`; tests bind port 0 and read [`App::port`].
//! [`run_worker`] is `avrecon worker`: the same workers and housekeeping on a shared database,
//! without HTTP.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;

use crate::config::{Config, WorkerConfig};
use crate::http::{self, AppState};
use crate::jobs::worker::{self, WorkerPool};
use crate::jobs::{JobService, Registry};
use crate::metrics::Metrics;
use crate::storage::Store;

/// How long open connections (SSE streams above all) and running jobs get to finish after a
/// stop signal.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

pub struct App {
    listener: tokio::net::TcpListener,
    state: AppState,
    _lock: std::fs::File,
}

/// Open the data folder (one service per folder, enforced by a lock file), recover jobs left
/// running by a previous process, and bind the listener.
///
/// # Errors
/// When the folder is locked or unusable, the database cannot be opened, or the address is taken.
pub async fn build(config: Config, registry: Registry) -> anyhow::Result<App> {
    std::fs::create_dir_all(&config.data_dir)
        .with_context(|| format!("creating data folder {}", config.data_dir.display()))?;
    let lock_path = config.data_dir.join("avrecon.lock");
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .with_context(|| format!("opening {}", lock_path.display()))?;
    lock.try_lock().map_err(|_| {
        anyhow::anyhow!(
            "another avrecon process is using {}; give each its own --data-dir",
            config.data_dir.display()
        )
    })?;
    let store = Store::connect(&config.database).await.context("opening the database")?;
    // A file only this process uses: whatever is running is left from a process that died. On a
    // shared database other processes' jobs are running; the reaper takes back expired leases.
    if !store.is_shared() {
        let recovered = store.recover_running(None, config.limits.max_attempts).await?;
        for job in &recovered {
            tracing::warn!(job = %job.id, status = job.status.as_str(), attempts = job.attempts, "job was running when the service stopped; recovered");
        }
    }
    let service = Arc::new(JobService::new(
        store,
        registry,
        config.limits.clone(),
        config.workers,
        Arc::new(Metrics::default()),
    ));
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("binding {}", config.addr))?;
    let upload_dir = config.data_dir.join("uploads");
    // Uploads of a previous process that stopped mid-request are garbage now.
    let _ = std::fs::remove_dir_all(&upload_dir);
    let uploads = Arc::new(tokio::sync::Semaphore::new(config.limits.max_concurrent_uploads));
    let state = AppState { service, config: Arc::new(config), upload_dir, uploads };
    Ok(App { listener, state, _lock: lock })
}

impl App {
    pub fn local_addr(&self) -> SocketAddr {
        self.listener.local_addr().unwrap_or(self.state.config.addr)
    }

    pub fn port(&self) -> u16 {
        self.local_addr().port()
    }

    pub fn service(&self) -> Arc<JobService> {
        self.state.service.clone()
    }

    /// Serve until `shutdown` resolves, then stop taking jobs and close the database.
    ///
    /// # Errors
    /// When the server fails.
    pub async fn run_until_stopped(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let service = self.state.service.clone();
        let pool = (service.workers > 0)
            .then(|| WorkerPool::start(service.clone(), tokio::runtime::Handle::current()));
        let background =
            spawn_background(&service, if service.workers > 0 { "api+worker" } else { "api" });
        let router = http::router(self.state);
        let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
        let server = axum::serve(self.listener, router).with_graceful_shutdown(async move {
            shutdown.await;
            let _ = stop_tx.send(true);
        });
        tokio::select! {
            result = server => result.context("serving HTTP")?,
            () = async move {
                let _ = stop_rx.wait_for(|stopped| *stopped).await;
                tokio::time::sleep(SHUTDOWN_GRACE).await;
            } => tracing::info!("closing connections still open after the grace period"),
        }
        if let Some(pool) = pool {
            pool.shutdown(SHUTDOWN_GRACE).await;
        }
        stop_background(&service, background).await;
        Ok(())
    }
}

/// The tasks every process runs beside its workers: the lease reaper, the expiry of old jobs,
/// the node heartbeat, and (on a shared database) the follower of job changes.
fn spawn_background(
    service: &Arc<JobService>,
    role: &'static str,
) -> Vec<tokio::task::JoinHandle<()>> {
    vec![
        tokio::spawn(worker::reap_expired_leases(service.clone())),
        tokio::spawn(worker::expire_finished_jobs(service.clone())),
        tokio::spawn(worker::beat_node(service.clone(), role)),
        tokio::spawn(crate::jobs::events::follow_database(service.clone())),
    ]
}

async fn stop_background(service: &Arc<JobService>, tasks: Vec<tokio::task::JoinHandle<()>>) {
    for task in tasks {
        task.abort();
    }
    let _ = service.store.forget_nodes(&service.process_id, 0).await;
    service.store.close().await;
}

/// `avrecon worker`: connect to the shared database, run `config.workers` worker threads and the
/// housekeeping until `shutdown` resolves, then give running jobs the grace period.
///
/// # Errors
/// When the database cannot be reached or migrated.
pub async fn run_worker(
    config: WorkerConfig,
    registry: Registry,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let store = Store::connect(&config.database).await.context("opening the database")?;
    let service = Arc::new(JobService::new(
        store,
        registry,
        config.limits,
        config.workers,
        Arc::new(Metrics::default()),
    ));
    tracing::info!(database = %config.database, workers = config.workers, node = %service.process_id, "avrecon worker running");
    let pool = WorkerPool::start(service.clone(), tokio::runtime::Handle::current());
    let background = spawn_background(&service, "worker");
    shutdown.await;
    tracing::info!("stopping: running jobs get the grace period");
    pool.shutdown(SHUTDOWN_GRACE).await;
    stop_background(&service, background).await;
    Ok(())
}

/// Run every queued job to its end on a blocking thread (tests; a service with zero workers).
pub async fn drain_queue(service: Arc<JobService>) -> usize {
    let runtime = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || worker::drain(&service, &runtime)).await.unwrap_or(0)
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = terminate => {},
    }
}
