//! Storage through sqlx, on one of two databases: an embedded SQLite file (the default) or a
//! PostgreSQL server shared by many API nodes and worker processes. Every byte a job owns — its
//! manifest, uploaded inputs, artifacts, result and model — lives in the database as a BLOB
//! (SQLite) or BYTEA (PostgreSQL), written in the same transaction as its row. Nothing outside
//! this module writes SQL.
//!
//! One interface, two implementations: [`Store`]'s methods are the interface; each query is
//! written once, in SQL both databases speak (`$1` parameters, `RETURNING`, `ON CONFLICT`), and
//! [`on_pool!`] compiles its body once per driver, so every query is type-checked against both.
//! What differs between the two lives in [`sqlite`] and [`postgres`] behind the [`Backend`]
//! trait: connecting and migrating, how a read-then-write transaction excludes another
//! (`BEGIN IMMEDIATE` against PostgreSQL's advisory lock), how a worker claims a job
//! (`FOR UPDATE SKIP LOCKED` on PostgreSQL), the database's size and housekeeping, and
//! change notifications (PostgreSQL's `LISTEN/NOTIFY`; a single SQLite process needs none).

mod artifacts;
mod inputs;
mod jobs;
mod nodes;
mod postgres;
mod sqlite;

use std::path::{Path, PathBuf};

use sqlx::{PgPool, SqlitePool};

pub use artifacts::{ArtifactMeta, NewArtifact};
pub use inputs::{NewInput, StoredInput};
pub use jobs::{CancelOutcome, CreateOutcome, JobFilter, NewJob, StatusCounts};
pub use nodes::{ClusterCounts, NodeBeat};
pub use postgres::{JobChange, JobChanges};

/// The file name of the SQLite database inside the data folder.
pub const DATABASE_FILE: &str = "avrecon.db";

#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    /// The database cannot be reached now (connection refused or lost, pool timed out); the
    /// call may succeed later. The HTTP layer answers 503 with `Retry-After`.
    #[error("database unavailable: {0}")]
    Unavailable(sqlx::Error),
    #[error("database error: {0}")]
    Database(sqlx::Error),
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("cannot prepare data folder {path}: {source}")]
    DataDir { path: PathBuf, source: std::io::Error },
    #[error("cannot connect to {url}: {source}")]
    Connect { url: String, source: sqlx::Error },
    #[error("database URL {url}: {reason}")]
    BadUrl { url: String, reason: String },
    #[error("stored data is corrupt: {0}")]
    Corrupt(String),
}

impl From<sqlx::Error> for StorageError {
    fn from(e: sqlx::Error) -> Self {
        if is_unavailable(&e) { Self::Unavailable(e) } else { Self::Database(e) }
    }
}

impl StorageError {
    /// Whether waiting and retrying may help (the database is unreachable for now).
    pub fn is_unavailable(&self) -> bool {
        matches!(self, Self::Unavailable(_))
    }
}

/// Connection failures rather than errors of a query: I/O, the pool's timeout, TLS, a broken
/// protocol stream, or PostgreSQL's connection-exception and shutdown SQLSTATEs (class 08, 57P).
fn is_unavailable(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(_)
        | sqlx::Error::PoolTimedOut
        | sqlx::Error::PoolClosed
        | sqlx::Error::Tls(_)
        | sqlx::Error::Protocol(_)
        | sqlx::Error::WorkerCrashed => true,
        sqlx::Error::Database(db) => {
            db.code().is_some_and(|c| c.starts_with("08") || c.starts_with("57P"))
        }
        _ => false,
    }
}

/// Where the data lives: `sqlite://PATH` (or no URL: the data folder's `avrecon.db`) or
/// `postgres://user[:password]@host[:port]/database`.
#[derive(Clone, PartialEq, Eq)]
pub enum DatabaseUrl {
    Sqlite(PathBuf),
    Postgres(String),
}

