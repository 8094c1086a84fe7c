//! Reader for Sound Metrics ARIS recordings (`.aris`, format DDF_05): the file header, the frame
//! headers, and each frame as a [`PolarImage`] with the [`SonarGeometry`] it was taken with.
//! Parses from bytes held in memory; it opens no files. It does not read DIDSON files (DDF_03/04)
//! and does not undo the raw beam order of live sonar packets.
//!
//! The layout comes from the public ARIS file SDK (SoundMetrics/aris-file-sdk):
//! `type-definitions/C/FileHeader.h` and `FrameHeader.h` (field offsets),
//! `docs/understanding-aris-data.md` (file structure, range formulas, beam order),
//! `common-code/FrameFuncs.c` (beam count from the ping mode) and `beam-width-metrics/`
//! (beam angles, transcribed in [`super::aris_beams`]). In short:
//!
//! - All numbers are little-endian. A 1024-byte file header (signature `"DDF\x05"`,
//!   `0x05464444`) is followed by frames, each a 1024-byte frame header and
//!   `beams × samples` one-byte samples (0–255 for 0–80 dB).
//! - The beam count follows from the ping mode (1–2: 48, 3–5: 96, 6–8: 64, 9–12: 128). The frame
//!   count follows from the file size; the file header's frame count is not trusted (SDK advice).
//! - Samples are stored range-major: sample `s` of beam `b` at `s · beams + b`, `s = 0` nearest
//!   (the SDK docs leave this implicit; `sample.aris` shows it). Beam 0 is the right-most beam,
//!   so this reader flips the columns to put the most negative azimuth (left) in column 0
//!   (SPEC §3).
//! - Range window: start `= SampleStartDelay · c / 2`, length `= SamplesPerBeam · SamplePeriod ·
//!   c / 2`, with delay and period in µs and `c` the frame's `SoundSpeed`. The SDK places sample
//!   `s` at `start + s · SamplePeriod · c / 2`; here row `s` is the bin that begins there.
//! - Beam azimuths come from the SDK's table for the model (`TheSystemType`: 0 ARIS 1800,
//!   1 ARIS 3000, 2 ARIS 1200), the beam count and the lens (`LargeLens`: telephoto), not from a
//!   uniform spacing.
//!
//! The SDK says nothing about the elevation aperture. [`ArisFrameHeader::elevation_fov_rad`]
//! uses the manufacturer's 14° for the standard lenses and 3° for the telephoto lens (from the
//! manufacturer's lens brochure as we recall it, not from the SDK: check before relying on it);
//! a sonar job can override it with its sensor block.
//!
//! [`ArisRecording::parse`] checks every frame header, so once a recording parses, every frame in
//! it decodes.

use crate::core::sonar::aris_beams::{self, BeamTable};
use crate::core::sonar::geometry::{PolarImage, SonarGeometry};

/// Size of the file header, bytes.
pub const FILE_HEADER_BYTES: usize = 1024;
/// Size of each frame header, bytes.
pub const FRAME_HEADER_BYTES: usize = 1024;
/// Signature of an ARIS file, `"DDF\x05"` read as a little-endian `u32`.
pub const ARIS_SIGNATURE: u32 = 0x0546_4444;

/// Largest `SamplesPerBeam` accepted. Far above any setting of the sonar (it records a few
/// thousand samples at most); it only refuses garbage.
pub const MAX_SAMPLES_PER_BEAM: u32 = 65_535;
/// Largest `SamplePeriod` accepted, µs (the SDK documents 4–100 µs).
pub const MAX_SAMPLE_PERIOD_US: u32 = 1_000;
/// Largest `SampleStartDelay` accepted, µs (the SDK documents 930–65 535 µs).
pub const MAX_SAMPLE_START_DELAY_US: u32 = 1_000_000;
/// Accepted `SoundSpeed` range, m/s: generous bounds around sound in water (about 1400–1560).
pub const SOUND_SPEED_RANGE_MPS: (f64, f64) = (1_000.0, 2_000.0);

/// Elevation aperture of the standard ARIS lenses, degrees (manufacturer's specification).
const STANDARD_LENS_ELEVATION_FOV_DEG: f64 = 14.0;
/// Elevation aperture of the ARIS telephoto lens, degrees (unconfirmed, see the module doc).
const TELEPHOTO_LENS_ELEVATION_FOV_DEG: f64 = 3.0;

/// Byte offsets of the fields read from the file header (`FileHeader.h`).
mod file_field {
    pub const VERSION: usize = 0;
    pub const FRAME_COUNT: usize = 4;
    pub const NUM_RAW_BEAMS: usize = 16;
    pub const SAMPLES_PER_CHANNEL: usize = 24;
    pub const SERIAL_NUMBER: usize = 44;
    pub const DATE: (usize, usize) = (48, 32);
    pub const HEADER_ID: (usize, usize) = (80, 256);
}

/// Byte offsets of the fields read from a frame header (`FrameHeader.h`).
mod frame_field {
    pub const FRAME_INDEX: usize = 0;
    pub const FRAME_TIME: usize = 4;
    pub const VERSION: usize = 12;
    pub const WINDOW_START: usize = 52;
    pub const WINDOW_LENGTH: usize = 56;
    pub const WATER_TEMP: usize = 224;
    pub const PING_MODE: usize = 436;
    pub const FREQUENCY_HI_LOW: usize = 440;
    pub const SAMPLE_PERIOD: usize = 452;
    pub const SOUND_SPEED: usize = 464;
    pub const SAMPLES_PER_BEAM: usize = 468;
    pub const SAMPLE_START_DELAY: usize = 476;
    pub const LARGE_LENS: usize = 480;
    pub const SYSTEM_TYPE: usize = 484;
    pub const SERIAL_NUMBER: usize = 488;
    pub const REORDERED_SAMPLES: usize = 516;
}

