//! The audio half of a room job (the audio-visual paper §3.3–3.4): microphone-array impulse
//! responses → acoustic reflectors and the audio room.
//!
//! Stages: `read_audio` (one multichannel WAV, or one mono WAV per mic in mic order), or
//! `deconvolve` (a `recording` per mic plus the `sweep`, by regularised spectral division),
//! `preprocess` (zero-phase high-pass), `beamform` (super-directive energy map), `peaks` (picked
//! arrivals; artifacts `energy_azimuth_time.png` with the peaks marked and
//! `elevation_profiles.json`), `reflectors` (image sources → planes → the audio room).
//!
//! Microphones spread over the room (wider than [`super::manifest::COMPACT_APERTURE_M`]) take
//! another path after `preprocess`: `peaks` (each channel's echoes, `echoes.json`),
//! `echo_labelling` (the image sources their times agree on, `labelled_echoes.json`),
//! `reflectors` (bisector walls, multiples set aside).
//!
//! Everything here is in the room's axes with the origin at the array centre: picked
//! directions are turned by `array_rotation` (room_from_array) before reflectors are placed, so
//! the axis tests and the Manhattan snap use the walls' axes. A planar array may only be turned
//! about its normal (its up/down ambiguity is about its plane).

use std::sync::{Arc, Mutex};

use nalgebra::{Rotation3, Vector3};
use serde_json::{Value, json};

use super::RoomParams;
use super::manifest::{AudioMethod, AudioSpec, TimeZero as ManifestTimeZero};
use crate::core::audio::beamformer::{
    BeamformError, Beamformer, BeamformerParams, EnergyMap, direction_angles, direction_vector,
    render_azimuth_time_png,
};
use crate::core::audio::deconvolve::{DeconvolveParams, deconvolve};
use crate::core::audio::echoes::{ChannelEchoes, pick_echoes, refer_to_emission};
use crate::core::audio::filter::high_pass_zero_phase;
use crate::core::audio::labelling::{Matcher, distributed_room, label_echoes};
use crate::core::audio::peaks::{Peak, PeakSet, TimeZero, pick_peaks};
use crate::core::audio::reflectors::{AudioRoom, Reflector, Setup, audio_room, locate_reflectors};
use crate::core::audio::rir::Rir;
use crate::core::formats::wav;
use crate::core::geometry::{Pose, distance};
use crate::jobs::pipeline::{InputFile, JobContext, JobInputs, PipelineError};

pub(super) fn first_stage(inputs: &JobInputs) -> &'static str {
    if inputs.files_named("rir").next().is_none() { "deconvolve" } else { "read_audio" }
}

/// How many beamformer designs the process keeps (one per array, sample rate, speed of sound
/// and parameters; each is a few MB).
const DESIGNS_KEPT: usize = 8;

/// The beamformer for an array, designed once per process: its weights and per-direction
/// normalisers depend only on the array, the sample rate, the speed of sound and the
/// parameters, and cost more than the map itself, while a lab sends job after job from the
/// same array. Least recently used designs are dropped beyond [`DESIGNS_KEPT`].
fn designed_beamformer(
    mics: &[[f64; 3]],
    sample_rate_hz: u32,
    c: f64,
    params: &BeamformerParams,
) -> Result<Arc<Beamformer>, BeamformError> {
    type Key = (Vec<[f64; 3]>, u32, f64, BeamformerParams);
    static DESIGNS: Mutex<Vec<(Key, Arc<Beamformer>)>> = Mutex::new(Vec::new());
    let key: Key = (mics.to_vec(), sample_rate_hz, c, *params);
    let lock = || DESIGNS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    {
        let mut designs = lock();
        if let Some(i) = designs.iter().position(|(k, _)| *k == key) {
            let entry = designs.remove(i);
            let bf = Arc::clone(&entry.1);
            designs.push(entry);
            return Ok(bf);
        }
    }
    // Designed outside the lock: two jobs may both design a new array once.
    let bf = Arc::new(Beamformer::new(mics, sample_rate_hz, c, params)?);
    let mut designs = lock();
    if designs.len() >= DESIGNS_KEPT {
        designs.remove(0);
    }
    designs.push((key, Arc::clone(&bf)));
    Ok(bf)
}