impl DatabaseUrl {
    /// Parse `--database-url`; `None` means the SQLite file in `data_dir`.
    ///
    /// # Errors
    /// A URL of another scheme, or `sqlite://` without a path.
    pub fn parse(url: Option<&str>, data_dir: &Path) -> Result<Self, StorageError> {
        let Some(url) = url.map(str::trim).filter(|u| !u.is_empty()) else {
            return Ok(Self::Sqlite(data_dir.join(DATABASE_FILE)));
        };
        let bad = |reason: &str| StorageError::BadUrl {
            url: redact_password(url),
            reason: reason.to_owned(),
        };
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            return Ok(Self::Postgres(url.to_owned()));
        }
        if let Some(path) = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:")) {
            let path = path.split('?').next().unwrap_or_default();
            if path.is_empty() {
                return Err(bad("names no file (sqlite:///var/lib/avrecon/avrecon.db)"));
            }
            return Ok(Self::Sqlite(PathBuf::from(path)));
        }
        Err(bad("must start with sqlite:// or postgres://"))
    }

    /// Whether many processes can share it (PostgreSQL).
    pub fn is_shared(&self) -> bool {
        matches!(self, Self::Postgres(_))
    }
}

/// The URL as logs and error messages show it: the password replaced by `***`.
impl std::fmt::Display for DatabaseUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sqlite(path) => write!(f, "sqlite://{}", path.display()),
            Self::Postgres(url) => f.write_str(&redact_password(url)),
        }
    }
}

impl std::fmt::Debug for DatabaseUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DatabaseUrl({self})")
    }
}

/// `scheme://user:secret@host/db` → `scheme://user:***@host/db`; anything else unchanged.
pub fn redact_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else { return url.to_owned() };
    let authority_end = rest.find('/').unwrap_or(rest.len());
    let (authority, path) = rest.split_at(authority_end);
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{path}"),
            None => url.to_owned(),
        },
        None => url.to_owned(),
    }
}

/// What the two databases do differently; implemented by their pools.
pub(crate) trait Backend {
    type Db: sqlx::Database;

    /// A transaction that reads then writes and must not interleave with another of its kind
    /// (creating a job under the queue limit and its idempotency key; cancelling; recovering
    /// leases): SQLite's `BEGIN IMMEDIATE`, PostgreSQL's transaction-scoped advisory lock.
    async fn begin_exclusive(&self) -> Result<sqlx::Transaction<'static, Self::Db>, sqlx::Error>;

    /// A transaction whose statements lock the rows they change (claiming, finishing): SQLite's
    /// `BEGIN IMMEDIATE` again, PostgreSQL's plain `BEGIN` (row locks suffice).
    async fn begin_write(&self) -> Result<sqlx::Transaction<'static, Self::Db>, sqlx::Error>;

    /// The statement that claims the oldest queued job (bound: now, lease owner, lease end).
    fn claim_next_sql(&self) -> &'static str;
}

/// The open database.
#[derive(Debug, Clone)]
pub(crate) enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Run `$body` with `$pool` bound to the store's pool: a `&SqlitePool` in one arm, a `&PgPool`
/// in the other. The body is compiled for both drivers.
macro_rules! on_pool {
    ($store:expr, |$pool:ident| $body:expr) => {
        match &$store.pool {
            $crate::storage::Pool::Sqlite($pool) => $body,
            $crate::storage::Pool::Postgres($pool) => $body,
        }
    };
}
pub(crate) use on_pool;

/// A handle to the database; cheap to clone.
#[derive(Debug, Clone)]
pub struct Store {
    pool: Pool,
    url: DatabaseUrl,
}

impl Store {
    /// Open (creating if needed) the SQLite database in `data_dir` and bring its schema up to
    /// date.
    ///
    /// # Errors
    /// When the folder cannot be created, the database cannot be opened, or a migration fails.
    pub async fn open(data_dir: &Path) -> Result<Self, StorageError> {
        Self::connect(&DatabaseUrl::Sqlite(data_dir.join(DATABASE_FILE))).await
    }

    /// Connect to the database at `url` and bring its schema up to date (on PostgreSQL, many
    /// processes may do so at once: sqlx's migrator holds an advisory lock while it runs).
    ///
    /// # Errors
    /// [`StorageError::Connect`] (naming the URL, password hidden) when the database does not
    /// answer; migration and folder errors.
    pub async fn connect(url: &DatabaseUrl) -> Result<Self, StorageError> {
        let pool = match url {
            DatabaseUrl::Sqlite(path) => Pool::Sqlite(sqlite::open(path).await?),
            DatabaseUrl::Postgres(raw) => Pool::Postgres(
                postgres::open(raw)
                    .await
                    .map_err(|source| StorageError::Connect { url: url.to_string(), source })?,
            ),
        };
        let store = Self { pool, url: url.clone() };
        // A database migrated by a newer binary still opens: during a rolling upgrade the old
        // nodes go on beside the new ones (migrations only add).
        let (mut sqlite, mut postgres) =
            (sqlx::migrate!("./migrations/sqlite"), sqlx::migrate!("./migrations/postgres"));
        match &store.pool {
            Pool::Sqlite(pool) => sqlite.set_ignore_missing(true).run(pool).await?,
            Pool::Postgres(pool) => postgres.set_ignore_missing(true).run(pool).await?,
        }
        Ok(store)
    }