/// Why an ARIS recording was refused.
#[derive(Debug, thiserror::Error)]
pub enum ArisError {
    #[error("not an ARIS file: it starts with {found:02x?}, expected \"DDF\\x05\" (44 44 46 05)")]
    BadSignature { found: Vec<u8> },
    #[error("DIDSON DDF_0{version} file: only ARIS recordings (DDF_05) are supported")]
    Didson { version: u8 },
    #[error("file is {len} bytes, shorter than the {need} bytes of {what}: truncated?")]
    TooShort { len: usize, need: usize, what: &'static str },
    #[error(
        "file is {len} bytes but the header declares frames of {frame_bytes} bytes: truncated?"
    )]
    NoWholeFrame { len: usize, frame_bytes: usize },
    #[error(
        "file is {len} bytes: after the {FILE_HEADER_BYTES}-byte file header and {whole} frames of \
         {frame_bytes} bytes, {partial} bytes of a partial frame remain: truncated?"
    )]
    PartialFrame { len: usize, whole: usize, frame_bytes: usize, partial: usize },
    #[error("frame {frame}: unknown ping mode {ping_mode} (ARIS ping modes are 1 to 12)")]
    UnknownPingMode { frame: usize, ping_mode: u32 },
    #[error(
        "frame {frame}: unknown system type {code} (0 = ARIS 1800, 1 = ARIS 3000, 2 = ARIS 1200)"
    )]
    UnknownSystemType { frame: usize, code: u32 },
    #[error("frame {frame}: {field} is {value}, outside the plausible range {range}: corrupted?")]
    AbsurdHeaderValue { frame: usize, field: &'static str, value: String, range: String },
    #[error(
        "frame {frame}: frame header signature is {found:#010x}, expected {ARIS_SIGNATURE:#010x}: \
         corrupted?"
    )]
    BadFrameSignature { frame: usize, found: u32 },
    #[error(
        "frame {frame} declares {beams} beams × {samples} samples but frame 0 declares \
         {first_beams} × {first_samples}; an ARIS file keeps one frame size throughout: corrupted?"
    )]
    InconsistentFrame {
        frame: usize,
        beams: usize,
        samples: usize,
        first_beams: usize,
        first_samples: usize,
    },
    #[error(
        "frame {frame}: samples are in the sonar's raw beam order (ReorderedSamples = 0), which \
         this reader does not undo"
    )]
    RawSampleOrder { frame: usize },
    #[error(
        "no beam-angle table in the ARIS SDK for an {system} with {beams} beams{}",
        lens_note(*.telephoto)
    )]
    NoBeamTable { system: ArisSystemType, beams: usize, telephoto: bool },
    #[error("frame index {index} out of range: the file holds {count} frames")]
    FrameOutOfRange { index: usize, count: usize },
}

/// The sonar model (`TheSystemType` in the frame header).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArisSystemType {
    Aris1800,
    Aris3000,
    Aris1200,
}

impl ArisSystemType {
    /// The model for a header code (0 = ARIS 1800, 1 = ARIS 3000, 2 = ARIS 1200).
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Aris1800),
            1 => Some(Self::Aris3000),
            2 => Some(Self::Aris1200),
            _ => None,
        }
    }

    /// The header code of the model.
    pub fn code(self) -> u32 {
        match self {
            Self::Aris1800 => 0,
            Self::Aris3000 => 1,
            Self::Aris1200 => 2,
        }
    }

    /// Marketing name, e.g. `"ARIS 3000"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Aris1800 => "ARIS 1800",
            Self::Aris3000 => "ARIS 3000",
            Self::Aris1200 => "ARIS 1200",
        }
    }
}

impl std::fmt::Display for ArisSystemType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Beam count of an ARIS ping mode (`get_beams_from_pingmode` in the SDK), `None` if unknown.
pub fn beams_of_ping_mode(ping_mode: u32) -> Option<usize> {
    match ping_mode {
        1 | 2 => Some(48),
        3..=5 => Some(96),
        6..=8 => Some(64),
        9..=12 => Some(128),
        _ => None,
    }
}

/// Whether `prefix` (the first bytes of an upload) starts like an ARIS recording: only the
/// 4-byte signature is checked, so a `true` still needs [`ArisRecording::parse`].
///
/// ```
/// use avrecon::core::sonar::aris::looks_like_aris;
/// assert!(looks_like_aris(b"DDF\x05\x06\x00\x00\x00"));
/// assert!(!looks_like_aris(b"\x89PNG\r\n\x1a\n"));
/// assert!(!looks_like_aris(b"DDF"));
/// ```
pub fn looks_like_aris(prefix: &[u8]) -> bool {
    prefix.get(..4) == Some(ARIS_SIGNATURE.to_le_bytes().as_slice())
}

/// The facts of the file header worth keeping. Most of its fields are obsolete (the SDK says to
/// read the frame headers instead); the `*_declared` values are what the writer claimed.
#[derive(Debug, Clone, PartialEq)]
pub struct ArisFileHeader {
    /// File format signature, always [`ARIS_SIGNATURE`] once parsed.
    pub version: u32,
    /// Frame count written in the file header; [`ArisRecording::frame_count`] is authoritative.
    pub frame_count_declared: u32,
    /// Beam count written in the file header (`NumRawBeams`).
    pub beam_count_declared: u32,
    /// Samples per beam written in the file header (`SamplesPerChannel`).
    pub samples_per_beam_declared: u32,
    /// Sonar serial number.
    pub serial_number: u32,
    /// Recording date as the writer formatted it (often empty).
    pub date: String,
    /// User's label for the file (often empty).
    pub header_id: String,
}

