//! The `room` kind (SPEC §3 room job, §4 room result): the audio half here — acoustic reflectors
//! and the room box from microphone-array impulse responses (the audio-visual paper §3.3–3.4) —
//! and the dispatch between vision-only, audio-only and combined jobs. The vision half lives in
//! [`super::room_vision`].
//!
//! Audio stages: `read_audio` (one multichannel WAV, or one mono WAV per mic in mic order), or
//! `deconvolve` (a `recording` per mic plus the `sweep`, by regularised spectral division),
//! `preprocess` (zero-phase high-pass), `beamform` (super-directive energy map), `peaks` (picked
//! arrivals; artifacts `energy_azimuth_time.png` with the peaks marked and
//! `elevation_profiles.json`), `reflectors` (image sources → planes → the audio room), `export`
//! (result JSON, `model.glb`).
//!
//! In an audio-only job the room frame's origin is the array centre (SPEC §3) and its axes are
//! the array's, which the lab aligns with the walls — or, when `array_rotation` is given
//! (room_from_array), the array's axes turned by it, and `source_position_m` is read in those
//! room axes. Picked directions are turned into the room axes before reflectors are placed, so
//! every reflector (direction, image source, point, plane) is reported in the room frame. A
//! planar array may only be turned about its normal (its up/down ambiguity is about its plane).
//! A boundary no reflector was found for is `null` in `room.boundaries`, and `null` in the
//! matching coordinates of `room.min_m`, `max_m` and `size_m`.
//!
//! A combined job (vision and audio) runs both halves in the vision room frame (origin at the
//! top camera): `array_position_m`/`array_pixel`, `array_rotation` (room_from_array) and
//! `source_position_m`/`source_pixel` are read in it, a planar array's up/down comes from the
//! manifest's `array_height_m` or else from the floor vision found, and every reflector is
//! turned and moved into the room frame. The two halves' boundaries are then fused per side
//! ([`super::room_fusion`]): audio offsets where both agree, glass and mirrors from their
//! disagreement, vision geometry seen behind a boundary dropped; each accepted reflection point
//! becomes a plane (over its image segment, or a 50 cm patch) merged with vision's planes, and
//! the cuboids are built again from them. The result's `fusion` block says what happened on each
//! side and to each reflection point, and `evaluation.table` lays the errors out like the
//! paper's Table 3.
//!
//! `elements` (eq. 7 of the layout paper) of an audio-only job: `[1, x_min, x_max, y_min, y_max,
//! z_min, z_max, label, materials]` per plane, in the order of `planes`. Label index table: 0 =
//! unknown (audio names nothing). The material mask is 0 (audio measures no materials).

use std::sync::{Arc, Mutex};

use nalgebra::{Rotation3, Vector3};
use serde_json::{Value, json};

use crate::core::audio::beamformer::{
    AnalysisWindow, BeamformError, Beamformer, BeamformerParams, EnergyMap, RenderParams,
    direction_angles, direction_vector, render_azimuth_time_png,
};
use crate::core::audio::deconvolve::{DeconvolutionMethod, DeconvolveParams, deconvolve};
use crate::core::audio::filter::{HighPassParams, high_pass_zero_phase};
use crate::core::audio::peaks::{Peak, PeakParams, PeakSet, TimeZero, pick_peaks};
use crate::core::audio::reflectors::{
    AudioRoom, Boundary, Reflector, ReflectorParams, Setup, Side, audio_room, locate_reflectors,
};
use crate::core::audio::rir::Rir;
use crate::core::export::glb::{NodeId, Rgba, SceneBuilder, Shape};
use crate::core::formats::wav;
use crate::core::geometry::Pose;
use crate::jobs::manifest::room::AudioSpec;
use crate::jobs::manifest::room::{self as manifest, RoomManifest, TimeZero as ManifestTimeZero};
use crate::jobs::manifest::{Truth, parse_typed};
use crate::jobs::pipeline::{InputFile, JobContext, JobInputs, Pipeline, PipelineError, Upload};
use crate::pipelines::room_fusion::{AudioPoint, AudioSide, FusionParams, Probe, fuse_sides};
use crate::pipelines::room_vision::{self, VisionModel, VisionParams};
use crate::problem::Problem;

/// Tunables of a room job, one struct per stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoomParams {
    /// How `recording` is divided by `sweep`: regularised spectral division (default, ε = 1e-6
    /// of the sweep's peak power spectrum), or Farina's inverse filter when the manifest gives
    /// the sweep's band.
    pub deconvolution: DeconvolutionMethod,
    pub high_pass: HighPassParams,
    pub beamformer: BeamformerParams,
    pub peaks: PeakParams,
    pub reflectors: ReflectorParams,
    pub render: RenderParams,
    /// Half the side of an object plane's patch around its reflection point, metres
    /// (default 0.25).
    pub object_patch_half_m: f64,
    /// Extent of a boundary along an axis whose walls were not found, metres from the array
    /// centre (default 1.0).
    pub unknown_extent_m: f64,
    /// Size of the reflector and sensor markers in the model, metres (default 0.05).
    pub marker_m: f64,
    /// Fusion of the two halves' boundaries in a combined job.
    pub fusion: FusionParams,
    /// Vision geometry lying wholly outside the fused room by more than this is dropped as a
    /// phantom (seen through glass or in a mirror), metres (default 0.05).
    pub fusion_margin_m: f64,
}