    /// Where the data lives (its `Display` hides a password).
    pub fn url(&self) -> &DatabaseUrl {
        &self.url
    }

    /// Whether other processes may share this database (PostgreSQL): job changes then arrive
    /// through [`Store::job_changes`], and a process must not treat every running job as its own.
    pub fn is_shared(&self) -> bool {
        self.url.is_shared()
    }

    /// Whether the database answers a trivial query.
    pub async fn ping(&self) -> bool {
        on_pool!(self, |pool| sqlx::query("SELECT 1").execute(pool).await.is_ok())
    }

    /// Size of the database, bytes (SQLite: the file's pages; PostgreSQL: `pg_database_size`).
    pub async fn size_bytes(&self) -> Result<i64, StorageError> {
        match &self.pool {
            Pool::Sqlite(pool) => sqlite::size_bytes(pool).await,
            Pool::Postgres(pool) => postgres::size_bytes(pool).await,
        }
    }

    /// Give the space of deleted rows back. SQLite: `PRAGMA incremental_vacuum` and a WAL
    /// truncate, returning the bytes the file shrank by; PostgreSQL: autovacuum's job, 0.
    pub async fn reclaim_space(&self) -> Result<i64, StorageError> {
        match &self.pool {
            Pool::Sqlite(pool) => sqlite::reclaim_space(pool).await,
            Pool::Postgres(_) => Ok(0),
        }
    }

    /// `"ok"` when the database is sound: SQLite's `PRAGMA integrity_check`; on PostgreSQL
    /// the server guards its pages, so `"ok"` once it answers (`avrecon check` re-hashes the
    /// bytes on both).
    pub async fn integrity_check(&self) -> Result<String, StorageError> {
        match &self.pool {
            Pool::Sqlite(pool) => sqlite::integrity_check(pool).await,
            Pool::Postgres(pool) => {
                sqlx::query("SELECT 1").execute(pool).await?;
                Ok("ok".into())
            }
        }
    }

    /// The stream of job changes every process made (PostgreSQL's `LISTEN`); `None` on SQLite,
    /// where this process is the only writer and publishes its own changes.
    ///
    /// # Errors
    /// When the listening connection cannot be opened.
    pub async fn job_changes(&self) -> Result<Option<JobChanges>, StorageError> {
        match &self.pool {
            Pool::Sqlite(_) => Ok(None),
            Pool::Postgres(pool) => postgres::listen(pool).await.map(Some),
        }
    }

    pub async fn close(&self) {
        on_pool!(self, |pool| pool.close().await);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_and_hide_their_password() {
        let dir = Path::new("/data");
        assert_eq!(
            DatabaseUrl::parse(None, dir).expect("default"),
            DatabaseUrl::Sqlite(PathBuf::from("/data/avrecon.db"))
        );
        assert_eq!(
            DatabaseUrl::parse(Some("sqlite:///tmp/a.db"), dir).expect("sqlite url"),
            DatabaseUrl::Sqlite(PathBuf::from("/tmp/a.db"))
        );
        let pg = DatabaseUrl::parse(Some("postgres://lab:s3cret@db.lab:5432/avrecon"), dir)
            .expect("postgres url");
        assert!(pg.is_shared());
        assert_eq!(pg.to_string(), "postgres://lab:***@db.lab:5432/avrecon");
        assert_eq!(
            redact_password("postgres://postgres@127.0.0.1/x"),
            "postgres://postgres@127.0.0.1/x"
        );
        let err =
            DatabaseUrl::parse(Some("mysql://root:pw@h/db"), dir).expect_err("mysql").to_string();
        assert!(err.contains("mysql://root:***@h/db") && !err.contains("pw"), "{err}");
        assert!(DatabaseUrl::parse(Some("sqlite://"), dir).is_err());
    }
}
