//! Parsers for the file formats clients upload, reading only what validation needs from headers
//! and decoding the rest on demand.

pub mod image_header;
pub mod wav;

/// Media type given to ARIS `.aris` recordings.
pub const ARIS_MEDIA_TYPE: &str = "application/x-aris";

/// Media type of an uploaded file judged from its first bytes, never from the client's claim:
/// `image/png`, `image/jpeg`, `image/tiff`, `audio/wav`, `application/x-aris`, `application/json`
/// or `application/octet-stream`.
pub fn sniff_media_type(prefix: &[u8]) -> &'static str {
    if let Ok(Some(kind)) = image_header::sniff(prefix) {
        return kind.media_type();
    }
    let riff_wave = prefix.len() >= 12
        && matches!(&prefix[0..4], b"RIFF" | b"RF64" | b"BW64")
        && &prefix[8..12] == b"WAVE";
    if riff_wave {
        return "audio/wav";
    }
    if crate::core::sonar::aris::looks_like_aris(prefix) {
        return ARIS_MEDIA_TYPE;
    }
    let text = prefix.iter().copied().find(|b| !b.is_ascii_whitespace());
    if matches!(text, Some(b'{' | b'[')) {
        return "application/json";
    }
    "application/octet-stream"
}