impl Default for RoomParams {
    fn default() -> Self {
        Self {
            deconvolution: DeconvolutionMethod::Regularised { epsilon: 1e-6 },
            high_pass: HighPassParams::default(),
            beamformer: BeamformerParams::default(),
            peaks: PeakParams::default(),
            reflectors: ReflectorParams::default(),
            render: RenderParams::default(),
            object_patch_half_m: 0.25,
            unknown_extent_m: 1.0,
            marker_m: 0.05,
            fusion: FusionParams::default(),
            fusion_margin_m: 0.05,
        }
    }
}

impl RoomParams {
    /// The defaults with the manifest's `options` (analysis window, amplitude threshold) and,
    /// for a recording with a known `sweep_band_hz`, Farina's inverse filter.
    pub fn for_manifest(m: &RoomManifest) -> Self {
        let mut params = Self::default();
        if let AnalysisWindow::AfterDirectSound { after_s, .. } = &mut params.beamformer.window {
            *after_s = m.options.audio_window_s();
        }
        if let Some(a) = m.options.min_amplitude {
            params.peaks.min_amplitude = a;
        }
        params.deconvolution = match m.audio.as_ref().and_then(|a| a.sweep_band_hz) {
            Some([start_hz, end_hz]) => DeconvolutionMethod::Farina { start_hz, end_hz },
            None => params.deconvolution,
        };
        params
    }
}

pub struct RoomPipeline;

impl Pipeline for RoomPipeline {
    fn kind(&self) -> &'static str {
        "room"
    }

    fn validate(&self, upload: &Upload<'_>) -> Result<(), Problem> {
        manifest::validate(upload).map(|_| ())
    }

    fn run(&self, inputs: &JobInputs, ctx: &JobContext<'_>) -> Result<(), PipelineError> {
        let m: RoomManifest = parse_typed(&inputs.manifest).map_err(PipelineError::Failed)?;
        let params = RoomParams::for_manifest(&m);
        let vision_params = VisionParams::default();
        match (&m.vision, &m.audio) {
            (Some(vision), None) => {
                ctx.plan(&room_vision::STAGES);
                let model = room_vision::run(vision, inputs, ctx, &vision_params)?;
                ctx.stage("export")?;
                let result = model.result_json(m.truth.as_ref());
                let scene = model
                    .scene(&result, &vision_params)
                    .map_err(|e| PipelineError::failed("export", e))?;
                let glb =
                    scene.to_glb().map_err(|e| PipelineError::failed("export", e.to_string()))?;
                ctx.write_model(glb)?;
                ctx.write_result(result)
            }
            (Some(vision), Some(audio)) => {
                let first = audio_first_stage(inputs);
                let mut plan: Vec<(&str, f64)> =
                    room_vision::STAGES.iter().copied().filter(|(s, _)| *s != "export").collect();
                plan.extend(audio_stages(first));
                ctx.plan(&plan);
                let mut model = room_vision::run(vision, inputs, ctx, &vision_params)?;
                combined(&m, audio, &mut model, inputs, ctx, &params, &vision_params)
            }
            (None, Some(audio)) => {
                let first = audio_first_stage(inputs);
                ctx.plan(&audio_stages(first));
                let source_m = audio.source_position_m.unwrap_or([0.0; 3]);
                let room_from_array = room_from_array(audio)?;
                let (room, reflectors) = audio_half(
                    audio,
                    source_m,
                    audio.array_height_m,
                    &room_from_array,
                    inputs,
                    ctx,
                    &params,
                )?;
                ctx.stage("export")?;
                let layout = Layout::new(&room, &reflectors, &params);
                let model = model(&layout, &reflectors, source_m, &params)
                    .map_err(|e| PipelineError::failed("export", e))?;
                ctx.write_model(model)?;
                let evaluation =
                    m.truth.as_ref().and_then(|t| evaluate(t, &room, &reflectors, source_m));
                ctx.write_result(result_json(&layout, &reflectors, source_m, evaluation))
            }
            (None, None) => {
                Err(PipelineError::failed("validate", "the manifest has neither vision nor audio"))
            }
        }
    }
}

fn audio_first_stage(inputs: &JobInputs) -> &'static str {
    if inputs.files_named("rir").next().is_none() { "deconvolve" } else { "read_audio" }
}

