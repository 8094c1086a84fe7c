//! Service configuration: command-line flags with `AVRECON_*` environment variables behind each,
//! validated once into [`Config`]. Every limit the service enforces lives in [`Limits`] and is
//! reported by `GET /v1/info`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::http::HeaderValue;
use serde::Serialize;

use crate::http::auth::Tokens;
use crate::storage::DatabaseUrl;

/// Flags of `avrecon serve` (and of a bare `avrecon`).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "AVRECON_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Folder for the SQLite database (created if missing) and for uploads being received.
    #[arg(long, env = "AVRECON_DATA_DIR", default_value = "./avrecon-data")]
    pub data_dir: PathBuf,
    /// Where jobs live: `sqlite://PATH` or `postgres://user:password@host:port/database`.
    /// Default: the SQLite file `avrecon.db` in the data folder. On PostgreSQL any number of
    /// API nodes and `avrecon worker` processes share one database.
    #[arg(long, env = "AVRECON_DATABASE_URL")]
    pub database_url: Option<String>,
    /// Reconstruction worker threads (default: the number of cores). `0` makes an API node only,
    /// whose jobs `avrecon worker` processes run (PostgreSQL only).
    #[arg(long, env = "AVRECON_WORKERS")]
    pub workers: Option<usize>,
    /// File of bearer tokens, one `name:secret` or `name:sha256:<hex>` per line. With it set,
    /// every `/v1` call needs `Authorization: Bearer <secret>` and sees only its own jobs.
    #[arg(long, env = "AVRECON_TOKENS")]
    pub tokens: Option<PathBuf>,
    /// With auth on, serve `/metrics` without a token.
    #[arg(long, env = "AVRECON_METRICS_PUBLIC", default_value_t = false, action = clap::ArgAction::Set)]
    pub metrics_public: bool,
    /// With auth on, serve `/healthz` and `/readyz` without a token.
    #[arg(long, env = "AVRECON_HEALTH_PUBLIC", default_value_t = true, action = clap::ArgAction::Set)]
    pub health_public: bool,
    /// Origins allowed to call the API from a browser (CORS), comma-separated; none by default.
    #[arg(long, env = "AVRECON_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    #[command(flatten)]
    pub limits: LimitArgs,
}

/// Limits, each with a flag and an `AVRECON_*` variable.
#[derive(Debug, Clone, clap::Args)]
pub struct LimitArgs {
    /// Largest accepted request body, bytes.
    #[arg(long, env = "AVRECON_MAX_UPLOAD_BYTES", default_value_t = Limits::default().max_upload_bytes)]
    pub max_upload_bytes: u64,
    /// Largest accepted single file part, bytes.
    #[arg(long, env = "AVRECON_MAX_PART_BYTES", default_value_t = Limits::default().max_part_bytes)]
    pub max_part_bytes: u64,
    /// Largest accepted manifest, bytes.
    #[arg(long, env = "AVRECON_MAX_MANIFEST_BYTES", default_value_t = Limits::default().max_manifest_bytes)]
    pub max_manifest_bytes: u64,
    /// Most file parts in one request.
    #[arg(long, env = "AVRECON_MAX_PARTS", default_value_t = Limits::default().max_parts)]
    pub max_parts: usize,
    /// Most pixels (width × height) in one image.
    #[arg(long, env = "AVRECON_MAX_IMAGE_PIXELS", default_value_t = Limits::default().max_image_pixels)]
    pub max_image_pixels: u64,
    /// Most audio channels in one job.
    #[arg(long, env = "AVRECON_MAX_CHANNELS", default_value_t = Limits::default().max_channels)]
    pub max_channels: u32,
    /// Longest impulse response or recording, seconds.
    #[arg(long, env = "AVRECON_MAX_RIR_SECONDS", default_value_t = Limits::default().max_rir_seconds)]
    pub max_rir_seconds: f64,
    /// Most jobs waiting in the queue; more are refused with 429.
    #[arg(long, env = "AVRECON_MAX_QUEUE", default_value_t = Limits::default().max_queue)]
    pub max_queue: u64,
    /// Lease of a claimed job, seconds; the worker renews it at a third of that.
    #[arg(long, env = "AVRECON_LEASE_SECONDS", default_value_t = Limits::default().lease_seconds)]
    pub lease_seconds: u64,
    /// Attempts before a job whose worker keeps dying is failed.
    #[arg(long, env = "AVRECON_MAX_ATTEMPTS", default_value_t = Limits::default().max_attempts)]
    pub max_attempts: u32,
    /// Uploads received at the same time; more answer 429.
    #[arg(long, env = "AVRECON_MAX_CONCURRENT_UPLOADS", default_value_t = Limits::default().max_concurrent_uploads)]
    pub max_concurrent_uploads: usize,
    /// An upload that sends nothing for this long is dropped with 408.
    #[arg(long, env = "AVRECON_UPLOAD_STALL_SECONDS", default_value_t = Limits::default().upload_stall_seconds)]
    pub upload_stall_seconds: u64,
    /// An upload that takes longer than this in all is dropped with 408.
    #[arg(long, env = "AVRECON_UPLOAD_TIMEOUT_SECONDS", default_value_t = Limits::default().upload_timeout_seconds)]
    pub upload_timeout_seconds: u64,
    /// New jobs are refused with 507 while the data folder's disk has less free space than this.
    #[arg(long, env = "AVRECON_MIN_FREE_BYTES", default_value_t = Limits::default().min_free_bytes)]
    pub min_free_bytes: u64,
    /// Finished jobs are deleted this long after they finished (0 keeps them for ever).
    #[arg(long, env = "AVRECON_JOB_TTL_SECONDS", default_value_t = Limits::default().job_ttl_seconds)]
    pub job_ttl_seconds: u64,
}

