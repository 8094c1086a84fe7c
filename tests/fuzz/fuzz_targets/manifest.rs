//! The manifest parser and every kind's validation on arbitrary manifest bytes, with real file parts beside it (the checks are in `../checks.rs`).
#![no_main]

#[allow(dead_code)] // each target uses one of the checks
#[path = "../checks.rs"]
mod checks;

libfuzzer_sys::fuzz_target!(|data: &[u8]| checks::manifest(data));