fn audio_stages(first: &'static str) -> Vec<(&'static str, f64)> {
    vec![
        (first, 1.0),
        ("preprocess", 1.0),
        ("beamform", 6.0),
        ("peaks", 2.0),
        ("reflectors", 1.0),
        ("export", 1.0),
    ]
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
fn room_from_array(audio: &AudioSpec) -> Result<Rotation3<f64>, PipelineError> {
    match &audio.array_rotation {
        Some(rotation) => crate::jobs::manifest::to_pose([0.0; 3], rotation, "/audio/array")
            .map(|p: Pose| p.world_from_sensor.rotation.to_rotation_matrix())
            .map_err(|e| PipelineError::failed("reflectors", e.message)),
        None => Ok(Rotation3::identity()),
    }
}

/// The audio stages up to `reflectors`, with the loudspeaker at `source_m` relative to the
/// array centre in the room's axes. The picked directions are turned into the room's axes
/// (`room_from_array`) before reflectors are placed, so that the axis tests and the Manhattan
/// snap use the walls' axes. Returns the audio room and the reflectors, in the room's axes
/// with the origin at the array centre.
fn audio_half(
    audio: &AudioSpec,
    source_m: [f64; 3],
    array_height_m: Option<f64>,
    room_from_array: &Rotation3<f64>,
    inputs: &JobInputs,
    ctx: &JobContext<'_>,
    params: &RoomParams,
) -> Result<(AudioRoom, Vec<Reflector>), PipelineError> {
    let first = audio_first_stage(inputs);
    let recorded = first == "deconvolve";
    ctx.stage(first)?;
    let rir = read_rir(inputs, recorded, params)?;
    let mics = audio.array.positions_m();
    if rir.channel_count() != mics.len() {
        return Err(PipelineError::failed(
            first,
            format!("{} channels for an array of {} microphones", rir.channel_count(), mics.len()),
        ));
    }

    ctx.stage("preprocess")?;
    let rir = high_pass_zero_phase(&rir, &params.high_pass)
        .map_err(|e| PipelineError::failed("preprocess", e.to_string()))?;

    ctx.stage("beamform")?;
    let c = audio.speed_of_sound_mps();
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
    let setup = Setup { source_m, speed_of_sound_mps: c, array_height_m };
    let reflections: Vec<Peak> =
        peaks.reflections.iter().map(|p| rotate_peak(p, room_from_array)).collect();
    let reflectors = locate_reflectors(&reflections, &setup, &params.reflectors)
        .map_err(|e| PipelineError::failed("reflectors", e.to_string()))?;
    let room = audio_room(&reflectors, &setup, &params.reflectors);
    Ok((room, reflectors))
}

/// A peak's direction in the room's axes. A planar array's `|el|` stays meaningful because the
/// manifest allows it only rotations about its own normal (yaw).
fn rotate_peak(peak: &Peak, room_from_array: &Rotation3<f64>) -> Peak {
    let u = Vector3::from(direction_vector(peak.azimuth_rad, peak.elevation_rad));
    let v = room_from_array * u;
    let (azimuth_rad, elevation_rad) = direction_angles([v.x, v.y, v.z]);
    Peak { azimuth_rad, elevation_rad, ..*peak }
}

/// A combined job: the vision result with the audio reflectors moved into its room frame
/// and fused with it (module docs, [`super::room_fusion`]).
fn combined(
    m: &RoomManifest,
    audio: &AudioSpec,
    vision: &mut VisionModel,
    inputs: &JobInputs,
    ctx: &JobContext<'_>,
    params: &RoomParams,
    vision_params: &VisionParams,
) -> Result<(), PipelineError> {
    let position = |at: Option<[f64; 3]>, pixel: Option<[f64; 2]>, what: &str| match (at, pixel) {
        (_, Some([u, v])) => vision.pixel_in_room(u, v).map_err(|e| {
            PipelineError::failed("reflectors", format!("{what}_pixel [{u}, {v}]: {e}"))
        }),
        (Some(p), None) => Ok(Vector3::from(p)),
        (None, None) => Ok(Vector3::zeros()),
    };
    let array_m = position(audio.array_position_m, audio.array_pixel, "array")?;
    let source_in_room = position(audio.source_position_m, audio.source_pixel, "source")?;
    let room_from_array = room_from_array(audio)?;
    let source_from_array = source_in_room - array_m;
    // A planar array's up/down: the manifest's height, else the floor vision found (SPEC §3).
    let sides = vision.vision_sides();
    let floor = &sides[Side::NegZ as usize];
    let array_height_m = audio
        .array_height_m
        .or_else(|| floor.bounded.then_some(array_m.z - floor.offset_m).filter(|h| *h > 0.0));
    let (audio_room, reflectors) = audio_half(
        audio,
        [source_from_array.x, source_from_array.y, source_from_array.z],
        array_height_m,
        &room_from_array,
        inputs,
        ctx,
        params,
    )?;

    ctx.stage("export")?;
    let audio_sides: [Option<AudioSide>; 6] = Side::ALL.map(|side| {
        audio_room.boundary(side).map(|b| {
            let reflector = b.reflector.and_then(|i| reflectors.get(i));
            let probe = reflector.and_then(|r| r.point_m).map(|p| {
                let p = Vector3::from(p) + array_m;
                Probe { distance_m: p.norm(), range_m: vision.range_toward(&p) }
            });
            AudioSide {
                offset_m: b.offset_m + array_m[side.axis()],
                confidence: reflector.map_or(0.5, |r| r.amplitude.clamp(0.0, 1.0)),
                measured: reflector.is_some(),
                probe,
            }
        })
    });
    // Every accepted reflection point, in the room frame, for the planes of the fusion.
    let points: Vec<AudioPoint> = reflectors
        .iter()
        .enumerate()
        .filter(|(_, r)| r.accepted)
        .filter_map(|(i, r)| {
            Some(AudioPoint {
                reflector: i,
                point_m: Vector3::from(r.point_m?) + array_m,
                normal: Vector3::from(r.plane.normal),
                confidence: r.amplitude.clamp(0.0, 1.0),
            })
        })
        .collect();
    let fused = fuse_sides(&sides, &audio_sides, &params.fusion);
    vision.fuse(fused, &points, &params.fusion, params.fusion_margin_m, vision_params);
    let mut result = vision.result_json(m.truth.as_ref());
    let records: Vec<Value> = reflectors
        .iter()
        .map(|r| {
            let record = serde_json::to_value(r.record()).unwrap_or(Value::Null);
            reflector_in_room(record, &array_m)
        })
        .collect();
    result["sensors"]["array_centre_m"] = json!([array_m.x, array_m.y, array_m.z]);
    result["sensors"]["source_m"] = json!([source_in_room.x, source_in_room.y, source_in_room.z]);
    let mut scene =
        vision.scene(&result, vision_params).map_err(|e| PipelineError::failed("export", e))?;
    let err =
        |e: crate::core::export::glb::GlbError| PipelineError::failed("export", e.to_string());
    let markers = reflectors.iter().zip(&records).map(|(r, record)| {
        let point = record["point_m"].as_array().and_then(|p| to_array3(p));
        (r.accepted, point, record.clone())
    });
    let (array, source) =
        ([array_m.x, array_m.y, array_m.z], [source_in_room.x, source_in_room.y, source_in_room.z]);
    add_audio_markers(&mut scene, markers, array, source, params.marker_m).map_err(err)?;
    result["reflectors"] = Value::Array(records);
    ctx.write_model(scene.to_glb().map_err(err)?)?;
    ctx.write_result(result)
}

fn to_array3(values: &[Value]) -> Option<[f64; 3]> {
    match values {
        [x, y, z] => Some([x.as_f64()?, y.as_f64()?, z.as_f64()?]),
        _ => None,
    }
}

/// A reflector record (room axes, origin at the array centre) in the room frame:
/// `p_in_room = p + a`.
fn reflector_in_room(mut record: Value, array_m: &Vector3<f64>) -> Value {
    let point = |v: &Value| {
        let q = Vector3::from(to_array3(v.as_array()?)?) + array_m;
        Some(json!([q.x, q.y, q.z]))
    };
    for key in ["image_source_m", "point_m"] {
        if let Some(moved) = point(&record[key]) {
            record[key] = moved;
        }
    }
    let normal = record["plane"]["normal"].as_array().and_then(|n| to_array3(n));
    let offset = record["plane"]["offset_m"].as_f64();
    if let (Some(n), Some(offset)) = (normal, offset) {
        record["plane"]["offset_m"] = json!(offset + Vector3::from(n).dot(array_m));
    }
    record
}

fn to_json_bytes(value: &Value) -> Result<Vec<u8>, PipelineError> {
    serde_json::to_vec_pretty(value)
        .map_err(|e| PipelineError::Storage(format!("not serialisable: {e}")))
}

fn norm(p: [f64; 3]) -> f64 {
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

/// One plane of the result: a boundary or an object plane, with its bounding box.
struct PlaneOut {
    axis: usize,
    normal: [f64; 3],
    offset_m: f64,
    min_m: [f64; 3],
    max_m: [f64; 3],
    boundary: Option<Side>,
    confidence: f64,
    reflector: Option<usize>,
}

/// The room box (partly unknown) and every plane with its extent.
struct Layout {
    /// Per side (in [`Side::ALL`] order), the coordinate and confidence when found.
    sides: [Option<(f64, f64)>; 6],
    planes: Vec<PlaneOut>,
}

impl Layout {
    fn new(room: &AudioRoom, reflectors: &[Reflector], params: &RoomParams) -> Self {
        let confidence_of = |b: &Boundary| {
            // A floor placed from `array_height_m` alone is half trusted.
            b.reflector.and_then(|i| reflectors.get(i)).map_or(0.5, |r| r.amplitude.clamp(0.0, 1.0))
        };
        let mut sides = [None; 6];
        for side in Side::ALL {
            if let Some(b) = room.boundary(side) {
                sides[side as usize] = Some((b.offset_m, confidence_of(b)));
            }
        }
        // Extent of the model along each axis: the found walls, else ± unknown_extent_m.
        let span = |axis: usize| {
            let lo = sides[2 * axis].map_or(-params.unknown_extent_m, |s| s.0);
            let hi = sides[2 * axis + 1].map_or(params.unknown_extent_m, |s| s.0);
            (lo.min(hi - 0.01), hi.max(lo + 0.01))
        };
        let spans = [span(0), span(1), span(2)];
        let mut planes = Vec::new();
        for side in Side::ALL {
            let Some(b) = room.boundary(side) else { continue };
            let axis = side.axis();
            let (mut min_m, mut max_m) = ([0.0; 3], [0.0; 3]);
            for a in 0..3 {
                (min_m[a], max_m[a]) = if a == axis { (b.offset_m, b.offset_m) } else { spans[a] };
            }
            let mut normal = [0.0; 3];
            normal[axis] = side.sign();
            planes.push(PlaneOut {
                axis,
                normal,
                offset_m: b.offset_m * side.sign(),
                min_m,
                max_m,
                boundary: Some(side),
                confidence: confidence_of(b),
                reflector: b.reflector,
            });
        }
        for &i in &room.object_planes {
            let Some(r) = reflectors.get(i) else { continue };
            let n = r.plane.normal;
            let axis = (0..3).max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).unwrap_or(0);
            let centre = r.point_m.unwrap_or(r.image_source_m);
            let (mut min_m, mut max_m) = ([0.0; 3], [0.0; 3]);
            for a in 0..3 {
                if a == axis {
                    (min_m[a], max_m[a]) = (centre[a], centre[a]);
                } else {
                    min_m[a] = (centre[a] - params.object_patch_half_m).max(spans[a].0);
                    max_m[a] = (centre[a] + params.object_patch_half_m).min(spans[a].1);
                }
            }
            planes.push(PlaneOut {
                axis,
                normal: n,
                offset_m: r.plane.offset_m,
                min_m,
                max_m,
                boundary: None,
                confidence: r.amplitude.clamp(0.0, 1.0),
                reflector: Some(i),
            });
        }
        Self { sides, planes }
    }
}

const AXES: [&str; 3] = ["x", "y", "z"];

fn result_json(
    layout: &Layout,
    reflectors: &[Reflector],
    source_m: [f64; 3],
    evaluation: Option<Value>,
) -> Value {
    let coordinate = |side: Side| layout.sides[side as usize].map(|s| s.0);
    let min_m: Vec<Option<f64>> =
        [Side::NegX, Side::NegY, Side::NegZ].into_iter().map(coordinate).collect();
    let max_m: Vec<Option<f64>> =
        [Side::PosX, Side::PosY, Side::PosZ].into_iter().map(coordinate).collect();
    let size_m: Vec<Option<f64>> =
        min_m.iter().zip(&max_m).map(|(lo, hi)| Some((*hi)? - (*lo)?)).collect();
    let mut boundaries = serde_json::Map::new();
    // A boundary no reflector measured (the floor from `array_height_m`) names no source.
    let measured = |side: Side| {
        layout.planes.iter().any(|p| p.boundary == Some(side) && p.reflector.is_some())
    };
    for side in Side::ALL {
        let b = layout.sides[side as usize].map(|(offset_m, confidence)| {
            let mut b = json!({"offset_m": offset_m, "sources": ["audio"], "materials": [],
                               "confidence": confidence});
            if !measured(side) {
                b["sources"] = json!([]);
                b["placed_from"] = json!("array_height_m");
            }
            b
        });
        boundaries.insert(side.as_str().to_owned(), b.unwrap_or(Value::Null));
    }
    let planes: Vec<Value> = layout
        .planes
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let placed = p.reflector.is_none() && p.boundary.is_some();
            let mut plane = json!({
                "id": id,
                "axis": AXES[p.axis],
                "offset_m": p.offset_m,
                "normal": p.normal,
                "bounds_min_m": p.min_m,
                "bounds_max_m": p.max_m,
                "role": if p.boundary.is_some() { "boundary" } else { "object" },
                "boundary": p.boundary.map(Side::as_str),
                "reflector": p.reflector,
                "label": null,
                "materials": [],
                "sources": if placed { json!([]) } else { json!(["audio"]) },
                "confidence": p.confidence,
            });
            if placed {
                plane["placed_from"] = json!("array_height_m");
            }
            plane
        })
        .collect();
    let elements: Vec<Value> = layout
        .planes
        .iter()
        .map(|p| {
            json!([1, p.min_m[0], p.max_m[0], p.min_m[1], p.max_m[1], p.min_m[2], p.max_m[2], 0, 0])
        })
        .collect();
    let reflectors: Vec<Value> = reflectors
        .iter()
        .map(|r| serde_json::to_value(r.record()).unwrap_or(Value::Null))
        .collect();
    json!({
        "frame": {"origin": "array_centre", "room_from_array_rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]},
        "room": {"min_m": min_m, "max_m": max_m, "size_m": size_m, "boundaries": boundaries},
        "planes": planes,
        "cuboids": [],
        "reflectors": reflectors,
        "elements": elements,
        "sensors": {"array_centre_m": [0.0, 0.0, 0.0], "source_m": source_m, "top_camera_m": null, "bottom_camera_m": null},
        "evaluation": evaluation,
    })
}

