//! The job kinds this build ships, one folder each, and the one list of them ([`shipped`]).
//!
//! A kind's folder owns everything about it: its manifest types and their checks against the
//! uploaded parts (`manifest.rs`), its pipeline (`mod.rs`, calling its stage files in order),
//! its result JSON, its evaluation against a synthetic scene's truth, and its model. A kind
//! turns a validated manifest and its inputs into calls of [`crate::core`], and the core's
//! answers into the result, the model and the artifacts, through the generic
//! [`crate::jobs::JobContext`]; nothing here does HTTP or SQL. [`validate`] holds what every
//! kind's manifest check uses.
//!
//! - [`room`]: a room from a vertical 360° stereo pair, microphone-array impulse responses, or
//!   both fused.
//! - [`sonar`]: 3D points of an underwater object from two or more imaging-sonar views.

pub mod room;
pub mod sonar;
pub mod validate;

use std::sync::Arc;

use crate::jobs::Registry;

/// The pipelines this build ships: only real reconstructions.
pub fn shipped() -> Registry {
    let mut registry = Registry::default();
    registry.register(Arc::new(room::RoomPipeline));
    registry.register(Arc::new(sonar::SonarPipeline));
    registry
}
