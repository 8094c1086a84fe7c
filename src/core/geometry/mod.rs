//! Frames, poses and small geometric helpers shared by every reconstruction kind.
//!
//! Conventions (SPEC §1): right-handed, metres, radians; transforms are named `a_from_b`
//! and points `p_in_a`. Nothing here knows about images, sound or sonar.

pub mod pose;
pub mod side;

pub use pose::{Pose, PoseError};
pub use side::Side;

/// The Euclidean distance between two points.
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The mean of `points` (the origin for none).
pub fn centroid(points: &[[f64; 3]]) -> [f64; 3] {
    let n = points.len().max(1) as f64;
    [0, 1, 2].map(|a| points.iter().map(|p| p[a]).sum::<f64>() / n)
}