/// Per boundary: truth, estimate and error; per axis the room-size error. `None` without a
/// truth room.
fn evaluate(
    truth: &Truth,
    room: &AudioRoom,
    reflectors: &[Reflector],
    source_m: [f64; 3],
) -> Option<Value> {
    let t = truth.room.as_ref()?;
    let truth_of =
        |side: Side| if side.sign() < 0.0 { t.min_m[side.axis()] } else { t.max_m[side.axis()] };
    let mut boundaries = serde_json::Map::new();
    let mut errors = Vec::new();
    for side in Side::ALL {
        let estimate = room.boundary(side).map(|b| b.offset_m);
        let error = estimate.map(|e| (e - truth_of(side)).abs());
        errors.extend(error);
        boundaries.insert(
            side.as_str().to_owned(),
            json!({"truth_m": truth_of(side), "estimate_m": estimate, "error_m": error}),
        );
    }
    let size_error: Vec<Option<f64>> = (0..3)
        .map(|a| {
            let lo = room.boundary(Side::ALL[2 * a])?.offset_m;
            let hi = room.boundary(Side::ALL[2 * a + 1])?.offset_m;
            Some(((hi - lo) - (t.max_m[a] - t.min_m[a])).abs())
        })
        .collect();
    let (matches, phantoms, max_azimuth_error_deg) =
        evaluate_reflectors(truth, reflectors, source_m);
    Some(json!({
        "boundaries": boundaries,
        "found": errors.len(),
        "max_error_m": errors.iter().copied().reduce(f64::max),
        "size_error_m": size_error,
        "reflectors": matches,
        "phantoms": phantoms,
        "max_azimuth_error_deg": max_azimuth_error_deg,
    }))
}

