//! `avrecon check --data-dir DIR` (or `--database-url URL`): is the database sound? Runs SQLite's
//! `PRAGMA integrity_check` (PostgreSQL guards its own pages),
//! re-hashes every stored input and artifact against the SHA-256 recorded with it, and counts the
//! jobs by status (a job still `running` after the service stopped would be re-queued at the
//! next start). The crash test (`tests/crash/run.py`) ends with it; so can a lab's backup script.

use std::path::PathBuf;

use crate::storage::{DatabaseUrl, StorageError, Store};

#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The data folder to check (the service may be running on it).
    #[arg(long, env = "AVRECON_DATA_DIR", default_value = "./avrecon-data")]
    pub data_dir: PathBuf,
    /// The database to check instead of the data folder's SQLite file (`sqlite://…`,
    /// `postgres://…`).
    #[arg(long, env = "AVRECON_DATABASE_URL")]
    pub database_url: Option<String>,
}

/// What a check found.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct CheckReport {
    pub integrity: String,
    pub jobs: Vec<(String, u64)>,
    pub inputs: u64,
    pub artifacts: u64,
    /// One line per input or artifact whose bytes do not match their SHA-256.
    pub mismatches: Vec<String>,
}

impl CheckReport {
    pub fn is_sound(&self) -> bool {
        self.integrity == "ok" && self.mismatches.is_empty()
    }
}

impl std::fmt::Display for CheckReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "integrity_check: {}", self.integrity)?;
        let jobs: Vec<String> = self.jobs.iter().map(|(s, n)| format!("{s} {n}")).collect();
        writeln!(f, "jobs: {}", if jobs.is_empty() { "none".into() } else { jobs.join(", ") })?;
        writeln!(f, "inputs: {} checked; artifacts: {} checked", self.inputs, self.artifacts)?;
        for m in &self.mismatches {
            writeln!(f, "MISMATCH {m}")?;
        }
        write!(f, "{}", if self.is_sound() { "sound" } else { "NOT SOUND" })
    }
}

/// Check the data folder.
///
/// # Errors
/// When the database cannot be opened or read.
pub async fn check(args: &CheckArgs) -> Result<CheckReport, StorageError> {
    let url = DatabaseUrl::parse(args.database_url.as_deref(), &args.data_dir)?;
    let store = Store::connect(&url).await?;
    let mut report =
        CheckReport { integrity: store.integrity_check().await?, ..Default::default() };
    let jobs = store.all_jobs().await?;
    for job in &jobs {
        match report.jobs.iter_mut().find(|(s, _)| s == job.status.as_str()) {
            Some((_, n)) => *n += 1,
            None => report.jobs.push((job.status.as_str().to_owned(), 1)),
        }
        match store.job_inputs(&job.id).await {
            Ok(inputs) => report.inputs += inputs.len() as u64,
            Err(StorageError::Corrupt(message)) => report.mismatches.push(message),
            Err(e) => return Err(e),
        }
        for (name, sha256, data) in store.artifact_digests(&job.id).await? {
            report.artifacts += 1;
            if crate::storage::sha256_hex(&data) != sha256 {
                report.mismatches.push(format!("artifact {name} of job {}", job.id));
            }
        }
    }
    report.jobs.sort();
    store.close().await;
    Ok(report)
}
