//! The embedded backend: one SQLite file (WAL, busy timeout, foreign keys, incremental vacuum),
//! one process. A read-then-write transaction is `BEGIN IMMEDIATE`: SQLite has one writer, so
//! taking the write lock up front is what keeps two such transactions from interleaving.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteAutoVacuum, SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions,
    SqliteSynchronous,
};
use sqlx::{Sqlite, Transaction};

use super::{Backend, StorageError, jobs};

pub(super) async fn open(path: &Path) -> Result<SqlitePool, StorageError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|source| StorageError::DataDir { path: dir.to_owned(), source })?;
    }
    let options = SqliteConnectOptions::from_str("sqlite://")?
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .auto_vacuum(SqliteAutoVacuum::Incremental)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(10));
    Ok(SqlitePoolOptions::new().max_connections(8).min_connections(1).connect_with(options).await?)
}

impl Backend for SqlitePool {
    type Db = Sqlite;

    async fn begin_exclusive(&self) -> Result<Transaction<'static, Sqlite>, sqlx::Error> {
        self.begin_with("BEGIN IMMEDIATE").await
    }

    async fn begin_write(&self) -> Result<Transaction<'static, Sqlite>, sqlx::Error> {
        self.begin_with("BEGIN IMMEDIATE").await
    }

    fn claim_next_sql(&self) -> &'static str {
        jobs::claim_next_sql!("")
    }
}

pub(super) async fn size_bytes(pool: &SqlitePool) -> Result<i64, StorageError> {
    let pages: i64 = sqlx::query_scalar("PRAGMA page_count").fetch_one(pool).await?;
    let size: i64 = sqlx::query_scalar("PRAGMA page_size").fetch_one(pool).await?;
    Ok(pages * size)
}

/// `PRAGMA incremental_vacuum` (the database is created with `auto_vacuum = INCREMENTAL`) and a
/// WAL truncate; the bytes the file shrank by.
pub(super) async fn reclaim_space(pool: &SqlitePool) -> Result<i64, StorageError> {
    let before = size_bytes(pool).await?;
    sqlx::query("PRAGMA incremental_vacuum").execute(pool).await?;
    sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(pool).await?;
    Ok(before - size_bytes(pool).await?)
}

pub(super) async fn integrity_check(pool: &SqlitePool) -> Result<String, StorageError> {
    Ok(sqlx::query_scalar("PRAGMA integrity_check").fetch_one(pool).await?)
}
