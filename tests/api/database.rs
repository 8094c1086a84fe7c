//! The database under the test apps. The `api` binary runs every test on SQLite; the
//! `api_postgres` binary runs the same tests (and the scale-out ones) on PostgreSQL, each app on
//! a database of its own, created for it and dropped after it.
//!
//! The server is `AVRECON_TEST_POSTGRES` (default `postgres://postgres@127.0.0.1:5432/postgres`,
//! the machine's trust-auth server). When it does not answer, `api_postgres` runs on SQLite and
//! says so on stderr, unless `AVRECON_REQUIRE_POSTGRES=1` (set by `.ci/run`), which fails.

use std::sync::OnceLock;

use avrecon::storage::DatabaseUrl;
use sqlx::Connection;

/// The admin URL of the test server.
pub fn admin_url() -> String {
    std::env::var("AVRECON_TEST_POSTGRES")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/postgres".into())
}

/// Whether PostgreSQL is required (a CI run) rather than used when present.
pub fn postgres_required() -> bool {
    std::env::var("AVRECON_REQUIRE_POSTGRES").is_ok_and(|v| v == "1")
}

/// Whether the test server answers; checked once per binary. When it does not and is not
/// required, says so once.
pub async fn postgres_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    if let Some(known) = AVAILABLE.get() {
        return *known;
    }
    let answered = match sqlx::PgConnection::connect(&admin_url()).await {
        Ok(conn) => {
            let _ = conn.close().await;
            true
        }
        Err(e) => {
            assert!(
                !postgres_required(),
                "AVRECON_REQUIRE_POSTGRES=1 but PostgreSQL at {} does not answer: {e}",
                avrecon::storage::redact_password(&admin_url())
            );
            eprintln!(
                "NOTE: PostgreSQL at {} does not answer ({e}); the api_postgres tests ran on \
                 SQLite only",
                avrecon::storage::redact_password(&admin_url())
            );
            false
        }
    };
    *AVAILABLE.get_or_init(|| answered)
}

/// A database created for one test app, dropped (with its connections) when this is dropped.
pub struct TestDatabase {
    name: String,
    pub url: DatabaseUrl,
}

impl TestDatabase {
    /// A fresh, empty database on the test server.
    pub async fn create() -> Self {
        let name = format!("avrecon_test_{}", uuid::Uuid::now_v7().simple());
        let mut admin = sqlx::PgConnection::connect(&admin_url()).await.expect("admin connection");
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&mut admin)
            .await
            .expect("create test database");
        let _ = admin.close().await;
        let base = admin_url();
        let server = base.rsplit_once('/').map_or(base.as_str(), |(server, _)| server);
        let url = DatabaseUrl::Postgres(format!("{server}/{name}"));
        Self { name, url }
    }

    /// The raw URL of this database (for child processes).
    #[allow(dead_code, reason = "api_postgres's cluster test; the SQLite binary starts none")]
    pub fn raw_url(&self) -> String {
        match &self.url {
            DatabaseUrl::Postgres(url) => url.clone(),
            DatabaseUrl::Sqlite(path) => format!("sqlite://{}", path.display()),
        }
    }
}

impl Drop for TestDatabase {
    fn drop(&mut self) {
        let name = self.name.clone();
        // Drop may run inside the test's runtime: use a thread with a runtime of its own.
        let dropped = std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build();
            let Ok(runtime) = runtime else { return };
            runtime.block_on(async {
                if let Ok(mut admin) = sqlx::PgConnection::connect(&admin_url()).await {
                    let sql = format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)");
                    let _ = sqlx::query(sqlx::AssertSqlSafe(sql)).execute(&mut admin).await;
                    let _ = admin.close().await;
                }
            });
        });
        let _ = dropped.join();
    }
}
