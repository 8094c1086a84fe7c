//! The `sonar` kind: 3D points of an underwater object from two or more imaging-sonar views
//! (SPEC §3 sonar job, §4 sonar result). Stages: `decode` (PNG/TIFF polar images or ARIS
//! frames), `features` (per view), `associate`, `triangulate` (closest approach of the elevation
//! arcs, then least squares over every view), `export` (result JSON, `model.glb`,
//! `features_view{k}.png`).
//!
//! A job's path reads forward: the manifest and its checks ([`manifest`]), the frames decoded
//! here, the measurement ([`crate::core::sonar::measure`]), the result JSON ([`result`]) with its
//! evaluation against the truth when given ([`evaluation`]), and the model ([`model`]).

use std::io::Cursor;

use nalgebra::Point3;

use crate::core::formats::{ARIS_MEDIA_TYPE, image_header};
use crate::core::sonar::aris::ArisRecording;
use crate::core::sonar::associate::Sigma;
use crate::core::sonar::features::{Features, draw_features};
use crate::core::sonar::measure::{
    MeasureError, MeasureObserver, MeasureParams, Measurement, SonarView, measure_observed,
};
use crate::core::sonar::{PolarImage, SonarGeometry};
use crate::jobs::pipeline::{JobContext, JobInputs, Pipeline, PipelineError, Upload};
use crate::kinds::validate::parse_typed;
use crate::problem::Problem;
use manifest::SonarManifest;

mod evaluation;
pub mod manifest;
mod model;
mod result;

pub struct SonarPipeline;

impl Pipeline for SonarPipeline {
    fn kind(&self) -> &'static str {
        "sonar"
    }

    fn validate(&self, upload: &Upload<'_>) -> Result<(), Problem> {
        manifest::validate(upload).map(|_| ())
    }

    fn run(&self, inputs: &JobInputs, ctx: &JobContext<'_>) -> Result<(), PipelineError> {
        let m: SonarManifest = parse_typed(&inputs.manifest).map_err(PipelineError::Failed)?;
        let mut params = MeasureParams::default();
        if let Some(value) = m.options.sigma_m {
            params.association.sigma = Sigma::Metres { value };
        }
        ctx.plan(&[
            ("decode", 1.0),
            ("features", 4.0),
            ("associate", 1.0),
            ("triangulate", 1.0),
            ("export", 1.0),
        ]);

        ctx.stage("decode")?;
        let views = decode_views(&m, inputs)?;

        let Measurement { features, correspondences, points, .. } =
            measure_observed(&views, &params, &mut JobObserver { ctx })?;

        ctx.stage("export")?;
        let evaluation = m
            .truth
            .as_ref()
            .filter(|t| !t.points_m.is_empty())
            .map(|t| evaluation::evaluate(t, &points));
        let model = model::model(&views, &features, &correspondences, &points, m.truth.as_ref())
            .map_err(|e| PipelineError::failed("export", e))?;
        ctx.write_model(model)?;
        ctx.write_result(result::result_json(&features, &correspondences, &points, evaluation))
    }
}

/// Reports the measurement's stages to the job, and writes each view's features overlay as
/// soon as it is found.
struct JobObserver<'a, 'b> {
    ctx: &'a JobContext<'b>,
}

impl MeasureObserver for JobObserver<'_, '_> {
    type Error = PipelineError;

    fn stage(&mut self, name: &'static str) -> Result<(), PipelineError> {
        self.ctx.stage(name)
    }

    fn features(
        &mut self,
        index: usize,
        of: usize,
        view: &SonarView,
        found: &Features,
    ) -> Result<(), PipelineError> {
        let overlay = draw_features(&view.image, found, overlay_scale(&view.image));
        self.ctx.artifact(
            &format!("features_view{index}.png"),
            "image/png",
            png(&overlay, "features")?,
        )?;
        self.ctx.progress((index + 1) as f64 / of.max(1) as f64)
    }
}

impl From<MeasureError> for PipelineError {
    fn from(e: MeasureError) -> Self {
        let stage = match e {
            MeasureError::Features { .. } => "features",
            MeasureError::Association(_) => "associate",
            MeasureError::Triangulation { .. } => "triangulate",
        };
        PipelineError::failed(stage, e.to_string())
    }
}

fn overlay_scale(image: &PolarImage) -> u32 {
    // Narrow fans (few beams) are hard to see at one pixel per beam.
    if image.cols < 256 { (512 / image.cols.max(1)).clamp(1, 4) as u32 } else { 1 }
}

fn png(image: &image::RgbImage, stage: &str) -> Result<Vec<u8>, PipelineError> {
    let mut out = Cursor::new(Vec::new());
    image
        .write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| PipelineError::failed(stage, format!("encoding PNG: {e}")))?;
    Ok(out.into_inner())
}

fn decode_views(m: &SonarManifest, inputs: &JobInputs) -> Result<Vec<SonarView>, PipelineError> {
    let frames: Vec<_> = inputs.files_named("frame").collect();
    let deg = f64::to_radians;
    let mut views = Vec::with_capacity(m.views.len());
    for (k, spec) in m.views.iter().enumerate() {
        let pose = spec
            .pose
            .to_pose(&format!("/views/{k}/pose"))
            .map_err(|e| PipelineError::failed("decode", format!("{}: {}", e.field, e.message)))?;
        let file = frames.get(spec.frame).ok_or_else(|| {
            PipelineError::failed("decode", format!("view {k}: frame {} is missing", spec.frame))
        })?;
        let (image, mut geometry) = if file.media_type == ARIS_MEDIA_TYPE {
            let rec = ArisRecording::parse(&file.data).map_err(|e| {
                PipelineError::failed("decode", format!("frame[{}]: {e}", spec.frame))
            })?;
            rec.frame(spec.aris_frame_index.unwrap_or(0) as usize).map_err(|e| {
                PipelineError::failed("decode", format!("frame[{}]: {e}", spec.frame))
            })?
        } else {
            let grey = image_header::decode_luma16(&file.data, u64::MAX).map_err(|e| {
                PipelineError::failed("decode", format!("frame[{}]: {e}", spec.frame))
            })?;
            let (cols, rows) = (grey.width() as usize, grey.height() as usize);
            let image = PolarImage {
                rows,
                cols,
                data: grey.into_raw().into_iter().map(|v| f32::from(v) / 65535.0).collect(),
            };
            let s = &m.sensor;
            let (lo, hi) = (s.range_min_m.unwrap_or(0.0), s.range_max_m.unwrap_or(1.0));
            let elevation = deg(s.elevation_fov_deg.unwrap_or(14.0));
            let geometry = match &s.beam_azimuths_deg {
                Some(az) => SonarGeometry {
                    range_min_m: lo,
                    range_max_m: hi,
                    rows,
                    beam_azimuths_rad: az.iter().map(|a| deg(*a)).collect(),
                    elevation_fov_rad: elevation,
                },
                None => SonarGeometry::uniform(
                    lo,
                    hi,
                    rows,
                    cols,
                    deg(s.azimuth_fov_deg.unwrap_or(30.0)),
                    elevation,
                ),
            };
            (image, geometry)
        };
        if let Some(e) = m.sensor.elevation_fov_deg {
            geometry.elevation_fov_rad = deg(e);
        }
        views.push(SonarView { image, geometry, pose });
    }
    Ok(views)
}

pub(crate) fn p3(p: &Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}
