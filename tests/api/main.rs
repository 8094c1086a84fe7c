//! API tests: the real app on 127.0.0.1:0 with a temporary data folder, on SQLite. The
//! `api_postgres` binary (tests/api_postgres) runs the storage-facing modules again on
//! PostgreSQL.

/// This binary's apps run on SQLite.
const POSTGRES: bool = false;

mod bad_input;
mod browser;
mod cli;
mod clients;
mod contract;
mod database;
mod docs_snippets;
mod examples;
mod fuzz_regressions;
mod leases;
mod lifecycle;
mod openapi;
mod oracle;
mod pipelines;
mod restart;
mod room_fused;
mod room_jobs;
mod room_spread;
mod room_vision_jobs;
mod security;
mod sonar_jobs;
mod support;
