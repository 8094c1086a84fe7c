//! Room acoustics from microphone-array impulse responses (the audio half of the `room` kind,
//! after the audio-visual room geometry paper §3.3–3.4): the RIR type, swept-sine
//! deconvolution, the zero-phase high-pass, the super-directive beamformer, peak picking on the
//! angle–time energy, and image sources → reflector planes → an audio-only room; for
//! microphones spread over the room, each channel's echoes and their labelling by
//! multilateration instead of the beamformer.

pub mod beamformer;
pub mod deconvolve;
pub mod echoes;
pub mod filter;
pub mod labelling;
pub mod peaks;
pub mod reflectors;
pub mod rir;
