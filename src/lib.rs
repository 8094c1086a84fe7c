//! avrecon: an HTTP service that reconstructs 3D models from vertical 360° stereo pairs,
//! microphone-array room impulse responses and imaging-sonar frames.
//!
//! # Layout
//! Dependencies point down this list; [`core`] is pure and a test (`layering`) keeps it so.
//! - [`config`]: command-line flags and `AVRECON_*` variables, validated once into [`config::Config`].
//! - [`app`]: builds the running service (storage, worker pool, HTTP server) and shuts it down.
//! - [`cli`]: the `serve`, `reconstruct`, `synth` and `check` commands.
//! - [`http`]: the router, one file per resource, and the one place errors become problem+json.
//! - [`jobs`]: the generic job machinery — the Job JSON, the pipeline interface and registry,
//!   upload intake, the worker pool with leases, the event hub behind SSE; it names no kind.
//! - [`kinds`]: one folder per job kind (`room/`, `sonar/`), each owning its manifest and
//!   validation, its stages, its result JSON, its evaluation and its model; [`kinds::shipped`]
//!   lists them.
//! - [`storage`]: SQLite through sqlx, one file of typed queries per table; inputs and artifacts
//!   are BLOBs written in the same transaction as their rows.
//! - [`synth`]: seeded renderers and simulators that produce captures with known truth (the
//!   demo jobs' captures too).
//! - [`core`]: pure, synchronous algorithms and file-format parsers (geometry, formats, vision,
//!   audio, sonar, fusion, export); it never imports the layers above, axum, sqlx or tokio, and
//!   does no I/O.
//! - [`spec`]: the spellings manifests, scenes and truth share (rotations, poses, truth).
//! - [`domain`]: job ids, statuses and records, the leaf that storage and jobs both use.
//! - [`problem`]: the RFC 9457 problem object shared by validation, pipelines and HTTP.

pub mod app;
pub mod cli;
pub mod config;
pub mod core;
pub mod domain;
pub mod http;
pub mod jobs;
pub mod kinds;
#[cfg(test)]
mod layering;
pub mod metrics;
pub mod problem;
pub mod spec;
pub mod storage;
pub mod synth;