/// An accepted reflector whose image source lies farther than this from every true first-order
/// image is a phantom, metres.
const PHANTOM_IMAGE_DISTANCE_M: f64 = 0.10;

/// Each accepted reflector matched to the true surface (room side or box face) whose
/// first-order image of the loudspeaker lies nearest its image source: the surface, the image
/// distance and the direction errors. Returns the matches, the number of phantoms (no true image
/// within [`PHANTOM_IMAGE_DISTANCE_M`]) and the largest azimuth error of the matched reflectors
/// whose true elevation is within 60° of the horizon (azimuth means little nearer the poles).
fn evaluate_reflectors(
    truth: &Truth,
    reflectors: &[Reflector],
    source_m: [f64; 3],
) -> (Vec<Value>, usize, Option<f64>) {
    use crate::core::audio::beamformer::direction_angles;
    use crate::core::audio::reflectors::{Plane, mirror};
    let source = truth.source_m.unwrap_or(source_m);
    let faces = |prefix: String, min_m: [f64; 3], max_m: [f64; 3]| {
        Side::ALL.map(|side| {
            let mut normal = [0.0; 3];
            normal[side.axis()] = side.sign();
            let at = if side.sign() < 0.0 { min_m[side.axis()] } else { max_m[side.axis()] };
            (format!("{prefix}{}", side.as_str()), Plane { normal, offset_m: side.sign() * at })
        })
    };
    let mut surfaces: Vec<(String, Plane)> = Vec::new();
    if let Some(r) = &truth.room {
        surfaces.extend(faces(String::new(), r.min_m, r.max_m));
    }
    for (k, b) in truth.boxes.iter().enumerate() {
        surfaces.extend(faces(format!("box:{k}:"), b.min_m, b.max_m));
    }
    let images: Vec<(String, [f64; 3])> =
        surfaces.into_iter().map(|(name, plane)| (name, mirror(&plane, source))).collect();
    let mut matches = Vec::new();
    let mut phantoms = 0;
    let mut worst_azimuth: Option<f64> = None;
    for (i, r) in reflectors.iter().enumerate().filter(|(_, r)| r.accepted) {
        let distance = |p: &[f64; 3]| {
            let d = [
                p[0] - r.image_source_m[0],
                p[1] - r.image_source_m[1],
                p[2] - r.image_source_m[2],
            ];
            norm(d)
        };
        let Some((name, image)) =
            images.iter().min_by(|a, b| distance(&a.1).total_cmp(&distance(&b.1)))
        else {
            continue;
        };
        let (azimuth, elevation) = direction_angles(*image);
        let d_az = (r.azimuth_rad - azimuth + std::f64::consts::PI)
            .rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        let image_error_m = distance(image);
        let phantom = image_error_m > PHANTOM_IMAGE_DISTANCE_M;
        phantoms += usize::from(phantom);
        if !phantom && elevation.abs() <= 60.0_f64.to_radians() {
            worst_azimuth = Some(worst_azimuth.unwrap_or(0.0).max(d_az.abs().to_degrees()));
        }
        matches.push(json!({
            "reflector": i,
            "surface": if phantom { Value::Null } else { json!(name) },
            "image_error_m": image_error_m,
            "azimuth_error_deg": d_az.to_degrees(),
            "elevation_error_deg": (r.elevation_rad - elevation).to_degrees(),
        }));
    }
    (matches, phantoms, worst_azimuth)
}

