//! SQLite storage through sqlx: the pool (WAL, busy timeout, foreign keys, embedded migrations)
//! and one file of typed queries per table. Every byte a job owns — its manifest, uploaded
//! inputs, artifacts, result and model — lives here as a BLOB written in the same transaction as
//! its row. Nothing outside this module writes SQL, so a server database can replace SQLite by
//! reimplementing these files.

mod artifacts;
mod inputs;
mod jobs;

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteAutoVacuum, SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions,
    SqliteSynchronous,
};

pub use artifacts::{ArtifactMeta, NewArtifact};
pub use inputs::{NewInput, StoredInput};
pub use jobs::{CancelOutcome, CreateOutcome, JobFilter, NewJob, StatusCounts};

/// The file name of the database inside the data folder.
pub const DATABASE_FILE: &str = "avrecon.db";

#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("cannot prepare data folder {path}: {source}")]
    DataDir { path: PathBuf, source: std::io::Error },
    #[error("stored data is corrupt: {0}")]
    Corrupt(String),
}

/// A handle to the database; cheap to clone.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

impl Store {
    /// Open (creating if needed) the database in `data_dir` and bring its schema up to date.
    ///
    /// # Errors
    /// When the folder cannot be created, the database cannot be opened, or a migration fails.
    pub async fn open(data_dir: &Path) -> Result<Self, StorageError> {
        std::fs::create_dir_all(data_dir)
            .map_err(|source| StorageError::DataDir { path: data_dir.to_owned(), source })?;
        let path = data_dir.join(DATABASE_FILE);
        let options = SqliteConnectOptions::from_str("sqlite://")?
            .filename(&path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .auto_vacuum(SqliteAutoVacuum::Incremental)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .min_connections(1)
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Self { pool })
    }

    /// Whether the database answers a trivial query.
    pub async fn ping(&self) -> bool {
        sqlx::query("SELECT 1").execute(&self.pool).await.is_ok()
    }

    /// Size of the database file and its WAL, bytes.
    pub async fn size_bytes(&self) -> Result<i64, StorageError> {
        let pages: i64 = sqlx::query_scalar("PRAGMA page_count").fetch_one(&self.pool).await?;
        let size: i64 = sqlx::query_scalar("PRAGMA page_size").fetch_one(&self.pool).await?;
        Ok(pages * size)
    }

    /// Give the pages of deleted rows back to the file system (`PRAGMA incremental_vacuum`, the
    /// database is created with `auto_vacuum = INCREMENTAL`) and truncate the WAL. Returns the
    /// bytes the file shrank by.
    pub async fn reclaim_space(&self) -> Result<i64, StorageError> {
        let before = self.size_bytes().await?;
        sqlx::query("PRAGMA incremental_vacuum").execute(&self.pool).await?;
        sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.pool).await?;
        Ok(before - self.size_bytes().await?)
    }

    /// `PRAGMA integrity_check`: `"ok"` when the file is sound.
    pub async fn integrity_check(&self) -> Result<String, StorageError> {
        Ok(sqlx::query_scalar("PRAGMA integrity_check").fetch_one(&self.pool).await?)
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }
}

/// Lower-case hex SHA-256 of `bytes`, as recorded beside every stored input and artifact.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex(&sha2::Sha256::digest(bytes))
}

/// Lower-case hex of a byte string.
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes.iter().fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}
