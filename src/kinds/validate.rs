//! What every kind's manifest check uses (SPEC §3): parsing with unknown fields refused and
//! every error named by its JSON pointer, collecting field errors so a client sees all of them,
//! and reading an uploaded part's header. The spellings the kinds share (poses, rotations,
//! truth) are [`crate::spec`]'s.

use serde::de::DeserializeOwned;

use std::io::BufReader;

use crate::core::formats::image_header::{self, ImageHeader};
use crate::core::formats::wav;
use crate::jobs::pipeline::UploadedPart;
use crate::problem::{FieldError, Problem};

/// Parse `value` into `T`, naming the JSON pointer at fault (`/audio/array/preset`); an unknown
/// field is named itself (`/vision/baselin_m`).
///
/// # Errors
/// A 422 problem with one field error.
pub fn parse_typed<T: DeserializeOwned>(value: &serde_json::Value) -> Result<T, Problem> {
    serde_path_to_error::deserialize::<_, T>(value).map_err(|e| {
        let mut pointer = String::new();
        for segment in e.path().iter() {
            match segment {
                serde_path_to_error::Segment::Seq { index } => {
                    pointer.push_str(&format!("/{index}"))
                }
                serde_path_to_error::Segment::Map { key } => {
                    pointer.push('/');
                    pointer.push_str(&key.replace('~', "~0").replace('/', "~1"));
                }
                serde_path_to_error::Segment::Enum { .. }
                | serde_path_to_error::Segment::Unknown => {}
            }
        }
        let message = e.inner().to_string();
        if let Some(name) =
            message.strip_prefix("unknown field `").and_then(|m| m.split('`').next())
            && !pointer.ends_with(&format!("/{name}"))
        {
            pointer.push('/');
            pointer.push_str(name);
        }
        if pointer.is_empty() {
            pointer.push('/');
        }
        Problem::invalid(pointer, message)
    })
}

/// Collects field errors so a client sees all of them at once.
#[derive(Debug, Default)]
pub struct Errors(pub Vec<FieldError>);

impl Errors {
    pub fn add(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.0.push(FieldError::new(field, message));
    }

    pub fn push(&mut self, error: FieldError) {
        self.0.push(error);
    }

    /// `Ok(())` when nothing was collected.
    ///
    /// # Errors
    /// A 422 problem listing every collected error.
    pub fn finish(self) -> Result<(), Problem> {
        if self.0.is_empty() { Ok(()) } else { Err(Problem::invalid_fields(self.0)) }
    }
}

/// Check a number is finite and within `(low, high]`-style bounds given as a closure.
pub fn check_number(
    errors: &mut Errors,
    field: &str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    rule: &str,
) {
    if !value.is_finite() || !ok(value) {
        errors.add(field, format!("{value} is not valid: {rule}"));
    }
}

/// Read an uploaded image's header, as a message naming what is wrong.
pub fn read_image_header(part: &UploadedPart, max_pixels: u64) -> Result<ImageHeader, String> {
    let file =
        std::fs::File::open(&part.path).map_err(|e| format!("cannot read the upload: {e}"))?;
    image_header::read_header(BufReader::new(file), max_pixels).map_err(|e| e.to_string())
}

/// Read an uploaded WAV's header, as a message naming what is wrong.
pub fn read_wav_info(part: &UploadedPart) -> Result<wav::WavInfo, String> {
    let file =
        std::fs::File::open(&part.path).map_err(|e| format!("cannot read the upload: {e}"))?;
    wav::read_info(&mut BufReader::new(file)).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use super::*;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        views: Vec<Inner>,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        frame: u32,
    }

    #[test]
    fn errors_are_named_by_json_pointer() {
        let e = parse_typed::<Outer>(&serde_json::json!({"views": [{"frame": 0}, {"frame": "x"}]}))
            .expect_err("type error");
        assert_eq!(e.errors[0].field, "/views/1/frame");
        let e = parse_typed::<Outer>(&serde_json::json!({"views": [{"frame": 0, "fram": 1}]}))
            .expect_err("unknown field");
        assert_eq!(e.errors[0].field, "/views/0/fram");
        assert!(e.errors[0].message.contains("unknown field"), "{:?}", e.errors);
        let e = parse_typed::<Outer>(&serde_json::json!({})).expect_err("missing");
        assert_eq!(e.errors[0].field, "/");
        assert!(e.errors[0].message.contains("views"));
    }
}