/// The manifest's `array_rotation` (room_from_array), identity when absent.
pub(super) fn room_from_array(audio: &AudioSpec) -> Result<Rotation3<f64>, PipelineError> {
    match &audio.array_rotation {
        Some(rotation) => crate::spec::to_pose([0.0; 3], rotation, "/audio/array")
            .map(|p: Pose| p.world_from_sensor.rotation.to_rotation_matrix())
            .map_err(|e| PipelineError::failed("reflectors", e.message)),
        None => Ok(Rotation3::identity()),
    }
}

/// What the audio stages found: the method the layout called for, the audio room and the
/// reflectors (room axes, origin at the array centre until [`AudioHalf::translated`]).
pub(super) struct AudioHalf {
    pub method: AudioMethod,
    pub room: AudioRoom,
    pub reflectors: Vec<Reflector>,
    /// Whether up can be told from down: false for a planar array without `array_height_m`,
    /// whose image sources mirrored through the array plane explain the responses as well (the
    /// floor and ceiling swapped, the room's height the same), so its floor and ceiling are
    /// the room fit's choice, not a measurement.
    pub up_down_known: bool,
}

impl AudioHalf {
    /// Everything moved by `t` (the array centre in the room frame).
    pub fn translated(mut self, t: [f64; 3]) -> Self {
        let moved = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
        for b in self.room.boundaries.iter_mut().flatten() {
            b.offset_m += t[b.side.axis()];
        }
        for r in &mut self.reflectors {
            r.image_source_m = moved(r.image_source_m);
            r.point_m = r.point_m.map(moved);
            r.plane.offset_m += (0..3).map(|a| r.plane.normal[a] * t[a]).sum::<f64>();
        }
        self
    }
}

/// The audio stages up to `reflectors`, with the loudspeaker at `source_m` relative to the
/// array centre in the room's axes. With a compact array ([`AudioMethod::Beamformer`]) the
/// picked directions are turned into the room's axes (`room_from_array`) before reflectors are
/// placed, so that the axis tests and the Manhattan snap use the walls' axes; with microphones
/// spread over the room ([`AudioMethod::EchoLabelling`]) the microphones are turned instead and
/// each channel's echoes are labelled ([`hear_spread_microphones`]). Returns the audio room and
/// the reflectors, in the room's axes with the origin at the array centre.
pub(super) fn run(
    audio: &AudioSpec,
    source_m: [f64; 3],
    array_height_m: Option<f64>,
    room_from_array: &Rotation3<f64>,
    inputs: &JobInputs,
    ctx: &JobContext<'_>,
    params: &RoomParams,
) -> Result<AudioHalf, PipelineError> {
    let first = first_stage(inputs);
    let recorded = first == "deconvolve";
    ctx.stage(first)?;
    let rir = read_rir(inputs, recorded, params)?;
    let mics = audio.array.about_centre_m();
    if rir.channel_count() != mics.len() {
        return Err(PipelineError::failed(
            first,
            format!("{} channels for an array of {} microphones", rir.channel_count(), mics.len()),
        ));
    }

    ctx.stage("preprocess")?;
    let rir = high_pass_zero_phase(&rir, &params.high_pass)
        .map_err(|e| PipelineError::failed("preprocess", e.to_string()))?;

    let c = audio.speed_of_sound_mps();
    let method = audio.array.method();
    if method == AudioMethod::EchoLabelling {
        let mics: Vec<[f64; 3]> = mics
            .iter()
            .map(|m| {
                let q = room_from_array * Vector3::from(*m);
                [q.x, q.y, q.z]
            })
            .collect();
        let (room, reflectors) =
            hear_spread_microphones(audio, &mics, source_m, &rir, ctx, params)?;
        return Ok(AudioHalf { method, room, reflectors, up_down_known: true });
    }

    ctx.stage("beamform")?;
    let bf = designed_beamformer(&mics, rir.sample_rate_hz, c, &params.beamformer)
        .map_err(|e| PipelineError::failed("beamform", e.to_string()))?;
    let map = bf
        .energy_map(&rir.channels)
        .map_err(|e| PipelineError::failed("beamform", e.to_string()))?;

    ctx.stage("peaks")?;
    let time_zero = match audio.time_zero {
        ManifestTimeZero::Emission => TimeZero::Emission { emission_s: 0.0 },
        ManifestTimeZero::DirectPath => {
            TimeZero::DirectPath { source_distance_m: norm(source_m), speed_of_sound_mps: c }
        }
    };
    let peaks = pick_peaks(&map, Some((&bf, rir.channels.as_slice())), time_zero, &params.peaks)
        .map_err(|e| PipelineError::failed("peaks", e.to_string()))?;
    let markers: Vec<(f64, f64)> = std::iter::once(&peaks.direct)
        .chain(&peaks.reflections)
        .map(|p| (p.azimuth_rad, p.arrival_s))
        .collect();
    let png = render_azimuth_time_png(&map.azimuth_time_slice(), &markers, &params.render)
        .map_err(|e| PipelineError::failed("peaks", e.to_string()))?;
    ctx.artifact("energy_azimuth_time.png", "image/png", png)?;
    let profiles = elevation_profiles(&map, &peaks);
    ctx.artifact("elevation_profiles.json", "application/json", to_json_bytes(&profiles)?)?;

    ctx.stage("reflectors")?;
    let setup = Setup {
        source_m,
        speed_of_sound_mps: c,
        array_height_m,
        planar_array: map.elevation_mirrored,
    };
    let reflections: Vec<Peak> =
        peaks.reflections.iter().map(|p| rotate_peak(p, room_from_array)).collect();
    let mut reflectors = locate_reflectors(&reflections, &setup, &params.reflectors)
        .map_err(|e| PipelineError::failed("reflectors", e.to_string()))?;
    let room = audio_room(&mut reflectors, &setup, &params.reflectors);
    let up_down_known = !setup.planar_array || setup.array_height_m.is_some();
    Ok(AudioHalf { method, room, reflectors, up_down_known })
}

