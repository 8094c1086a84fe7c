//! The API tests on PostgreSQL: the storage-facing modules of `tests/api` again, each app on a
//! database of its own (created and dropped, see `tests/api/database.rs`), plus what only a
//! shared database has: several API nodes on one database, a lost connection, and the cluster of
//! processes. The modules left out do not touch storage differently (the page in a browser, the
//! OpenAPI document, its fuzzing and generated clients, the parser regressions, the
//! documentation snippets, the offline CLI) or test
//! SQLite's single-process restart, which on PostgreSQL is the cluster test's kill and takeover.
//!
//! Without a PostgreSQL server the tests run on SQLite and say so on stderr;
//! `AVRECON_REQUIRE_POSTGRES=1` (CI) makes that a failure.

/// This binary's apps run on PostgreSQL.
const POSTGRES: bool = true;

#[path = "../api/bad_input.rs"]
mod bad_input;
mod cluster;
#[path = "../api/database.rs"]
mod database;
#[path = "../api/leases.rs"]
mod leases;
#[path = "../api/lifecycle.rs"]
mod lifecycle;
#[path = "../api/oracle.rs"]
mod oracle;
#[path = "../api/pipelines.rs"]
mod pipelines;
#[path = "../api/room_jobs.rs"]
mod room_jobs;
#[path = "../api/room_vision_jobs.rs"]
mod room_vision_jobs;
mod scale_out;
#[path = "../api/security.rs"]
mod security;
#[path = "../api/sonar_jobs.rs"]
mod sonar_jobs;
#[path = "../api/support.rs"]
mod support;
