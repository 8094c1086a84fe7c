//! Vision for room jobs (SPEC §1, the spherical layout paper §3.2–3.5): equirectangular
//! conventions, Manhattan alignment of a 360° stereo pair, dense vertical disparity and depth,
//! graph-based segmentation, Manhattan planes, and the block world of room box and cuboids.
//!
//! The stages, in the order a room job runs them: [`align`] (the rotation that makes the room's
//! lines axis-parallel, for each image and for the pair) → [`stereo`] (disparity along columns of
//! the aligned pair) → [`depth`] (range, point cloud, the 3D position of a pixel) → [`segment`]
//! (Felzenszwalb on colour and normals) → [`planes`] (TLS planes, Manhattan filter, merging) →
//! [`cuboids`] (room box from the farthest planes, objects by extrusion). [`equirect`] holds the
//! pixel ↔ ray conventions they all share; [`labels`] names planes and cuboids and gives their
//! material attributes (the seam for a learned classifier).

pub mod align;
pub mod cuboids;
pub mod depth;
pub mod equirect;
pub mod labels;
pub mod planes;
pub mod segment;
pub mod stereo;