/// The facts of one frame header that imaging needs.
#[derive(Debug, Clone, PartialEq)]
pub struct ArisFrameHeader {
    /// Frame number written by the recorder (not necessarily the position in the file).
    pub frame_index: u32,
    /// PC time stamp when recorded, microseconds since 1970-01-01 UTC.
    pub frame_time_us: u64,
    /// ARIS ping mode, 1–12.
    pub ping_mode: u32,
    /// Number of beams, from the ping mode.
    pub beam_count: usize,
    /// Number of range samples per beam.
    pub samples_per_beam: usize,
    /// Delay from transmit until the first sample, µs.
    pub sample_start_delay_us: u32,
    /// Time between range samples, µs.
    pub sample_period_us: u32,
    /// Sound speed the sonar used, m/s.
    pub sound_speed_mps: f64,
    /// High-frequency (`true`) or low-frequency transmit.
    pub frequency_high: bool,
    /// The telephoto ("large") lens is fitted; it changes the beam angles.
    pub telephoto: bool,
    /// Sonar model.
    pub system_type: ArisSystemType,
    /// Sonar serial number as labelled on the housing.
    pub serial_number: u32,
    /// Water temperature from the housing sensor, °C (NaN when absent).
    pub water_temp_c: f64,
    /// The `WindowStart` field as written, metres. Informational: writers may fill it with a
    /// nominal sound speed; [`Self::window_start_m`] is what imaging uses.
    pub window_start_field_m: f64,
    /// The `WindowLength` field as written, metres (see [`Self::window_start_field_m`]).
    pub window_length_field_m: f64,
}

impl ArisFrameHeader {
    /// Range of the first sample: `SampleStartDelay · c / 2`, metres.
    pub fn window_start_m(&self) -> f64 {
        f64::from(self.sample_start_delay_us) * 1e-6 * self.sound_speed_mps / 2.0
    }

    /// Range covered by one sample: `SamplePeriod · c / 2`, metres.
    pub fn sample_length_m(&self) -> f64 {
        f64::from(self.sample_period_us) * 1e-6 * self.sound_speed_mps / 2.0
    }

    /// Length of the range window: `SamplesPerBeam · SamplePeriod · c / 2`, metres.
    pub fn window_length_m(&self) -> f64 {
        self.samples_per_beam as f64 * self.sample_length_m()
    }

    /// The SDK beam table for this model, beam count and lens.
    ///
    /// # Errors
    /// [`ArisError::NoBeamTable`] when the SDK has no table for the combination.
    pub fn beam_table(&self) -> Result<&'static BeamTable, ArisError> {
        aris_beams::beam_table(self.system_type, self.beam_count, self.telephoto).ok_or(
            ArisError::NoBeamTable {
                system: self.system_type,
                beams: self.beam_count,
                telephoto: self.telephoto,
            },
        )
    }

    /// Azimuth of each image column, radians, column 0 the left-most beam (strictly increasing).
    ///
    /// # Errors
    /// [`ArisError::NoBeamTable`] when the SDK has no table for the model, beams and lens.
    pub fn beam_azimuths_rad(&self) -> Result<Vec<f64>, ArisError> {
        // Column j shows file beam n-1-j; the tables grow to the left (see `aris_beams`).
        let centers = self.beam_table()?.centers_deg;
        Ok(centers.iter().rev().map(|deg| (-deg).to_radians()).collect())
    }

    /// Full elevation aperture for the lens, radians (see the module doc).
    pub fn elevation_fov_rad(&self) -> f64 {
        let deg = if self.telephoto {
            TELEPHOTO_LENS_ELEVATION_FOV_DEG
        } else {
            STANDARD_LENS_ELEVATION_FOV_DEG
        };
        deg.to_radians()
    }

    /// Where each pixel of this frame's image looks.
    ///
    /// # Errors
    /// [`ArisError::NoBeamTable`] when the SDK has no table for the model, beams and lens.
    pub fn geometry(&self) -> Result<SonarGeometry, ArisError> {
        let range_min_m = self.window_start_m();
        Ok(SonarGeometry {
            range_min_m,
            range_max_m: range_min_m + self.window_length_m(),
            rows: self.samples_per_beam,
            beam_azimuths_rad: self.beam_azimuths_rad()?,
            elevation_fov_rad: self.elevation_fov_rad(),
        })
    }
}

/// A parsed ARIS recording borrowing the bytes it was parsed from.
#[derive(Debug, Clone)]
pub struct ArisRecording<'a> {
    pub header: ArisFileHeader,
    bytes: &'a [u8],
    frame_count: usize,
    frame_bytes: usize,
}

impl<'a> ArisRecording<'a> {
    /// Parses and checks a whole `.aris` file: signature, sizes, and every frame header (known
    /// ping mode, system type and beam table, plausible sample counts, period, delay and sound
    /// speed, one frame size throughout, frame count from the file size with no partial frame).
    /// Nothing is copied or allocated in proportion to the file.
    ///
    /// ```
    /// use avrecon::core::sonar::aris::{ArisError, ArisRecording};
    /// let mut cut = b"DDF\x05".to_vec();
    /// cut.resize(600, 0);
    /// let err = ArisRecording::parse(&cut).unwrap_err();
    /// assert!(matches!(err, ArisError::TooShort { len: 600, .. }), "{err}");
    /// ```
    ///
    /// # Errors
    /// [`ArisError::BadSignature`] or [`ArisError::Didson`] for other files;
    /// [`ArisError::TooShort`], [`ArisError::NoWholeFrame`] or [`ArisError::PartialFrame`] for a
    /// truncated file; the other variants for a corrupted or unsupported frame header.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, ArisError> {
        check_signature(bytes)?;
        let len = bytes.len();
        let file_header = header_at(bytes, 0).ok_or(ArisError::TooShort {
            len,
            need: FILE_HEADER_BYTES,
            what: "the file header",
        })?;
        let first = header_at(bytes, FILE_HEADER_BYTES).ok_or(ArisError::TooShort {
            len,
            need: FILE_HEADER_BYTES + FRAME_HEADER_BYTES,
            what: "the file header and the first frame header",
        })?;
        let frame0 = parse_frame_header(first, 0)?;

