//! The `room` kind (SPEC §3 room job, §4 room result): a room from a vertical stereo pair of
//! 360° images, from microphone-array impulse responses, or from both fused. A job's path reads
//! forward through this folder:
//!
//! 1. the manifest's types and their checks against the uploaded parts ([`manifest`]);
//! 2. the stages: [`vision`] (the layout paper §3.2–3.5: alignment, disparity, depth, segments,
//!    planes, room box and cuboids, labels and materials) and/or [`audio`] (the audio-visual
//!    paper §3.3–3.4: impulse responses → reflectors → the audio room), and for both halves
//!    [`fuse`] (the audio half run in the vision room frame, then fused with the vision model by
//!    [`crate::core::fusion`]);
//! 3. the result JSON ([`result`]), with its evaluation against the truth when given
//!    ([`evaluation`]);
//! 4. the model, `model.glb` ([`model`]), and the floor plan, `floor_plan.png` ([`floor_plan`]),
//!    drawn from the result JSON.
//!
//! In an audio-only job the room frame's origin is the array centre (SPEC §3) and its axes are
//! the array's, which the lab aligns with the walls — or, when `array_rotation` is given
//! (room_from_array), the array's axes turned by it, and `source_position_m` is read in those
//! room axes. A vision or combined job's room frame has its origin at the top camera. The
//! result's `fusion` block says what happened on each side and to each reflection point, and
//! `evaluation.table` lays the errors out like the paper's Table 3.

mod audio;
mod evaluation;
pub mod floor_plan;
mod fuse;
pub mod manifest;
mod model;
mod result;
pub mod vision;

use crate::core::audio::beamformer::{AnalysisWindow, BeamformerParams, RenderParams};
use crate::core::audio::deconvolve::DeconvolutionMethod;
use crate::core::audio::echoes::EchoParams;
use crate::core::audio::filter::HighPassParams;
use crate::core::audio::labelling::LabellingParams;
use crate::core::audio::peaks::PeakParams;
use crate::core::audio::reflectors::ReflectorParams;
use crate::core::fusion::sides::FusionParams;
use crate::jobs::pipeline::{JobContext, JobInputs, Pipeline, PipelineError, Upload};
use crate::kinds::validate::parse_typed;
use crate::problem::Problem;
use manifest::RoomManifest;
use result::Layout;
use vision::VisionParams;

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
    /// Microphones spread over the room: each channel's echoes and their labelling.
    pub echoes: EchoParams,
    pub labelling: LabellingParams,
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
            echoes: EchoParams::default(),
            labelling: LabellingParams::default(),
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
        // A window the manifest sets is fixed, and taken to hold the room's first-order echoes
        // (a wall the fit finds late in it needs no multiple to confirm it); by default the
        // window follows the response.
        if let (Some(ms), AnalysisWindow::FollowResponse { before_s, onset_fraction, .. }) =
            (m.options.audio_window_ms, params.beamformer.window)
        {
            params.beamformer.window =
                AnalysisWindow::AfterDirectSound { before_s, after_s: ms * 1e-3, onset_fraction };
            params.reflectors.confirm_late_walls = false;
            params.echoes.window_s = ms * 1e-3;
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
        let truth = m.truth.as_ref();
        match (&m.vision, &m.audio) {
            (Some(vision), None) => {
                ctx.plan(&vision::STAGES);
                let seen = vision::run(vision, inputs, ctx, &vision_params)?;
                ctx.stage("export")?;
                let result = seen.result_json(truth);
                ctx.write_model(model::vision(&seen, &result, &vision_params)?)?;
                write_floor_plan(ctx, &result)?;
                ctx.write_result(result)
            }
            (Some(vision), Some(audio)) => {
                let mut plan: Vec<(&str, f64)> =
                    vision::STAGES.iter().copied().filter(|(s, _)| *s != "export").collect();
                plan.extend(audio_stages(audio::first_stage(inputs), audio.array.method()));
                ctx.plan(&plan);
                let mut seen = vision::run(vision, inputs, ctx, &vision_params)?;
                let heard = fuse::hear_in_vision_room(audio, &seen, inputs, ctx, &params)?;
                ctx.stage("export")?;
                fuse::fuse(&mut seen, &heard, &params, &vision_params);
                let result = result::fused(&seen, &heard, truth);
                ctx.write_model(model::fused(&seen, &result, &heard, &params, &vision_params)?)?;
                write_floor_plan(ctx, &result)?;
                ctx.write_result(result)
            }
            (None, Some(audio)) => {
                ctx.plan(&audio_stages(audio::first_stage(inputs), audio.array.method()));
                // Computed about the array centre; moved into the manifest's frame when the
                // microphones were given in it.
                let centre = audio.array.room_centre_m().unwrap_or([0.0; 3]);
                let given = audio.source_position_m.unwrap_or([0.0; 3]);
                let about_centre = [0, 1, 2].map(|a| given[a] - centre[a]);
                let room_from_array = audio::room_from_array(audio)?;
                let heard = audio::run(
                    audio,
                    about_centre,
                    audio.array_height_m,
                    &room_from_array,
                    inputs,
                    ctx,
                    &params,
                )?;
                ctx.stage("export")?;
                let heard = heard.translated(centre);
                let (room, reflectors) = (&heard.room, &heard.reflectors);
                let layout = Layout::new(room, reflectors, centre, &params);
                let evaluation =
                    truth.and_then(|t| evaluation::audio(t, room, reflectors, given, centre));
                ctx.write_model(model::audio(&layout, reflectors, given, centre, &params)?)?;
                let result = result::audio(&layout, &heard, given, centre, evaluation);
                write_floor_plan(ctx, &result)?;
                ctx.write_result(result)
            }
            (None, None) => {
                Err(PipelineError::failed("validate", "the manifest has neither vision nor audio"))
            }
        }
    }
}

/// `floor_plan.png`: the result seen from above ([`floor_plan`]).
fn write_floor_plan(ctx: &JobContext<'_>, result: &serde_json::Value) -> Result<(), PipelineError> {
    let png = floor_plan::render(result).map_err(|e| PipelineError::failed("export", e))?;
    ctx.artifact("floor_plan.png", "image/png", png)
}

fn audio_stages(first: &'static str, method: manifest::AudioMethod) -> Vec<(&'static str, f64)> {
    match method {
        manifest::AudioMethod::Beamformer => vec![
            (first, 1.0),
            ("preprocess", 1.0),
            ("beamform", 6.0),
            ("peaks", 2.0),
            ("reflectors", 1.0),
            ("export", 1.0),
        ],
        manifest::AudioMethod::EchoLabelling => vec![
            (first, 1.0),
            ("preprocess", 1.0),
            ("peaks", 1.0),
            ("echo_labelling", 2.0),
            ("reflectors", 1.0),
            ("export", 1.0),
        ],
    }
}