/// Stages `peaks` (each channel's direct sound and echoes, artifact `echoes.json`),
/// `echo_labelling` (image sources the channels agree on, [`label_echoes`]; artifact
/// `labelled_echoes.json`) and `reflectors` ([`distributed_room`]), with the microphones and the
/// loudspeaker about the array centre in the room's axes.
fn hear_spread_microphones(
    audio: &AudioSpec,
    mics: &[[f64; 3]],
    source_m: [f64; 3],
    rir: &Rir,
    ctx: &JobContext<'_>,
    params: &RoomParams,
) -> Result<(AudioRoom, Vec<Reflector>), PipelineError> {
    use rayon::prelude::*;
    let c = audio.speed_of_sound_mps();
    ctx.stage("peaks")?;
    let picked: Vec<Option<ChannelEchoes>> = rir
        .channels
        .par_iter()
        .map(|x| pick_echoes(x, rir.sample_rate_hz, &params.echoes))
        .collect();
    let mut channels = Vec::with_capacity(picked.len());
    for (k, ch) in picked.into_iter().enumerate() {
        channels.push(ch.ok_or_else(|| {
            PipelineError::failed("peaks", format!("channel {k} is silent: no direct sound"))
        })?);
    }
    let distances: Vec<f64> = mics.iter().map(|m| distance(*m, source_m)).collect();
    let direct_path = audio.time_zero == ManifestTimeZero::DirectPath;
    let latency_s = refer_to_emission(&mut channels, &distances, c, direct_path);
    let record = json!({
        "time_zero": if direct_path { "direct_path" } else { "emission" },
        "latency_s": latency_s,
        "channels": channels.iter().map(|ch| json!({
            "direct_s": ch.direct_s,
            "echoes": ch.echoes.iter().map(|e| json!({"time_s": e.time_s, "level": e.level})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    ctx.artifact("echoes.json", "application/json", to_json_bytes(&record)?)?;

    ctx.stage("echo_labelling")?;
    let labelling = label_echoes(mics, source_m, &channels, c, &params.labelling);
    let record = json!({"tolerance_s": labelling.tolerance_s, "images": labelling.images.iter().map(|i| json!({
        "image_source_m": i.image_m,
        "stations": i.stations,
        "level": i.level,
        "rms_s": i.rms_s,
        "support": i.support,
        "echo_times_s": i.echoes.iter().map(|e| e.map(|(_, t)| t)).collect::<Vec<_>>(),
    })).collect::<Vec<_>>()});
    ctx.artifact("labelled_echoes.json", "application/json", to_json_bytes(&record)?)?;

    ctx.stage("reflectors")?;
    let matcher = Matcher::new(mics, &channels, c, labelling.tolerance_s, &params.labelling);
    let heard = |p: [f64; 3]| matcher.stations_hearing(p);
    Ok(distributed_room(&labelling.images, mics, source_m, c, &heard, &params.labelling))
}

/// A peak's direction in the room's axes. A planar array's `|el|` stays meaningful because the
/// manifest allows it only rotations about its own normal (yaw).
fn rotate_peak(peak: &Peak, room_from_array: &Rotation3<f64>) -> Peak {
    let u = Vector3::from(direction_vector(peak.azimuth_rad, peak.elevation_rad));
    let v = room_from_array * u;
    let (azimuth_rad, elevation_rad) = direction_angles([v.x, v.y, v.z]);
    Peak { azimuth_rad, elevation_rad, ..*peak }
}

fn to_json_bytes(value: &Value) -> Result<Vec<u8>, PipelineError> {
    serde_json::to_vec_pretty(value)
        .map_err(|e| PipelineError::Storage(format!("not serialisable: {e}")))
}

pub(super) fn norm(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

/// Decode the channels of `files` (one multichannel file, or one mono file per mic).
fn decode_channels(
    files: &[&InputFile],
    stage: &str,
    name: &str,
) -> Result<(u32, Vec<Vec<f64>>), PipelineError> {
    let mut rate = None;
    let mut channels = Vec::new();
    for f in files {
        let w = wav::decode(&f.data)
            .map_err(|e| PipelineError::failed(stage, format!("{name}[{}]: {e}", f.index)))?;
        if rate.is_some_and(|r| r != w.info.sample_rate_hz) {
            return Err(PipelineError::failed(
                stage,
                format!("{name}[{}]: sample rate differs from the first file", f.index),
            ));
        }
        rate = Some(w.info.sample_rate_hz);
        channels.extend(w.channels);
    }
    let rate =
        rate.ok_or_else(|| PipelineError::failed(stage, format!("no {name} part was uploaded")))?;
    Ok((rate, channels))
}

fn read_rir(inputs: &JobInputs, recorded: bool, params: &RoomParams) -> Result<Rir, PipelineError> {
    if !recorded {
        let files: Vec<&InputFile> = inputs.files_named("rir").collect();
        let (rate, channels) = decode_channels(&files, "read_audio", "rir")?;
        return Rir::new(rate, channels)
            .map_err(|e| PipelineError::failed("read_audio", e.to_string()));
    }
    let files: Vec<&InputFile> = inputs.files_named("recording").collect();
    let (rate, recording) = decode_channels(&files, "deconvolve", "recording")?;
    let sweeps: Vec<&InputFile> = inputs.files_named("sweep").collect();
    let (_, sweep) = decode_channels(&sweeps, "deconvolve", "sweep")?;
    let sweep = sweep
        .into_iter()
        .next()
        .ok_or_else(|| PipelineError::failed("deconvolve", "the sweep has no channel"))?;
    let dp = DeconvolveParams { method: params.deconvolution, output_len: None };
    deconvolve(&recording, &sweep, rate, &dp)
        .map_err(|e| PipelineError::failed("deconvolve", e.to_string()))
}

/// Per picked arrival (the direct sound first), the map's energy over elevation at its azimuth
/// and time (the paper's Fig. 6).
fn elevation_profiles(map: &EnergyMap, peaks: &PeakSet) -> Value {
    let rows: Vec<Value> = std::iter::once(&peaks.direct)
        .chain(&peaks.reflections)
        .enumerate()
        .map(|(i, p)| {
            let profile = map.elevation_profile(p.azimuth_rad, p.arrival_s);
            json!({
                "peak": i,
                "direct": i == 0,
                "toa_s": p.toa_s,
                "azimuth_deg": p.azimuth_rad.to_degrees(),
                "elevation_deg": p.elevation_rad.to_degrees(),
                "elevations_deg": profile.iter().map(|(e, _)| e.to_degrees()).collect::<Vec<_>>(),
                "energy": profile.iter().map(|(_, v)| f64::from(*v)).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({"peaks": rows})
}
