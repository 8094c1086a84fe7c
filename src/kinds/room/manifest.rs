//! The `room` manifest (SPEC §3 "Room job") and its checks against the uploaded parts: images
//! by their headers, impulse responses by their WAV headers, all before the job is queued.

use serde::Deserialize;

use crate::core::formats::image_header::{ImageHeader, ImageKind};
use crate::core::formats::wav;
use crate::core::geometry::{centroid, distance};
use crate::jobs::pipeline::{Upload, UploadedPart};
use crate::kinds::validate::{Errors, check_number, parse_typed, read_image_header, read_wav_info};
use crate::problem::Problem;
use crate::spec::{RotationSpec, Truth, to_pose};

/// Parts a room job may carry.
pub const ROOM_PARTS: [&str; 5] = ["top", "bottom", "rir", "recording", "sweep"];

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomManifest {
    pub kind: String,
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub vision: Option<VisionSpec>,
    #[serde(default)]
    pub audio: Option<AudioSpec>,
    #[serde(default)]
    pub truth: Option<Truth>,
    #[serde(default)]
    pub options: RoomOptions,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionSpec {
    pub baseline_m: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AudioSpec {
    pub array: ArraySpec,
    #[serde(default)]
    pub array_position_m: Option<[f64; 3]>,
    #[serde(default)]
    pub array_pixel: Option<[f64; 2]>,
    #[serde(default)]
    pub array_rotation: Option<RotationSpec>,
    #[serde(default)]
    pub array_height_m: Option<f64>,
    #[serde(default)]
    pub source_position_m: Option<[f64; 3]>,
    #[serde(default)]
    pub source_pixel: Option<[f64; 2]>,
    #[serde(default)]
    pub speed_of_sound_mps: Option<f64>,
    #[serde(default)]
    pub temperature_c: Option<f64>,
    #[serde(default)]
    pub time_zero: TimeZero,
    /// Start and end frequency of the exponential sweep of a `recording` + `sweep` upload, Hz:
    /// the RIRs are then computed with Farina's inverse filter; without it, by regularised
    /// spectral division (any excitation).
    #[serde(default)]
    pub sweep_band_hz: Option<[f64; 2]>,
}

impl AudioSpec {
    /// Speed of sound from the manifest: given, from temperature (c = 331.3·√(1 + T/273.15)),
    /// or 343 m/s.
    pub fn speed_of_sound_mps(&self) -> f64 {
        match (self.speed_of_sound_mps, self.temperature_c) {
            (Some(c), _) => c,
            (None, Some(t)) => 331.3 * (1.0 + t / 273.15).sqrt(),
            (None, None) => 343.0,
        }
    }
}

/// A named array or explicit positions, in the array's own frame (about its centre) or in the
/// room frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArraySpec {
    #[serde(default)]
    pub preset: Option<ArrayPreset>,
    #[serde(default)]
    pub positions_m: Option<Vec<[f64; 3]>>,
    /// The frame of `positions_m` (default `array`).
    #[serde(default)]
    pub frame: ArrayFrame,
}

/// The frame of `array.positions_m`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArrayFrame {
    /// The array's own frame, about its centre (placed by `array_position_m`, turned by
    /// `array_rotation`).
    #[default]
    Array,
    /// The room frame of the job, like `source_position_m` (an audio-only job's result is then
    /// in that frame; a vision job's room frame has the top camera at its origin).
    Room,
}

/// How the audio half finds image sources, chosen from the microphones' layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AudioMethod {
    /// A compact array (every microphone within [`COMPACT_APERTURE_M`] of every other): the
    /// super-directive beamformer's direction–time map (the audio-visual paper §3.3–3.4).
    Beamformer,
    /// Microphones spread over the room: each one's echoes, labelled by multilateration
    /// ([`crate::core::audio::labelling`], after Dokmanić et al. 2013).
    EchoLabelling,
}

impl AudioMethod {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Beamformer => "beamformer",
            Self::EchoLabelling => "echo_labelling",
        }
    }
}

