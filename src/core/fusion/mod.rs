//! Fusion of a room job's two halves, as pure functions on both halves' measurements in the room
//! frame (top camera at the origin): [`sides`] fuses each room side's vision and audio boundary
//! (the audio-visual paper §3.5 and §4, with materials from their disagreement); [`planes`]
//! turns sound's reflection points into planes over the image's segments and merges them with
//! vision's.

pub mod planes;
pub mod sides;
