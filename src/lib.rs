//! avrecon: an HTTP service that reconstructs 3D models from vertical 360° stereo pairs,
//! microphone-array room impulse responses and imaging-sonar frames.
//!
//! # Layout
//! - [`config`]: command-line flags and `AVRECON_*` variables, validated once into [`config::Config`].
//! - [`app`]: builds the running service (storage, worker pool, HTTP server) and shuts it down.
//! - [`cli`]: the `serve`, `reconstruct` and `synth` commands.
//! - [`http`]: the router, one file per resource, and the one place errors become problem+json.
//! - [`jobs`]: the job model and state machine, the pipeline interface and registry, upload
//!   validation, the worker pool with leases, and the event hub behind SSE.
//! - [`pipelines`]: the shipped job kinds, turning manifests and inputs into core calls and
//!   core answers into results, models and artifacts.
//! - [`storage`]: SQLite through sqlx, one file of typed queries per table; inputs and artifacts
//!   are BLOBs written in the same transaction as their rows.
//! - [`core`]: pure, synchronous algorithms and file-format parsers; it never imports axum, sqlx or
//!   tokio, and does no I/O.
//! - [`synth`]: seeded renderers and simulators that produce captures with known truth.
//! - [`problem`]: the RFC 9457 problem object shared by validation, pipelines and HTTP.

pub mod app;
pub mod cli;
pub mod config;
pub mod core;
pub mod http;
pub mod jobs;
pub mod metrics;
pub mod pipelines;
pub mod problem;
pub mod storage;
pub mod synth;