/// The audio markers of a room model: `reflector:{i}` at each reflection point (grey when not
/// accepted; a reflector without a point keeps its index and gets no node), and
/// `sensor:array`, `sensor:source`.
fn add_audio_markers(
    scene: &mut SceneBuilder,
    reflectors: impl IntoIterator<Item = (bool, Option<[f64; 3]>, Value)>,
    array_m: [f64; 3],
    source_m: [f64; 3],
    marker_m: f64,
) -> Result<(), crate::core::export::glb::GlbError> {
    for (i, (accepted, point, record)) in reflectors.into_iter().enumerate() {
        let Some(point) = point else { continue };
        let colour = if accepted { 0xE8_4A_27 } else { 0x80_80_80 };
        let shape = Shape::Marker { centre_m: point, size_m: marker_m };
        scene.add(
            NodeId::ROOT,
            &format!("reflector:{i}"),
            shape,
            Rgba::from_srgb_hex(colour),
            record,
        )?;
    }
    for (name, at) in [("sensor:array", array_m), ("sensor:source", source_m)] {
        let shape = Shape::Marker { centre_m: at, size_m: 2.0 * marker_m };
        scene.add(
            NodeId::ROOT,
            name,
            shape,
            Rgba::from_srgb_hex(0x3A_7B_D5),
            json!({"position_m": at}),
        )?;
    }
    Ok(())
}

