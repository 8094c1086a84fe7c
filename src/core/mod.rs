//! Pure, synchronous algorithms: geometry, file formats, sonar, audio, vision, export. No I/O, no async, no
//! knowledge of HTTP or storage; errors are `thiserror` enums per module.

pub mod audio;
pub mod export;
pub mod formats;
pub mod fusion;
pub mod geometry;
pub mod sonar;
pub mod vision;