        // At most 1024 + 128 · MAX_SAMPLES_PER_BEAM bytes: no overflow.
        let frame_bytes = FRAME_HEADER_BYTES + frame0.beam_count * frame0.samples_per_beam;
        let after_header = len - FILE_HEADER_BYTES;
        let (whole, partial) = (after_header / frame_bytes, after_header % frame_bytes);
        if whole == 0 {
            return Err(ArisError::NoWholeFrame { len, frame_bytes });
        }
        if partial != 0 {
            return Err(ArisError::PartialFrame { len, whole, frame_bytes, partial });
        }

        let recording =
            Self { header: parse_file_header(file_header), bytes, frame_count: whole, frame_bytes };
        for frame in 1..whole {
            let h = recording.frame_header(frame)?;
            if (h.beam_count, h.samples_per_beam) != (frame0.beam_count, frame0.samples_per_beam) {
                return Err(ArisError::InconsistentFrame {
                    frame,
                    beams: h.beam_count,
                    samples: h.samples_per_beam,
                    first_beams: frame0.beam_count,
                    first_samples: frame0.samples_per_beam,
                });
            }
        }
        Ok(recording)
    }

    /// Number of frames, from the file size.
    pub fn frame_count(&self) -> usize {
        self.frame_count
    }

    /// Size of one frame (header and samples), bytes.
    pub fn frame_bytes(&self) -> usize {
        self.frame_bytes
    }

    /// The header of frame `index` (0-based position in the file).
    ///
    /// # Errors
    /// [`ArisError::FrameOutOfRange`] for an index past the last frame.
    pub fn frame_header(&self, index: usize) -> Result<ArisFrameHeader, ArisError> {
        let start = self.frame_start(index)?;
        let header = header_at(self.bytes, start).ok_or_else(|| self.truncated())?;
        parse_frame_header(header, index)
    }

    /// Frame `index` as a polar image (row 0 the nearest sample, column 0 the left-most beam,
    /// intensities `sample / 255`) with the geometry it was taken with.
    ///
    /// # Errors
    /// [`ArisError::FrameOutOfRange`] for an index past the last frame.
    pub fn frame(&self, index: usize) -> Result<(PolarImage, SonarGeometry), ArisError> {
        let header = self.frame_header(index)?;
        let geometry = header.geometry()?;
        let (beams, samples) = (header.beam_count, header.samples_per_beam);
        let data_start = self.frame_start(index)? + FRAME_HEADER_BYTES;
        let data = self
            .bytes
            .get(data_start..data_start + beams * samples)
            .ok_or_else(|| self.truncated())?;
        let mut image = PolarImage::zeros(samples, beams);
        for (row_out, row_in) in image.data.chunks_exact_mut(beams).zip(data.chunks_exact(beams)) {
            for (out, &sample) in row_out.iter_mut().zip(row_in.iter().rev()) {
                *out = f32::from(sample) / 255.0;
            }
        }
        Ok((image, geometry))
    }

    /// Byte offset of frame `index`: `1024 + index · frame_bytes`.
    fn frame_start(&self, index: usize) -> Result<usize, ArisError> {
        if index >= self.frame_count {
            return Err(ArisError::FrameOutOfRange { index, count: self.frame_count });
        }
        // In range because `parse` checked that all `frame_count` frames fit in the bytes.
        Ok(FILE_HEADER_BYTES + index * self.frame_bytes)
    }

    /// The error for bytes that `parse` found but are missing now (unreachable in practice).
    fn truncated(&self) -> ArisError {
        ArisError::NoWholeFrame { len: self.bytes.len(), frame_bytes: self.frame_bytes }
    }
}

/// Checks the 4-byte signature; DIDSON files (`"DDF\x03"`, `"DDF\x04"`) get their own error.
fn check_signature(bytes: &[u8]) -> Result<(), ArisError> {
    let signature = ARIS_SIGNATURE.to_le_bytes();
    let prefix = bytes.get(..4).unwrap_or(bytes);
    match prefix {
        _ if prefix == signature => Ok(()),
        [b'D', b'D', b'F', version @ (3 | 4)] => Err(ArisError::Didson { version: *version }),
        _ if prefix.len() < 4 && signature.starts_with(prefix) => Err(ArisError::TooShort {
            len: bytes.len(),
            need: FILE_HEADER_BYTES,
            what: "the file header",
        }),
        _ => Err(ArisError::BadSignature { found: prefix.to_vec() }),
    }
}

fn lens_note(telephoto: bool) -> &'static str {
    if telephoto { " and a telephoto lens" } else { "" }
}

/// The 1024-byte header starting at `offset`, if the bytes hold all of it.
fn header_at(bytes: &[u8], offset: usize) -> Option<&[u8; 1024]> {
    bytes.get(offset..offset.checked_add(1024)?)?.try_into().ok()
}

fn u32_at(header: &[u8; 1024], at: usize) -> u32 {
    let mut word = [0u8; 4];
    word.copy_from_slice(&header[at..at + 4]);
    u32::from_le_bytes(word)
}

fn u64_at(header: &[u8; 1024], at: usize) -> u64 {
    let mut word = [0u8; 8];
    word.copy_from_slice(&header[at..at + 8]);
    u64::from_le_bytes(word)
}

fn f32_at(header: &[u8; 1024], at: usize) -> f64 {
    f64::from(f32::from_bits(u32_at(header, at)))
}

/// A NUL-terminated text field, decoded leniently.
fn text_at(header: &[u8; 1024], (at, len): (usize, usize)) -> String {
    let field = &header[at..at + len];
    let end = field.iter().position(|&b| b == 0).unwrap_or(len);
    String::from_utf8_lossy(&field[..end]).trim().to_owned()
}

fn absurd(frame: usize, field: &'static str, value: impl ToString, range: String) -> ArisError {
    ArisError::AbsurdHeaderValue { frame, field, value: value.to_string(), range }
}

