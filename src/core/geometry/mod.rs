//! Frames, poses and small geometric helpers shared by every reconstruction kind.
//!
//! Conventions (SPEC §1): right-handed, metres, radians; transforms are named `a_from_b`
//! and points `p_in_a`. Nothing here knows about images, sound or sonar.

pub mod pose;
pub mod side;

pub use pose::{Pose, PoseError};
pub use side::Side;