fn model(
    layout: &Layout,
    reflectors: &[Reflector],
    source_m: [f64; 3],
    params: &RoomParams,
) -> Result<Vec<u8>, String> {
    let err = |e: crate::core::export::glb::GlbError| e.to_string();
    let mut scene = SceneBuilder::new();
    for (id, p) in layout.planes.iter().enumerate() {
        let (b, c) = ((p.axis + 1) % 3, (p.axis + 2) % 3);
        let corner = |ub: f64, uc: f64| {
            let mut q = [0.0; 3];
            q[p.axis] = p.min_m[p.axis];
            q[b] = ub;
            q[c] = uc;
            q
        };
        let mut corners = [
            corner(p.min_m[b], p.min_m[c]),
            corner(p.max_m[b], p.min_m[c]),
            corner(p.max_m[b], p.max_m[c]),
            corner(p.min_m[b], p.max_m[c]),
        ];
        let extras = json!({"id": id, "axis": AXES[p.axis], "offset_m": p.offset_m, "normal": p.normal,
                            "confidence": p.confidence, "reflector": p.reflector});
        let (name, colour, double_sided) = match p.boundary {
            Some(side) => {
                // Corners run counter-clockwise about +axis; a + side faces the room from −axis.
                if side.sign() > 0.0 {
                    corners.reverse();
                }
                (format!("boundary:{}", side.as_str()), Rgba::from_srgb_hex(0xB8_C4_D6), false)
            }
            None => (format!("plane:{id}"), Rgba::from_srgb_hex(0xE0_A4_58), true),
        };
        scene
            .add(
                NodeId::ROOT,
                &name,
                Shape::Quad { corners_m: corners, double_sided },
                colour,
                extras,
            )
            .map_err(err)?;
    }
    let mut markers = Vec::with_capacity(reflectors.len());
    for r in reflectors {
        let record = serde_json::to_value(r.record()).map_err(|e| e.to_string())?;
        markers.push((r.accepted, r.point_m, record));
    }
    add_audio_markers(&mut scene, markers, [0.0; 3], source_m, params.marker_m).map_err(err)?;
    scene.to_glb().map_err(err)
}

/// The audio room's `evaluation` block against cases worked out by hand (the API tests judge
/// accuracy from the truth themselves; these judge the evaluator).
#[cfg(test)]
mod evaluation_tests {
    use super::*;
    use crate::core::audio::reflectors::{ElevationSign, Plane};
    use crate::jobs::manifest::TruthBox;

    /// A 5 × 4 × 3 m room around the array; the loudspeaker at (1, 0.5, 0).
    fn truth() -> Truth {
        Truth {
            room: Some(TruthBox {
                min_m: [-2.0, -1.5, -1.2],
                max_m: [3.0, 2.5, 1.8],
                label: None,
                material: None,
            }),
            source_m: Some([1.0, 0.5, 0.0]),
            ..Truth::default()
        }
    }

    /// The truth room with +x 3 cm too far and no floor.
    fn room() -> AudioRoom {
        let at = [-2.0, 3.03, -1.5, 2.5, f64::NAN, 1.8];
        let boundaries = Side::ALL.map(|side| {
            let offset_m = at[side as usize];
            (!offset_m.is_nan()).then_some(Boundary { side, offset_m, reflector: Some(0) })
        });
        AudioRoom { boundaries, object_planes: Vec::new(), ambiguous: Vec::new() }
    }

