//! Seeded scene renderers and simulators: each returns a capture (the files a lab would upload)
//! together with the truth it was rendered from (SPEC §5).

pub mod rng;
pub mod room_audio;
mod room_files;
pub mod room_vision;
pub mod sonar;

pub use room_files::room_files;