/// The widest array the beamformer is used for, metres: beyond it the microphones no longer
/// see one wavefront from one direction.
pub const COMPACT_APERTURE_M: f64 = 0.5;

/// Microphones closer than this are one point, metres.
pub const COINCIDENT_M: f64 = 1e-3;

/// The labelling method needs microphones at this many places
/// ([`crate::core::audio::labelling::stations`]).
pub const MIN_STATIONS: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum ArrayPreset {
    /// 24 mics at r = 0.085 m and 24 at r = 0.106 m rotated by π/24, z = 0 (the paper's array).
    #[serde(rename = "dual-circle-48")]
    DualCircle48,
}

impl ArraySpec {
    /// Mic positions in the array frame, channel order.
    pub fn positions_m(&self) -> Vec<[f64; 3]> {
        match (&self.preset, &self.positions_m) {
            (Some(ArrayPreset::DualCircle48), _) => {
                let ring = |radius: f64, offset: f64| {
                    (0..24).map(move |k| {
                        let a = 2.0 * std::f64::consts::PI * f64::from(k) / 24.0 + offset;
                        [radius * a.cos(), radius * a.sin(), 0.0]
                    })
                };
                ring(0.085, 0.0).chain(ring(0.106, std::f64::consts::PI / 24.0)).collect()
            }
            (None, Some(p)) => p.clone(),
            (None, None) => Vec::new(),
        }
    }

    /// The positions' centroid in the room frame when they are given in it.
    pub fn room_centre_m(&self) -> Option<[f64; 3]> {
        (self.frame == ArrayFrame::Room).then(|| centroid(&self.positions_m()))
    }

    /// The positions about their centroid when given in the room frame, else as given.
    pub fn about_centre_m(&self) -> Vec<[f64; 3]> {
        let p = self.positions_m();
        match self.room_centre_m() {
            Some(c) => p.iter().map(|q| [q[0] - c[0], q[1] - c[1], q[2] - c[2]]).collect(),
            None => p,
        }
    }