/// Flags of `avrecon worker`: a process that runs jobs of a shared database and serves no HTTP.
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The shared database: `postgres://user:password@host:port/database`.
    #[arg(long, env = "AVRECON_DATABASE_URL")]
    pub database_url: String,
    /// Worker threads (default: the number of cores).
    #[arg(long, env = "AVRECON_WORKERS")]
    pub workers: Option<usize>,
    #[command(flatten)]
    pub limits: LimitArgs,
}

/// The validated configuration of a worker process.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub database: DatabaseUrl,
    pub workers: usize,
    pub limits: Limits,
}

impl TryFrom<WorkerArgs> for WorkerConfig {
    type Error = ConfigError;

    fn try_from(args: WorkerArgs) -> Result<Self, ConfigError> {
        let database = DatabaseUrl::parse(Some(&args.database_url), std::path::Path::new("."))
            .map_err(|e| ConfigError::Invalid(format!("--database-url: {e}")))?;
        if !database.is_shared() {
            return Err(ConfigError::Invalid(format!(
                "--database-url {database}: avrecon worker needs a shared database \
                 (postgres://…); on SQLite the workers are threads of `avrecon serve`"
            )));
        }
        let workers = args.workers.unwrap_or_else(default_workers);
        if workers == 0 {
            return Err(ConfigError::Invalid("--workers must be at least 1".into()));
        }
        Ok(Self { database, workers, limits: Limits::try_from(args.limits)? })
    }
}

fn default_workers() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// Every limit, in the units of its name.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Limits {
    pub max_upload_bytes: u64,
    pub max_part_bytes: u64,
    pub max_manifest_bytes: u64,
    pub max_parts: usize,
    pub max_image_pixels: u64,
    pub max_channels: u32,
    pub max_rir_seconds: f64,
    pub max_queue: u64,
    pub lease_seconds: u64,
    pub max_attempts: u32,
    pub max_concurrent_uploads: usize,
    pub upload_stall_seconds: u64,
    pub upload_timeout_seconds: u64,
    pub min_free_bytes: u64,
    pub job_ttl_seconds: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_upload_bytes: 1 << 30,
            max_part_bytes: 512 << 20,
            max_manifest_bytes: 1 << 20,
            max_parts: 128,
            max_image_pixels: 25_000_000,
            max_channels: 256,
            max_rir_seconds: 30.0,
            max_queue: 64,
            lease_seconds: 30,
            max_attempts: 3,
            max_concurrent_uploads: 32,
            upload_stall_seconds: 30,
            upload_timeout_seconds: 600,
            min_free_bytes: 512 << 20,
            job_ttl_seconds: 30 * 24 * 3600,
        }
    }
}

impl Limits {
    pub fn lease(&self) -> Duration {
        Duration::from_secs(self.lease_seconds)
    }

    /// How long finished jobs are kept; `None` for ever.
    pub fn job_ttl(&self) -> Option<Duration> {
        (self.job_ttl_seconds > 0).then(|| Duration::from_secs(self.job_ttl_seconds))
    }
}

/// Bearer-token auth and what it leaves open.
#[derive(Debug, Clone, Default)]
pub struct AuthConfig {
    /// `None`: auth off, every caller is the same owner.
    pub tokens: Option<Arc<Tokens>>,
    pub metrics_public: bool,
    pub health_public: bool,
}

/// The validated configuration of a running service.
#[derive(Debug, Clone)]
pub struct Config {
    pub addr: SocketAddr,
    pub data_dir: PathBuf,
    pub database: DatabaseUrl,
    pub workers: usize,
    pub limits: Limits,
    pub auth: AuthConfig,
    /// Origins allowed by CORS; empty = CORS off.
    pub cors_origins: Vec<HeaderValue>,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{0}")]
    Invalid(String),
}

