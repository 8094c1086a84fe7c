//! Seeded scene renderers and simulators: each returns a capture (the files a lab would upload)
//! together with the truth it was rendered from (SPEC §5). [`room_files`] and
//! [`sonar::files`] turn a scene into the files of a job (`avrecon synth`, the demo jobs, the
//! tests).

pub mod rng;
pub mod room_audio;
mod room_files;
pub mod room_vision;
pub mod sonar;

pub use room_files::room_files;
