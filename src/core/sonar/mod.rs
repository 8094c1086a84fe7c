//! Sonar measurement: 3D points of underwater objects from two or more imaging-sonar views
//! (Ji et al., "Acoustic camera–based 3D measurement of underwater objects"), and the ARIS
//! recording format.

pub mod aris;
pub mod aris_beams;
pub mod associate;
pub mod evaluate;
pub mod features;
pub mod geometry;
pub mod hough;
pub mod measure;
pub mod seabed;
pub mod triangulate;

pub use geometry::{PolarImage, SonarGeometry, Spherical};
