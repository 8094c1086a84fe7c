//! Service configuration: command-line flags with `AVRECON_*` environment variables behind each,
//! validated once into [`Config`]. Every limit the service enforces lives in [`Limits`] and is
//! reported by `GET /v1/info`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

/// Flags of `avrecon serve` (and of a bare `avrecon`).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "AVRECON_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Folder for the SQLite database (created if missing).
    #[arg(long, env = "AVRECON_DATA_DIR", default_value = "./avrecon-data")]
    pub data_dir: PathBuf,
    /// Reconstruction worker threads (default: the number of cores).
    #[arg(long, env = "AVRECON_WORKERS")]
    pub workers: Option<usize>,
    /// File of bearer tokens (not supported yet: the service refuses to start with it set).
    #[arg(long, env = "AVRECON_TOKENS")]
    pub tokens: Option<PathBuf>,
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
        }
    }
}

impl Limits {
    pub fn lease(&self) -> Duration {
        Duration::from_secs(self.lease_seconds)
    }
}

/// The validated configuration of a running service.
#[derive(Debug, Clone)]
pub struct Config {
    pub addr: SocketAddr,
    pub data_dir: PathBuf,
    pub workers: usize,
    pub limits: Limits,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{0}")]
    Invalid(String),
}

impl Config {
    /// A configuration for tests: port 0 on loopback, the given data folder, default limits.
    pub fn for_tests(data_dir: impl Into<PathBuf>, workers: usize) -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            data_dir: data_dir.into(),
            workers,
            limits: Limits::default(),
        }
    }
}

impl TryFrom<ServeArgs> for Config {
    type Error = ConfigError;

    fn try_from(args: ServeArgs) -> Result<Self, ConfigError> {
        if let Some(path) = args.tokens {
            return Err(ConfigError::Invalid(format!(
                "AVRECON_TOKENS / --tokens ({}) is set, but bearer-token auth is not implemented in \
                 this build; refusing to start an unprotected service",
                path.display()
            )));
        }
        let l = args.limits;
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
        };
        let positive = [
            ("max-upload-bytes", limits.max_upload_bytes),
            ("max-part-bytes", limits.max_part_bytes),
            ("max-manifest-bytes", limits.max_manifest_bytes),
            ("max-image-pixels", limits.max_image_pixels),
            ("max-queue", limits.max_queue),
            ("lease-seconds", limits.lease_seconds),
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
        let workers = args
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
        if workers == 0 {
            return Err(ConfigError::Invalid("--workers must be at least 1".into()));
        }
        Ok(Self { addr: args.addr, data_dir: args.data_dir, workers, limits })
    }
}