fn parse_file_header(h: &[u8; 1024]) -> ArisFileHeader {
    ArisFileHeader {
        version: u32_at(h, file_field::VERSION),
        frame_count_declared: u32_at(h, file_field::FRAME_COUNT),
        beam_count_declared: u32_at(h, file_field::NUM_RAW_BEAMS),
        samples_per_beam_declared: u32_at(h, file_field::SAMPLES_PER_CHANNEL),
        serial_number: u32_at(h, file_field::SERIAL_NUMBER),
        date: text_at(h, file_field::DATE),
        header_id: text_at(h, file_field::HEADER_ID),
    }
}

/// Reads and checks the header of the frame at position `frame`.
fn parse_frame_header(h: &[u8; 1024], frame: usize) -> Result<ArisFrameHeader, ArisError> {
    use frame_field as f;
    // Writers fill the frame signature; tolerate a zero from writers that leave it out.
    let signature = u32_at(h, f::VERSION);
    if signature != ARIS_SIGNATURE && signature != 0 {
        return Err(ArisError::BadFrameSignature { frame, found: signature });
    }
    let ping_mode = u32_at(h, f::PING_MODE);
    let beam_count =
        beams_of_ping_mode(ping_mode).ok_or(ArisError::UnknownPingMode { frame, ping_mode })?;
    let code = u32_at(h, f::SYSTEM_TYPE);
    let system_type =
        ArisSystemType::from_code(code).ok_or(ArisError::UnknownSystemType { frame, code })?;

    let samples = u32_at(h, f::SAMPLES_PER_BEAM);
    if !(1..=MAX_SAMPLES_PER_BEAM).contains(&samples) {
        return Err(absurd(
            frame,
            "SamplesPerBeam",
            samples,
            format!("1..={MAX_SAMPLES_PER_BEAM}"),
        ));
    }
    let sample_period_us = u32_at(h, f::SAMPLE_PERIOD);
    if !(1..=MAX_SAMPLE_PERIOD_US).contains(&sample_period_us) {
        let range = format!("1..={MAX_SAMPLE_PERIOD_US} µs");
        return Err(absurd(frame, "SamplePeriod", format!("{sample_period_us} µs"), range));
    }
    let sample_start_delay_us = u32_at(h, f::SAMPLE_START_DELAY);
    if sample_start_delay_us > MAX_SAMPLE_START_DELAY_US {
        let range = format!("0..={MAX_SAMPLE_START_DELAY_US} µs");
        return Err(absurd(
            frame,
            "SampleStartDelay",
            format!("{sample_start_delay_us} µs"),
            range,
        ));
    }
    let sound_speed_mps = f32_at(h, f::SOUND_SPEED);
    let (c_min, c_max) = SOUND_SPEED_RANGE_MPS;
    if !(c_min..=c_max).contains(&sound_speed_mps) {
        let range = format!("{c_min}..={c_max} m/s");
        return Err(absurd(frame, "SoundSpeed", format!("{sound_speed_mps} m/s"), range));
    }
    if u32_at(h, f::REORDERED_SAMPLES) == 0 {
        return Err(ArisError::RawSampleOrder { frame });
    }

    let header = ArisFrameHeader {
        frame_index: u32_at(h, f::FRAME_INDEX),
        frame_time_us: u64_at(h, f::FRAME_TIME),
        ping_mode,
        beam_count,
        samples_per_beam: samples as usize,
        sample_start_delay_us,
        sample_period_us,
        sound_speed_mps,
        frequency_high: u32_at(h, f::FREQUENCY_HI_LOW) != 0,
        telephoto: u32_at(h, f::LARGE_LENS) != 0,
        system_type,
        serial_number: u32_at(h, f::SERIAL_NUMBER),
        water_temp_c: f32_at(h, f::WATER_TEMP),
        window_start_field_m: f32_at(h, f::WINDOW_START),
        window_length_field_m: f32_at(h, f::WINDOW_LENGTH),
    };
    header.beam_table()?;
    Ok(header)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `sample.aris` from the SDK (see `../shared/data/aris/README.md`), or `None` with a note
    /// when it is not there. `AVRECON_ARIS_SAMPLE` overrides the path.
    fn sample() -> Option<Vec<u8>> {
        let path = std::env::var("AVRECON_ARIS_SAMPLE").unwrap_or_else(|_| {
            concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/aris/sample.aris").to_owned()
        });
        match std::fs::read(&path) {
            Ok(bytes) => Some(bytes),
            Err(e) => {
                eprintln!("skipped: ARIS sample {path} not found ({e})");
                None
            }
        }
    }

    /// Settings of a synthetic recording.
    #[derive(Clone)]
    struct Synth {
        ping_mode: u32,
        samples: u32,
        frames: usize,
        system: u32,
        telephoto: bool,
        delay_us: u32,
        period_us: u32,
        sound_speed_mps: f32,
    }

    impl Default for Synth {
        fn default() -> Self {
            Self {
                ping_mode: 9,
                samples: 20,
                frames: 2,
                system: 1,
                telephoto: false,
                delay_us: 2_000,
                period_us: 10,
                sound_speed_mps: 1_500.0,
            }
        }
    }

    fn put_u32(bytes: &mut [u8], at: usize, value: u32) {
        bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
    }

    /// A minimal valid file; `value(frame, sample, file_beam)` gives each byte of data.
    fn synth(s: &Synth, value: impl Fn(usize, usize, usize) -> u8) -> Vec<u8> {
        let beams = beams_of_ping_mode(s.ping_mode).unwrap_or(48);
        let samples = s.samples as usize;
        let mut out = vec![0u8; FILE_HEADER_BYTES];
        put_u32(&mut out, file_field::VERSION, ARIS_SIGNATURE);
        put_u32(&mut out, file_field::FRAME_COUNT, s.frames as u32);
        for frame in 0..s.frames {
            let mut h = vec![0u8; FRAME_HEADER_BYTES];
            put_u32(&mut h, frame_field::FRAME_INDEX, frame as u32);
            put_u32(&mut h, frame_field::VERSION, ARIS_SIGNATURE);
            put_u32(&mut h, frame_field::PING_MODE, s.ping_mode);
            put_u32(&mut h, frame_field::SAMPLES_PER_BEAM, s.samples);
            put_u32(&mut h, frame_field::SAMPLE_PERIOD, s.period_us);
            put_u32(&mut h, frame_field::SAMPLE_START_DELAY, s.delay_us);
            put_u32(&mut h, frame_field::SOUND_SPEED, s.sound_speed_mps.to_bits());
            put_u32(&mut h, frame_field::SYSTEM_TYPE, s.system);
            put_u32(&mut h, frame_field::LARGE_LENS, u32::from(s.telephoto));
            put_u32(&mut h, frame_field::REORDERED_SAMPLES, 1);
            out.extend_from_slice(&h);
            for sample in 0..samples {
                out.extend((0..beams).map(|beam| value(frame, sample, beam)));
            }
        }
        out
    }

    fn frame0_field(bytes: &mut [u8], at: usize, value: u32) {
        put_u32(bytes, FILE_HEADER_BYTES + at, value);
    }

    /// Header facts of `sample.aris`, read with a hex dump and checked by hand against the SDK:
    /// - file header: signature `44 44 46 05`, FrameCount 6, NumRawBeams 48, SamplesPerChannel
    ///   2000, serial 1098.
    /// - frame 0 header: PingMode 1 → 48 beams (FrameFuncs.c); SamplesPerBeam 2000; so a frame is
    ///   1024 + 48 · 2000 = 97 024 bytes and (583 168 − 1024) / 97 024 = 6 frames exactly, as the
    ///   file header says. TheSystemType 2 = ARIS 1200, LargeLens 1 (telephoto) → table
    ///   BeamWidths_ARIS_Telephoto_48.h; FrequencyHiLow 1 (HF); ReorderedSamples 1.
    /// - SoundSpeed 1435.9333 m/s (f32), SampleStartDelay 4593 µs, SamplePeriod 14 µs:
    ///   window start 4593e-6 · 1435.9333 / 2 = 3.29762 m; length 2000 · 14e-6 · 1435.9333 / 2 =
    ///   20.10307 m. The header's own WindowStart / WindowLength fields say 3.32992 / 20.30000 m,
    ///   which is the same formula with 1450 m/s, a nominal speed the recorder wrote there.
    /// - FrameTime 1 371 198 079 122 519 µs = 2013-06-14 08:21:19.12 UTC; frames 0–5 carry
    ///   FrameIndex 0–5, all with the same settings.
    #[test]
    fn sample_header_facts() {
        let Some(bytes) = sample() else { return };
        assert_eq!(bytes.len(), 583_168);
        let rec = ArisRecording::parse(&bytes).expect("sample.aris parses");
        assert_eq!(rec.header.version, ARIS_SIGNATURE);
        assert_eq!(rec.header.frame_count_declared, 6);
        assert_eq!(rec.header.beam_count_declared, 48);
        assert_eq!(rec.header.samples_per_beam_declared, 2000);
        assert_eq!(rec.header.serial_number, 1098);
        assert_eq!(rec.frame_count(), 6);
        assert_eq!(rec.frame_bytes(), 97_024);

        let h = rec.frame_header(0).expect("frame 0");
        assert_eq!(h.ping_mode, 1);
        assert_eq!(h.beam_count, 48);
        assert_eq!(h.samples_per_beam, 2000);
        assert_eq!(h.sample_start_delay_us, 4593);
        assert_eq!(h.sample_period_us, 14);
        assert!((h.sound_speed_mps - 1435.9333).abs() < 1e-3, "{}", h.sound_speed_mps);
        assert_eq!(h.system_type, ArisSystemType::Aris1200);
        assert!(h.telephoto);
        assert!(h.frequency_high);
        assert_eq!(h.serial_number, 1098);
        assert_eq!(h.frame_time_us, 1_371_198_079_122_519);
        assert!((h.window_start_m() - 3.29762).abs() < 1e-5, "{}", h.window_start_m());
        assert!((h.window_length_m() - 20.10307).abs() < 1e-5, "{}", h.window_length_m());
        assert!((h.window_start_field_m - 3.32992).abs() < 1e-4);
        assert!((h.window_length_field_m - 20.3).abs() < 1e-4);
        assert_eq!(h.beam_table().expect("table").sdk_file, "BeamWidths_ARIS_Telephoto_48.h");
        for i in 0..6 {
            let hi = rec.frame_header(i).expect("frame header");
            assert_eq!(hi.frame_index, i as u32);
            assert_eq!((hi.ping_mode, hi.samples_per_beam), (1, 2000));
        }
    }

    #[test]
    fn sample_frames_are_flipped_images_with_content() {
        let Some(bytes) = sample() else { return };
        let rec = ArisRecording::parse(&bytes).expect("sample.aris parses");
        let mut means = Vec::new();
        for i in 0..rec.frame_count() {
            let (image, geometry) = rec.frame(i).expect("frame");
            assert_eq!((image.rows, image.cols), (2000, 48));
            assert_eq!(image.data.len(), 2000 * 48);
            assert_eq!((geometry.rows, geometry.beams()), (2000, 48));
            assert!(image.data.iter().all(|v| (0.0..=1.0).contains(v)));
            let n = image.data.len() as f32;
            let mean = image.data.iter().sum::<f32>() / n;
            let var = image.data.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n;
            assert!((0.1..0.9).contains(&mean) && var.sqrt() > 0.05, "frame {i}: {mean} {var}");
            means.push(mean);
            // Pixel (row, col) is file sample `row` of beam 47 − col.
            let data = FILE_HEADER_BYTES + i * rec.frame_bytes() + FRAME_HEADER_BYTES;
            for (row, col) in [(0, 0), (0, 47), (1234, 5), (1999, 40)] {
                let raw = bytes[data + row * 48 + (47 - col)];
                assert_eq!(image.get(row, col), f32::from(raw) / 255.0);
            }
        }
        assert!(means.windows(2).all(|w| w[0] != w[1]), "frames should differ: {means:?}");
        // Echo strength falls with range in this recording: the near tenth is brighter.
        let (image, _) = rec.frame(0).expect("frame 0");
        let band = |r0: usize| image.data[r0 * 48..(r0 + 200) * 48].iter().sum::<f32>();
        assert!(band(0) > 1.5 * band(1800));
    }

    #[test]
    fn sample_beam_azimuths_are_the_telephoto_table_in_column_order() {
        let Some(bytes) = sample() else { return };
        let rec = ArisRecording::parse(&bytes).expect("sample.aris parses");
        let (_, g) = rec.frame(0).expect("frame 0");
        let az = &g.beam_azimuths_rad;
        assert_eq!(az.len(), 48);
        assert!(az.windows(2).all(|w| w[0] < w[1]), "strictly increasing");
        let fov = 7.487f64.to_radians();
        assert!(az.iter().all(|a| a.abs() < fov), "inside the telephoto fan ±7.487°");
        assert!((az[0] + 7.339f64.to_radians()).abs() < 1e-9);
        assert!((az[47] - 7.339f64.to_radians()).abs() < 1e-9);
        // Not uniform: the centre spacing (0.320°) is wider than at the edges (0.296°).
        let step = |j: usize| (az[j + 1] - az[j]).to_degrees();
        assert!((step(23) - 0.320).abs() < 1e-6 && (step(0) - 0.296).abs() < 1e-6);
        assert!((g.elevation_fov_rad - 3f64.to_radians()).abs() < 1e-12);
        assert!((g.range_min_m - 3.29762).abs() < 1e-5);
        assert!((g.range_max_m - (3.29762 + 20.10307)).abs() < 1e-4);
    }

    #[test]
    fn sample_cut_mid_frame_is_refused() {
        let Some(bytes) = sample() else { return };
        let cut = &bytes[..bytes.len() - 1000];
        let err = ArisRecording::parse(cut).expect_err("truncated");
        assert!(
            matches!(
                err,
                ArisError::PartialFrame { whole: 5, frame_bytes: 97_024, partial: 96_024, .. }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("truncated?"), "{err}");

        let err = ArisRecording::parse(&bytes[..5000]).expect_err("no whole frame");
        assert_eq!(
            err.to_string(),
            "file is 5000 bytes but the header declares frames of 97024 bytes: truncated?"
        );
    }

    #[test]
    fn sample_cut_in_the_file_header_is_refused() {
        let Some(bytes) = sample() else { return };
        for len in [0, 3, 500, 1023] {
            let err = ArisRecording::parse(&bytes[..len]).expect_err("cut in the file header");
            assert!(
                matches!(err, ArisError::TooShort { need: FILE_HEADER_BYTES, .. }),
                "{len}: {err}"
            );
        }
        let err = ArisRecording::parse(&bytes[..1500]).expect_err("cut in frame 0's header");
        assert!(matches!(err, ArisError::TooShort { need: 2048, .. }), "{err}");
        assert_eq!(
            err.to_string(),
            "file is 1500 bytes, shorter than the 2048 bytes of the file header and the first \
             frame header: truncated?"
        );
    }

    #[test]
    fn sample_with_a_bad_signature_is_refused() {
        let Some(mut bytes) = sample() else { return };
        bytes[0] = b'X';
        let err = ArisRecording::parse(&bytes).expect_err("bad signature");
        assert!(matches!(err, ArisError::BadSignature { .. }), "{err}");
        assert!(err.to_string().starts_with("not an ARIS file"), "{err}");
        bytes[0] = b'D';
        bytes[3] = 4;
        let err = ArisRecording::parse(&bytes).expect_err("DIDSON");
        assert!(matches!(err, ArisError::Didson { version: 4 }), "{err}");
    }

    #[test]
    fn sample_with_absurd_header_values_is_refused() {
        let Some(bytes) = sample() else { return };
        let corrupt = |at: usize, value: u32| {
            let mut b = bytes.clone();
            frame0_field(&mut b, at, value);
            ArisRecording::parse(&b).expect_err("corrupted")
        };
        let err = corrupt(frame_field::SAMPLES_PER_BEAM, u32::MAX);
        assert!(
            matches!(err, ArisError::AbsurdHeaderValue { frame: 0, field: "SamplesPerBeam", .. }),
            "{err}"
        );
        assert!(err.to_string().contains("4294967295"), "{err}");
        let err = corrupt(frame_field::SAMPLES_PER_BEAM, 0);
        assert!(matches!(err, ArisError::AbsurdHeaderValue { .. }), "{err}");
        // Plausible but wrong: the frame size no longer divides the file.
        let err = corrupt(frame_field::SAMPLES_PER_BEAM, 2001);
        assert!(matches!(err, ArisError::PartialFrame { .. }), "{err}");
        let err = corrupt(frame_field::PING_MODE, 99);
        assert_eq!(err.to_string(), "frame 0: unknown ping mode 99 (ARIS ping modes are 1 to 12)");
        let err = corrupt(frame_field::SOUND_SPEED, f32::NAN.to_bits());
        assert!(matches!(err, ArisError::AbsurdHeaderValue { field: "SoundSpeed", .. }), "{err}");
        let err = corrupt(frame_field::SAMPLE_PERIOD, 0);
        assert!(matches!(err, ArisError::AbsurdHeaderValue { field: "SamplePeriod", .. }));
        let err = corrupt(frame_field::SYSTEM_TYPE, 7);
        assert!(matches!(err, ArisError::UnknownSystemType { code: 7, .. }), "{err}");

        // A later frame header that disagrees with frame 0.
        let mut b = bytes.clone();
        let frame3 = FILE_HEADER_BYTES + 3 * 97_024;
        put_u32(&mut b, frame3 + frame_field::SAMPLES_PER_BEAM, 1999);
        let err = ArisRecording::parse(&b).expect_err("inconsistent");
        assert!(
            matches!(err, ArisError::InconsistentFrame { frame: 3, samples: 1999, .. }),
            "{err}"
        );
        put_u32(&mut b, frame3 + frame_field::VERSION, 0xdead_beef);
        let err = ArisRecording::parse(&b).expect_err("bad frame signature");
        assert!(matches!(err, ArisError::BadFrameSignature { frame: 3, .. }), "{err}");
    }

    #[test]
    fn frame_index_out_of_range_is_an_error() {
        let bytes = synth(&Synth { frames: 3, ..Synth::default() }, |_, _, _| 0);
        let rec = ArisRecording::parse(&bytes).expect("parses");
        assert_eq!(rec.frame_count(), 3);
        let err = rec.frame(7).expect_err("out of range");
        assert_eq!(err.to_string(), "frame index 7 out of range: the file holds 3 frames");
        assert!(rec.frame_header(3).is_err());
        assert!(rec.frame(2).is_ok());
    }

    #[test]
    fn file_beam_zero_is_the_right_most_column() {
        for ping_mode in [1, 3, 6, 9] {
            let s =
                Synth { ping_mode, system: if ping_mode < 6 { 0 } else { 1 }, ..Synth::default() };
            let bytes = synth(&s, |frame, sample, beam| match (frame, sample, beam) {
                (1, 5, 0) => 255,
                (1, 7, 2) => 51,
                _ => 0,
            });
            let rec = ArisRecording::parse(&bytes).expect("parses");
            let (image, geometry) = rec.frame(1).expect("frame 1");
            let n = image.cols;
            assert_eq!((image.rows, n), (20, beams_of_ping_mode(ping_mode).unwrap_or(0)));
            assert_eq!(image.get(5, n - 1), 1.0, "file beam 0 → right-most column");
            assert_eq!(image.get(7, n - 3), 0.2);
            assert_eq!(image.data.iter().filter(|&&v| v > 0.0).count(), 2);
            // The right-most column has the most positive azimuth (+x is right).
            assert!(geometry.beam_azimuths_rad[n - 1] > 0.0 && geometry.beam_azimuths_rad[0] < 0.0);
            let (frame0, _) = rec.frame(0).expect("frame 0");
            assert!(frame0.data.iter().all(|&v| v == 0.0));
        }
    }

    #[test]
    fn range_window_follows_the_sdk_formulas() {
        let s = Synth { delay_us: 4_000, period_us: 8, samples: 500, ..Synth::default() };
        let bytes = synth(&s, |_, _, _| 0);
        let rec = ArisRecording::parse(&bytes).expect("parses");
        let h = rec.frame_header(0).expect("header");
        // 4000 µs · 1500 m/s / 2 = 3 m; 500 · 8 µs · 1500 m/s / 2 = 3 m.
        assert!((h.window_start_m() - 3.0).abs() < 1e-12);
        assert!((h.window_length_m() - 3.0).abs() < 1e-12);
        assert!((h.sample_length_m() - 0.006).abs() < 1e-12);
        let (_, g) = rec.frame(0).expect("frame");
        assert!((g.range_min_m - 3.0).abs() < 1e-12 && (g.range_max_m - 6.0).abs() < 1e-12);
        assert!((g.range_of_row(0.0) - 3.003).abs() < 1e-12);
        assert!((g.elevation_fov_rad - 14f64.to_radians()).abs() < 1e-12);
        assert_eq!(h.beam_table().expect("table").sdk_file, "BeamWidths_ARIS3000_128.h");
    }

    #[test]
    fn unsupported_or_raw_recordings_are_refused() {
        let tele3000 = synth(&Synth { telephoto: true, ..Synth::default() }, |_, _, _| 0);
        let err = ArisRecording::parse(&tele3000).expect_err("no table");
        assert_eq!(
            err.to_string(),
            "no beam-angle table in the ARIS SDK for an ARIS 3000 with 128 beams and a telephoto \
             lens"
        );
        let mut raw = synth(&Synth::default(), |_, _, _| 0);
        frame0_field(&mut raw, frame_field::REORDERED_SAMPLES, 0);
        let err = ArisRecording::parse(&raw).expect_err("raw order");
        assert!(matches!(err, ArisError::RawSampleOrder { frame: 0 }), "{err}");
    }

    #[test]
    fn sniffing() {
        assert!(looks_like_aris(&synth(&Synth::default(), |_, _, _| 0)));
        assert!(!looks_like_aris(b""));
        assert!(!looks_like_aris(b"DDF\x04rest"));
        assert!(!looks_like_aris(b"RIFF\0\0\0\0WAVE"));
        if let Some(bytes) = sample() {
            assert!(looks_like_aris(&bytes[..16]));
        }
    }

    /// Every prefix and single-byte corruption of the headers parses or errs; none panics, and a
    /// recording that parses decodes every frame.
    #[test]
    fn damaged_files_never_panic() {
        let s = Synth { ping_mode: 1, system: 2, samples: 3, frames: 2, ..Synth::default() };
        let good = synth(&s, |f, s, b| (f * 31 + s * 7 + b) as u8);
        let frame_bytes = FRAME_HEADER_BYTES + 48 * 3;
        for len in 0..=good.len() {
            // A cut between frames leaves a shorter valid recording; any other cut is refused.
            let whole_frames =
                len > FILE_HEADER_BYTES && (len - FILE_HEADER_BYTES).is_multiple_of(frame_bytes);
            match ArisRecording::parse(&good[..len]) {
                Ok(rec) => {
                    assert!(whole_frames, "{len}");
                    assert!((0..rec.frame_count()).all(|i| rec.frame(i).is_ok()));
                }
                Err(_) => assert!(!whole_frames, "{len}"),
            }
        }
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        for _ in 0..4000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let mut bad = good.clone();
            let at = (state % (FILE_HEADER_BYTES + FRAME_HEADER_BYTES) as u64) as usize;
            bad[at] = (state >> 32) as u8;
            if let Ok(rec) = ArisRecording::parse(&bad) {
                assert!((0..rec.frame_count()).all(|i| rec.frame(i).is_ok()), "byte {at}");
            }
        }
    }
}