    fn reflector(image_m: [f64; 3], azimuth_deg: f64, accepted: bool) -> Reflector {
        Reflector {
            toa_s: 0.01,
            azimuth_rad: azimuth_deg.to_radians(),
            elevation_rad: 0.0,
            amplitude: 0.5,
            image_source_m: image_m,
            point_m: None,
            plane: Plane { normal: [1.0, 0.0, 0.0], offset_m: 3.0 },
            accepted,
            reason: None,
            elevation_sign: ElevationSign::Measured,
            explained_by: Vec::new(),
        }
    }

    fn close(v: &Value, want: f64) -> bool {
        v.as_f64().is_some_and(|v| (v - want).abs() < 1e-9)
    }

    #[test]
    fn a_boundary_3_cm_off_and_a_missing_floor() {
        let e = evaluate(&truth(), &room(), &[], [1.0, 0.5, 0.0]).expect("a truth room");
        let b = &e["boundaries"];
        assert!(close(&b["+x"]["error_m"], 0.03), "{b}");
        assert!(close(&b["+x"]["truth_m"], 3.0) && close(&b["+x"]["estimate_m"], 3.03), "{b}");
        for side in ["-x", "-y", "+y", "+z"] {
            assert!(close(&b[side]["error_m"], 0.0), "{side}: {b}");
        }
        assert_eq!((&b["-z"]["estimate_m"], &b["-z"]["error_m"]), (&Value::Null, &Value::Null));
        assert!(close(&b["-z"]["truth_m"], -1.2), "{b}");
        assert_eq!(e["found"], 5);
        assert!(close(&e["max_error_m"], 0.03), "{e}");
        // Size: x 5.03 m for 5 m; y right; z unknown without a floor.
        assert!(close(&e["size_error_m"][0], 0.03) && close(&e["size_error_m"][1], 0.0), "{e}");
        assert_eq!(e["size_error_m"][2], Value::Null);
        assert_eq!((&e["phantoms"], &e["max_azimuth_error_deg"]), (&json!(0), &Value::Null));
    }

    #[test]
    fn a_reflector_no_true_surface_explains_is_a_phantom() {
        // The loudspeaker's image in +x (x = 3) is (5, 0.5, 0): azimuth atan2(5, 0.5) from +y
        // towards +x = 84.29°; reported 1.5° more, 2 cm off. Its image in the floor (z = −1.2)
        // is (1, 0.5, −2.4), 65° below the horizon: its azimuth error (20°) is not counted.
        // (0, 0, 9) is 5.5 m from the nearest image, the ceiling's (1, 0.5, 3.6): a phantom.
        let azimuth_x = 5.0_f64.atan2(0.5).to_degrees();
        let azimuth_floor = 1.0_f64.atan2(0.5).to_degrees();
        let reflectors = [
            reflector([5.02, 0.5, 0.0], azimuth_x + 1.5, true),
            reflector([1.0, 0.5, -2.43], azimuth_floor + 20.0, true),
            reflector([0.0, 0.0, 9.0], 0.0, true),
            reflector([40.0, 0.0, 0.0], 0.0, false),
        ];
        let e = evaluate(&truth(), &room(), &reflectors, [1.0, 0.5, 0.0]).expect("a truth room");
        assert_eq!(e["phantoms"], 1, "{e}");
        assert!(close(&e["max_azimuth_error_deg"], 1.5), "{e}");
        let matches = e["reflectors"].as_array().expect("matches");
        assert_eq!(matches.len(), 3, "the rejected one is not judged: {e}");
        assert_eq!((&matches[0]["surface"], &matches[1]["surface"]), (&json!("+x"), &json!("-z")));
        assert!(close(&matches[0]["image_error_m"], 0.02), "{e}");
        assert!(close(&matches[0]["azimuth_error_deg"], 1.5), "{e}");
        assert!(close(&matches[1]["azimuth_error_deg"], 20.0), "{e}");
        assert_eq!(matches[2]["surface"], Value::Null);
        let far = (1.0_f64 + 0.25 + 5.4 * 5.4).sqrt();
        assert!(close(&matches[2]["image_error_m"], far), "{e}");
    }

    #[test]
    fn a_box_face_explains_its_echo_and_no_truth_room_means_no_evaluation() {
        // A table top at z = −0.4 under the loudspeaker: its image (1, 0.5, −0.8) is no phantom.
        let mut truth = truth();
        truth.boxes.push(TruthBox {
            min_m: [0.5, 0.0, -1.2],
            max_m: [1.5, 1.0, -0.4],
            label: Some("table".into()),
            material: None,
        });
        let reflectors = [reflector([1.0, 0.5, -0.83], 63.43, true)];
        let e = evaluate(&truth, &room(), &reflectors, [1.0, 0.5, 0.0]).expect("a truth room");
        assert_eq!(e["phantoms"], 0, "{e}");
        assert_eq!(e["reflectors"][0]["surface"], "box:0:+z", "{e}");
        assert!(close(&e["reflectors"][0]["image_error_m"], 0.03), "{e}");
        assert!(evaluate(&Truth::default(), &room(), &reflectors, [0.0; 3]).is_none());
    }
}