impl Config {
    /// A configuration for tests: port 0 on loopback, the given data folder, default limits.
    pub fn for_tests(data_dir: impl Into<PathBuf>, workers: usize) -> Self {
        let data_dir = data_dir.into();
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            database: DatabaseUrl::Sqlite(data_dir.join(crate::storage::DATABASE_FILE)),
            data_dir,
            workers,
            limits: Limits::default(),
            auth: AuthConfig { tokens: None, metrics_public: false, health_public: true },
            cors_origins: Vec::new(),
        }
    }
}

impl TryFrom<ServeArgs> for Config {
    type Error = ConfigError;

    fn try_from(args: ServeArgs) -> Result<Self, ConfigError> {
        let tokens = match &args.tokens {
            None => None,
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| {
                    ConfigError::Invalid(format!("--tokens {}: {e}", path.display()))
                })?;
                let tokens = Tokens::parse(&text).map_err(|e| {
                    ConfigError::Invalid(format!("--tokens {}: {e}", path.display()))
                })?;
                Some(Arc::new(tokens))
            }
        };
        let auth = AuthConfig {
            tokens,
            metrics_public: args.metrics_public,
            health_public: args.health_public,
        };
        let cors_origins = args
            .cors_origins
            .iter()
            .filter(|o| !o.trim().is_empty())
            .map(|o| {
                let o = o.trim();
                let valid =
                    (o.starts_with("http://") || o.starts_with("https://")) && !o.ends_with('/');
                valid.then(|| HeaderValue::from_str(o).ok()).flatten().ok_or_else(|| {
                    ConfigError::Invalid(format!(
                        "--cors-origins: {o:?} is not an origin like https://lab.example:8443"
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let limits = Limits::try_from(args.limits)?;
        let database = DatabaseUrl::parse(args.database_url.as_deref(), &args.data_dir)
            .map_err(|e| ConfigError::Invalid(format!("--database-url: {e}")))?;
        let workers = args.workers.unwrap_or_else(default_workers);
        if workers == 0 && !database.is_shared() {
            return Err(ConfigError::Invalid(format!(
                "--workers 0 makes an API node whose jobs other processes run; {database} is a \
                 file only this process uses, so no job would ever run (give --workers 1 or more, \
                 or a postgres:// --database-url with `avrecon worker` processes)"
            )));
        }
        Ok(Self {
            addr: args.addr,
            data_dir: args.data_dir,
            database,
            workers,
            limits,
            auth,
            cors_origins,
        })
    }
}

impl TryFrom<LimitArgs> for Limits {
    type Error = ConfigError;

    fn try_from(args: LimitArgs) -> Result<Self, ConfigError> {
        let l = args;
        let limits = Limits {
            max_upload_bytes: l.max_upload_bytes,
            max_part_bytes: l.max_part_bytes,
            max_manifest_bytes: l.max_manifest_bytes,
            max_parts: l.max_parts,
            max_image_pixels: l.max_image_pixels,
            max_channels: l.max_channels,
            max_rir_seconds: l.max_rir_seconds,
            max_queue: l.max_queue,
            lease_seconds: l.lease_seconds,
            max_attempts: l.max_attempts,
            max_concurrent_uploads: l.max_concurrent_uploads,
            upload_stall_seconds: l.upload_stall_seconds,
            upload_timeout_seconds: l.upload_timeout_seconds,
            min_free_bytes: l.min_free_bytes,
            job_ttl_seconds: l.job_ttl_seconds,
        };
        let positive = [
            ("max-upload-bytes", limits.max_upload_bytes),
            ("max-part-bytes", limits.max_part_bytes),
            ("max-manifest-bytes", limits.max_manifest_bytes),
            ("max-image-pixels", limits.max_image_pixels),
            ("max-queue", limits.max_queue),
            ("lease-seconds", limits.lease_seconds),
            ("upload-stall-seconds", limits.upload_stall_seconds),
            ("upload-timeout-seconds", limits.upload_timeout_seconds),
            ("max-concurrent-uploads", limits.max_concurrent_uploads as u64),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ConfigError::Invalid(format!("--{name} must be greater than 0")));
        }
        if !(limits.max_rir_seconds.is_finite() && limits.max_rir_seconds > 0.0) {
            return Err(ConfigError::Invalid("--max-rir-seconds must be a positive number".into()));
        }
        if limits.max_attempts == 0 || limits.max_channels == 0 || limits.max_parts == 0 {
            return Err(ConfigError::Invalid(
                "--max-attempts, --max-channels and --max-parts must be at least 1".into(),
            ));
        }
        Ok(limits)
    }
}