    /// The method the layout calls for ([`AudioMethod`]).
    pub fn method(&self) -> AudioMethod {
        let p = self.positions_m();
        let aperture =
            p.iter().flat_map(|a| p.iter().map(move |b| distance(*a, *b))).fold(0.0, f64::max);
        if aperture <= COMPACT_APERTURE_M {
            AudioMethod::Beamformer
        } else {
            AudioMethod::EchoLabelling
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeZero {
    Emission,
    #[default]
    DirectPath,
}

/// Tunables of a room job (any other field is refused by name).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomOptions {
    /// Audio: how much of the response after the direct sound is analysed, milliseconds. By
    /// default the window follows the response (from 25 ms to 80 ms after the direct sound, as
    /// long as its echoes last, `AnalysisWindow::FollowResponse`); a value here fixes it.
    #[serde(default)]
    pub audio_window_ms: Option<f64>,
    /// Audio: normalised amplitude below which a reflection is dropped (default 0.5).
    #[serde(default)]
    pub min_amplitude: Option<f64>,
}

/// The shortest default window after the direct sound: a response must hold at least this
/// much ([`RoomOptions::audio_window_ms`]).
pub const DEFAULT_AUDIO_WINDOW_MS: f64 = 25.0;

impl RoomOptions {
    /// The analysed span after the direct sound a response must hold, seconds.
    pub fn audio_window_s(&self) -> f64 {
        self.audio_window_ms.unwrap_or(DEFAULT_AUDIO_WINDOW_MS) * 1e-3
    }

    fn check(&self, errors: &mut Errors) {
        if let Some(ms) = self.audio_window_ms {
            check_number(
                errors,
                "/options/audio_window_ms",
                ms,
                |ms| (5.0..=500.0).contains(&ms),
                "milliseconds between 5 and 500",
            );
        }
        if let Some(a) = self.min_amplitude {
            check_number(errors, "/options/min_amplitude", a, |a| a > 0.0 && a <= 1.0, "in (0, 1]");
        }
    }
}

/// Parse and check a room upload.
///
/// # Errors
/// A 422 problem naming every part or JSON pointer at fault.
pub fn validate(upload: &Upload<'_>) -> Result<RoomManifest, Problem> {
    let manifest: RoomManifest = parse_typed(upload.manifest)?;
    let mut errors = Errors::default();
    for part in upload.parts {
        if !ROOM_PARTS.contains(&part.part.as_str()) {
            errors.add(
                part.part.clone(),
                format!("room jobs take the parts {}; this one is not used", ROOM_PARTS.join(", ")),
            );
        }
    }
    if manifest.vision.is_none() && manifest.audio.is_none() {
        errors.add("/", "a room job needs a vision block, an audio block, or both");
    }
    manifest.options.check(&mut errors);
    match &manifest.vision {
        Some(vision) => check_vision(upload, vision, &mut errors),
        None => {
            for name in ["top", "bottom"] {
                if upload.parts_named(name).next().is_some() {
                    errors.add(name, "an image was uploaded but the manifest has no /vision block");
                }
            }
        }
    }
    match &manifest.audio {
        Some(audio) => {
            check_audio(upload, audio, &manifest.options, manifest.vision.is_some(), &mut errors)
        }
        None => {
            for name in ["rir", "recording", "sweep"] {
                if upload.parts_named(name).next().is_some() {
                    errors.add(name, "audio was uploaded but the manifest has no /audio block");
                }
            }
        }
    }
    errors.finish()?;
    Ok(manifest)
}

fn single<'u>(upload: &'u Upload<'_>, name: &str, errors: &mut Errors) -> Option<&'u UploadedPart> {
    let parts: Vec<_> = upload.parts_named(name).collect();
    match parts.as_slice() {
        [one] => Some(one),
        [] => {
            errors.add(name, format!("the {name} image is missing"));
            None
        }
        _ => {
            errors.add(name, format!("exactly one {name} part is expected, got {}", parts.len()));
            None
        }
    }
}

fn check_vision(upload: &Upload<'_>, vision: &VisionSpec, errors: &mut Errors) {
    check_number(
        errors,
        "/vision/baseline_m",
        vision.baseline_m,
        |b| b > 0.0 && b < 10.0,
        "metres, > 0 and < 10",
    );
    let mut headers: Vec<(String, ImageHeader)> = Vec::new();
    for name in ["top", "bottom"] {
        let Some(part) = single(upload, name, errors) else { continue };
        match read_image_header(part, upload.limits.max_image_pixels) {
            Ok(h) if h.kind == ImageKind::Tiff => {
                errors.add(name, "stereo images must be PNG or JPEG, not TIFF");
            }
            Ok(h) => headers.push((name.to_owned(), h)),
            Err(e) => errors.add(name, e),
        }
    }
    for (name, h) in &headers {
        if h.width != 2 * h.height {
            errors.add(
                name.clone(),
                format!(
                    "an equirectangular image must be 2:1; this one is {}×{}",
                    h.width, h.height
                ),
            );
        }
    }
    if let [(_, top), (_, bottom)] = headers.as_slice()
        && (top.width, top.height) != (bottom.width, bottom.height)
    {
        errors.add(
            "bottom",
            format!(
                "top is {}×{} but bottom is {}×{}; the pair must have the same size",
                top.width, top.height, bottom.width, bottom.height
            ),
        );
    }
}

fn check_audio(
    upload: &Upload<'_>,
    audio: &AudioSpec,
    options: &RoomOptions,
    has_vision: bool,
    errors: &mut Errors,
) {
    let limits = upload.limits;
    let mics = match (&audio.array.preset, &audio.array.positions_m) {
        (Some(_), None) => audio.array.positions_m().len(),
        (None, Some(p)) => {
            if p.len() < 2 {
                errors.add("/audio/array/positions_m", "an array needs at least 2 microphones");
            }
            if let Some(i) = p.iter().position(|q| q.iter().any(|v| !v.is_finite())) {
                errors.add(
                    format!("/audio/array/positions_m/{i}"),
                    "coordinates must be finite numbers",
                );
            }
            p.len()
        }
        _ => {
            errors.add("/audio/array", "give exactly one of preset or positions_m");
            0
        }
    };
    if mics > limits.max_channels as usize {
        errors.add(
            "/audio/array",
            format!("{mics} microphones is over the limit of {}", limits.max_channels),
        );
    }
    for (field, position, pixel) in [
        ("array", audio.array_position_m, audio.array_pixel),
        ("source", audio.source_position_m, audio.source_pixel),
    ] {
        if position.is_some() && pixel.is_some() {
            errors.add(
                format!("/audio/{field}_pixel"),
                format!("give {field}_position_m or {field}_pixel, not both"),
            );
        }
        if let Some(p) = position.filter(|p| p.iter().any(|v| !v.is_finite())) {
            errors.add(
                format!("/audio/{field}_position_m"),
                format!("{p:?} has a non-finite coordinate"),
            );
        }
        if pixel.is_some() && !has_vision {
            errors.add(
                format!("/audio/{field}_pixel"),
                "a pixel position needs the vision block and images",
            );
        }
    }
    if audio.source_position_m.is_none() && audio.source_pixel.is_none() {
        errors.add(
            "/audio/source_position_m",
            "the loudspeaker position is required (or source_pixel)",
        );
    }
    check_positions(audio, errors);
    check_layout(audio, errors);
    if let Some(rotation) = &audio.array_rotation {
        match to_pose([0.0; 3], rotation, "/audio/array") {
            Err(e) => errors.push(e),
            Ok(pose) => {
                let z = pose.world_from_sensor.rotation * nalgebra::Vector3::z();
                let mics = audio.array.positions_m();
                let planar =
                    mics.iter().all(|m| mics.first().is_some_and(|a| (m[2] - a[2]).abs() < 1e-9));
                if planar && (z - nalgebra::Vector3::z()).norm() > 1e-6 {
                    errors.add(
                        "/audio/array_rotation",
                        "a planar array cannot tell up from down about its own plane, so it may \
                         only be turned about its normal (yaw); mount it level",
                    );
                }
            }
        }
    }
    if let Some(c) = audio.speed_of_sound_mps {
        check_number(
            errors,
            "/audio/speed_of_sound_mps",
            c,
            |c| (250.0..=450.0).contains(&c),
            "m/s between 250 and 450 in air",
        );
    }
    if let Some(t) = audio.temperature_c {
        check_number(
            errors,
            "/audio/temperature_c",
            t,
            |t| (-50.0..=70.0).contains(&t),
            "°C between -50 and 70",
        );
        if audio.speed_of_sound_mps.is_some() {
            errors
                .add("/audio/temperature_c", "give speed_of_sound_mps or temperature_c, not both");
        }
    }
    if let Some(h) = audio.array_height_m {
        check_number(
            errors,
            "/audio/array_height_m",
            h,
            |h| h > 0.0 && h < 100.0,
            "metres above the floor, > 0",
        );
    }
    let rirs: Vec<_> = upload.parts_named("rir").collect();
    let recordings: Vec<_> = upload.parts_named("recording").collect();
    let sweeps: Vec<_> = upload.parts_named("sweep").collect();
    match (rirs.is_empty(), recordings.is_empty() && sweeps.is_empty()) {
        (false, false) => {
            errors.add("recording", "give rir parts or a recording and a sweep, not both")
        }
        (true, true) => {
            errors.add("rir", "the impulse responses are missing (part rir, or recording + sweep)")
        }
        (false, true) => {
            if audio.sweep_band_hz.is_some() {
                errors.add(
                    "/audio/sweep_band_hz",
                    "describes the sweep of a recording + sweep upload; these are impulse responses",
                );
            }
            let before = errors.0.len();
            check_wavs(&rirs, "rir", mics, limits, errors);
            if errors.0.len() == before {
                check_responses(&rirs, audio, options, errors);
            }
        }
        (true, false) => {
            match (recordings.as_slice(), sweeps.as_slice()) {
                ([_, ..], [sweep]) => {
                    check_wavs(&recordings, "recording", mics, limits, errors);
                    check_wavs(&[sweep], "sweep", 1, limits, errors);
                }
                (_, []) => {
                    errors.add("sweep", "a recording needs the excitation sweep (part sweep)")
                }
                ([], _) => errors.add("recording", "a sweep needs the recording (part recording)"),
                (_, _) => errors.add("sweep", "exactly one sweep part is expected"),
            }
            if let (Ok(r), Some(Ok(s))) = (
                recordings.first().map(|p| read_wav_info(p)).unwrap_or(Err(String::new())),
                sweeps.first().map(|p| read_wav_info(p)),
            ) {
                if let Some([f1, f2]) = audio.sweep_band_hz
                    && !(f1.is_finite()
                        && f2.is_finite()
                        && f1 > 0.0
                        && f1 < f2
                        && f2 <= 0.5 * f64::from(s.sample_rate_hz))
                {
                    errors.add(
                        "/audio/sweep_band_hz",
                        format!(
                            "[{f1}, {f2}] Hz: need 0 < start < end ≤ {} Hz (the sweep's Nyquist \
                             frequency)",
                            0.5 * f64::from(s.sample_rate_hz)
                        ),
                    );
                }
                if r.sample_rate_hz != s.sample_rate_hz {
                    errors.add(
                        "sweep",
                        format!(
                            "the sweep is at {} Hz but the recording at {} Hz",
                            s.sample_rate_hz, r.sample_rate_hz
                        ),
                    );
                } else if s.frames >= r.frames {
                    errors.add(
                        "sweep",
                        format!(
                            "the sweep ({:.3} s) is not shorter than the recording ({:.3} s): the \
                             recording must hold the whole sweep and the room's response after it",
                            s.duration_s(),
                            r.duration_s()
                        ),
                    );
                }
            }
            if errors.0.is_empty() {
                check_finite(&recordings, errors);
                check_finite(&sweeps, errors);
            }
        }
    }
}

/// The largest coordinate, in metres from the array centre, of any room this service expects.
pub const PLAUSIBLE_ROOM_M: f64 = 100.0;

/// The loudspeaker must stand clear of the array and both inside a plausible room.
fn check_positions(audio: &AudioSpec, errors: &mut Errors) {
    for (field, p) in [("array", audio.array_position_m), ("source", audio.source_position_m)] {
        if let Some(p) = p.filter(|p| p.iter().all(|v| v.is_finite()))
            && p.iter().any(|v| v.abs() > PLAUSIBLE_ROOM_M)
        {
            errors.add(
                format!("/audio/{field}_position_m"),
                format!("{p:?} lies more than {PLAUSIBLE_ROOM_M} m from the origin"),
            );
        }
    }
    if let Some(distance) = source_distance_m(audio)
        && distance < MIN_SOURCE_DISTANCE_M
        && audio.array.method() == AudioMethod::Beamformer
    {
        errors.add(
            "/audio/source_position_m",
            format!(
                "the loudspeaker is {distance:.3} m from the array centre; it must be at least \
                 {MIN_SOURCE_DISTANCE_M} m away (positions are relative to the array centre in \
                 an audio-only job)"
            ),
        );
    }
}

/// The microphones' layout against the method it calls for, and positions in the room frame
/// against the fields that would place them twice.
fn check_layout(audio: &AudioSpec, errors: &mut Errors) {
    let array = &audio.array;
    let field = "/audio/array/positions_m";
    let Some(given) = &array.positions_m else {
        if array.frame == ArrayFrame::Room {
            errors.add("/audio/array/frame", "a preset is about the array centre; give positions_m in the room frame, or frame \"array\"");
        }
        return;
    };
    if given.iter().flatten().any(|v| !v.is_finite()) {
        return;
    }
    for j in 1..given.len() {
        if let Some(i) = (0..j).find(|&i| distance(given[i], given[j]) < COINCIDENT_M) {
            errors.add(
                format!("{field}/{j}"),
                format!("coincides with microphone {i}: two microphones cannot share one point"),
            );
        }
    }
    if array.frame == ArrayFrame::Room {
        for (name, given) in [
            ("array_position_m", audio.array_position_m.is_some()),
            ("array_pixel", audio.array_pixel.is_some()),
            ("array_rotation", audio.array_rotation.is_some()),
        ] {
            if given {
                errors.add(
                    format!("/audio/{name}"),
                    "the microphones' positions are in the room frame already (array.frame \"room\"); leave this out",
                );
            }
        }
        if let Some(i) = given.iter().position(|p| p.iter().any(|v| v.abs() > PLAUSIBLE_ROOM_M)) {
            errors.add(
                format!("{field}/{i}"),
                format!("{:?} lies more than {PLAUSIBLE_ROOM_M} m from the origin", given[i]),
            );
        }
    }
    if array.method() != AudioMethod::EchoLabelling {
        return;
    }
    let radius = crate::core::audio::labelling::LabellingParams::default().station_radius_m;
    let station = crate::core::audio::labelling::stations(given, radius);
    let places = station.iter().copied().max().map_or(0, |s| s + 1);
    if places < MIN_STATIONS {
        errors.add(
            field,
            format!(
                "microphones spread over more than {COMPACT_APERTURE_M} m are located by echo \
                 labelling, which needs them at {MIN_STATIONS} or more places at least {radius} m \
                 apart; these are at {places}"
            ),
        );
    }
    // The loudspeaker among the microphones, in one frame (the room's axes).
    let Some(source) = audio.source_position_m.filter(|p| p.iter().all(|v| v.is_finite())) else {
        return;
    };
    let offset = match array.frame {
        ArrayFrame::Room => [0.0; 3],
        ArrayFrame::Array => audio.array_position_m.unwrap_or([0.0; 3]),
    };
    let rotation = audio
        .array_rotation
        .as_ref()
        .and_then(|r| to_pose([0.0; 3], r, "/audio/array").ok())
        .map(|p| p.world_from_sensor.rotation);
    let mics: Vec<[f64; 3]> = given
        .iter()
        .map(|m| {
            let q = match (array.frame, rotation) {
                (ArrayFrame::Array, Some(r)) => r * nalgebra::Vector3::from(*m),
                _ => nalgebra::Vector3::from(*m),
            };
            [q.x + offset[0], q.y + offset[1], q.z + offset[2]]
        })
        .collect();
    if let Some((k, d)) = mics
        .iter()
        .map(|m| distance(*m, source))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .filter(|(_, d)| *d < MIN_SOURCE_DISTANCE_M)
    {
        errors.add(
            "/audio/source_position_m",
            format!(
                "the loudspeaker is {d:.3} m from microphone {k}; it must be at least \
                 {MIN_SOURCE_DISTANCE_M} m from every microphone"
            ),
        );
    }
    let centre = centroid(&mics);
    let apart = distance(centre, source);
    if apart > MAX_SOURCE_DISTANCE_M {
        errors.add(
            "/audio/source_position_m",
            format!(
                "the loudspeaker is {apart:.1} m from the microphones' centroid: no room this \
                 service expects holds both (at most {MAX_SOURCE_DISTANCE_M} m); are the \
                 positions in one frame?"
            ),
        );
    }
}

/// The farthest the loudspeaker may be from the microphones' centroid, metres.
pub const MAX_SOURCE_DISTANCE_M: f64 = 50.0;

/// The nearest the loudspeaker may be to the array centre.
pub const MIN_SOURCE_DISTANCE_M: f64 = 0.3;

/// Loudspeaker–array distance from the manifest, when both positions are known numbers.
fn source_distance_m(audio: &AudioSpec) -> Option<f64> {
    let source = audio.source_position_m?;
    let array = audio.array.room_centre_m().or(audio.array_position_m).unwrap_or([0.0; 3]);
    let d = (0..3).map(|i| (source[i] - array[i]).powi(2)).sum::<f64>().sqrt();
    d.is_finite().then_some(d)
}

/// Impulse responses must cover the direct sound plus the analysis window after it, and float
/// files must hold finite samples.
fn check_responses(
    parts: &[&UploadedPart],
    audio: &AudioSpec,
    options: &RoomOptions,
    errors: &mut Errors,
) {
    let after_s = options.audio_window_s();
    let direct_s = source_distance_m(audio).unwrap_or(0.0) / audio.speed_of_sound_mps();
    let needed_s = direct_s + after_s;
    let repeated = parts.len() > 1;
    for part in parts {
        let Ok(info) = read_wav_info(part) else { continue };
        if info.duration_s() < needed_s {
            errors.add(
                part.label(repeated),
                format!(
                    "{:.4} s of response is shorter than the analysis needs: the direct sound at \
                     {:.4} s plus {:.3} s after it",
                    info.duration_s(),
                    direct_s,
                    after_s
                ),
            );
        }
    }
    check_finite(parts, errors);
}

/// Float WAVs can carry NaN or infinite samples, which would poison every spectrum: refuse
/// them, naming the first bad sample. (Integer PCM is finite by construction.)
fn check_finite(parts: &[&UploadedPart], errors: &mut Errors) {
    let repeated = parts.len() > 1;
    for part in parts {
        let Ok(info) = read_wav_info(part) else { continue };
        if !matches!(info.format, wav::SampleFormat::F32 | wav::SampleFormat::F64) {
            continue;
        }
        let decoded = std::fs::read(&part.path)
            .map_err(|e| e.to_string())
            .and_then(|bytes| wav::decode(&bytes).map_err(|e| e.to_string()));
        match decoded {
            Err(e) => errors.add(part.label(repeated), e),
            Ok(wav) => {
                let bad = wav.channels.iter().enumerate().find_map(|(c, samples)| {
                    samples.iter().position(|v| !v.is_finite()).map(|i| (c, i, samples[i]))
                });
                if let Some((channel, frame, value)) = bad {
                    errors.add(
                        part.label(repeated),
                        format!(
                            "sample {frame} of channel {channel} is {value}; samples must be \
                             finite numbers"
                        ),
                    );
                }
            }
        }
    }
}

/// One multichannel file with `mics` channels, or `mics` mono files, all at one sample rate.
fn check_wavs(
    parts: &[&UploadedPart],
    name: &str,
    mics: usize,
    limits: &crate::config::Limits,
    errors: &mut Errors,
) {
    let repeated = parts.len() > 1;
    let errors_before = errors.0.len();
    let mut rate: Option<(String, u32)> = None;
    let mut total_channels = 0usize;
    for part in parts {
        let label = part.label(repeated);
        let info = match read_wav_info(part) {
            Ok(info) => info,
            Err(e) => {
                errors.add(label, e);
                continue;
            }
        };
        total_channels += usize::from(info.channels);
        if u32::from(info.channels) > limits.max_channels {
            errors.add(
                &label,
                format!("{} channels is over the limit of {}", info.channels, limits.max_channels),
            );
        }
        if repeated && info.channels != 1 {
            errors.add(
                &label,
                format!(
                    "with one file per microphone each must be mono; this one has {} channels",
                    info.channels
                ),
            );
        }
        if info.frames == 0 {
            errors.add(&label, "the file holds no samples");
        }
        if info.duration_s() > limits.max_rir_seconds {
            errors.add(
                &label,
                format!(
                    "{:.1} s is longer than the limit of {} s",
                    info.duration_s(),
                    limits.max_rir_seconds
                ),
            );
        }
        if info.sample_rate_hz < 16_000 {
            errors.add(
                &label,
                format!(
                    "a sample rate of {} Hz is too low for reflection analysis (need ≥ 16 kHz)",
                    info.sample_rate_hz
                ),
            );
        }
        match &rate {
            None => rate = Some((label.clone(), info.sample_rate_hz)),
            Some((first, r)) if *r != info.sample_rate_hz => {
                errors.add(
                    &label,
                    format!("{} Hz differs from {first} at {r} Hz", info.sample_rate_hz),
                );
            }
            Some(_) => {}
        }
    }
    if mics > 0 && total_channels > 0 && total_channels != mics && errors.0.len() == errors_before {
        let detail = if repeated {
            format!("{} mono files for an array of {mics} microphones", parts.len())
        } else {
            format!("{total_channels} channels for an array of {mics} microphones")
        };
        errors.add(name, format!("channel count does not match the array: {detail}"));
    }
}
