//! The shipped reconstruction kinds: each file turns a validated manifest and its inputs into
//! calls of `core`, and the core's answers into the result JSON, the model and the artifacts.
//! This is where the pure core meets the job context; nothing here does HTTP or SQL.

pub mod room;
pub mod room_fusion;
pub mod room_vision;
pub mod sonar;
