//! The `sonar` kind: 3D points of an underwater object from two or more imaging-sonar views
//! (SPEC §3 sonar job, §4 sonar result). Stages: `decode` (PNG/TIFF polar images or ARIS
//! frames), `features` (per view), `associate`, `triangulate` (closest approach of the elevation
//! arcs, then least squares over every view), `export` (result JSON, `model.glb`,
//! `features_view{k}.png`).

use std::io::Cursor;

use nalgebra::Point3;
use serde_json::{Value, json};

use crate::core::export::glb::{NodeId, Rgba, SceneBuilder, Shape};
use crate::core::formats::{ARIS_MEDIA_TYPE, image_header};
use crate::core::sonar::aris::ArisRecording;
use crate::core::sonar::associate::{Correspondence, Sigma};
use crate::core::sonar::evaluate::match_nearest;
use crate::core::sonar::features::{Features, draw_features};
use crate::core::sonar::measure::{
    MeasureError, MeasureObserver, MeasureParams, Measurement, SonarView, measure_observed,
};
use crate::core::sonar::triangulate::TriangulatedPoint;
use crate::core::sonar::{PolarImage, SonarGeometry, Spherical};
use crate::jobs::manifest::sonar::{self as manifest, SonarManifest};
use crate::jobs::manifest::{Truth, parse_typed};
use crate::jobs::pipeline::{JobContext, JobInputs, Pipeline, PipelineError, Upload};
use crate::problem::Problem;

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
        let evaluation =
            m.truth.as_ref().filter(|t| !t.points_m.is_empty()).map(|t| evaluate(t, &points));
        let model = model(&views, &features, &correspondences, &points, m.truth.as_ref())
            .map_err(|e| PipelineError::failed("export", e))?;
        ctx.write_model(model)?;
        ctx.write_result(result_json(&features, &correspondences, &points, evaluation))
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

fn p3(p: &Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn result_json(
    features: &[Features],
    correspondences: &[Correspondence],
    points: &[TriangulatedPoint],
    evaluation: Option<Value>,
) -> Value {
    let features: Vec<Value> = features
        .iter()
        .enumerate()
        .flat_map(|(view, f)| {
            f.features.iter().enumerate().map(move |(id, x)| {
                json!({"view": view, "id": id, "row": x.row, "col": x.col, "range_m": x.range_m, "azimuth_deg": x.azimuth_rad.to_degrees()})
            })
        })
        .collect();
    let correspondences: Vec<Value> =
        correspondences.iter().map(|c| json!({"views": c.views})).collect();
    let points: Vec<Value> = points
        .iter()
        .zip(correspondences.iter())
        .map(|(p, c)| {
            json!({
                "position_m": p3(&p.position_m),
                "views": c["views"].as_array().map(|v| v.iter().filter_map(|x| x.get(0).cloned()).collect::<Vec<_>>()),
                "elevations_deg": p.elevations_rad.iter().map(|e| e.to_degrees()).collect::<Vec<_>>(),
                "residual_m": p.residual_m,
                "initial_m": p3(&p.initial_m),
                "arc_distance_m": p.arc_distance_m,
            })
        })
        .collect();
    json!({"features": features, "correspondences": correspondences, "points": points, "evaluation": evaluation})
}

/// An estimate farther than this from a truth point does not measure it, metres: about the
/// paper's worst vertex error (27 mm), a quarter of the prism's 110 mm side.
const EVALUATION_RADIUS_M: f64 = 0.03;

/// Each truth point matched to its nearest estimate within [`EVALUATION_RADIUS_M`] (each
/// estimate used once, closest pairs first): error per point, RMSE over the matched, and how
/// many were missed or extra.
fn evaluate(truth: &Truth, points: &[TriangulatedPoint]) -> Value {
    let truth_points: Vec<Point3<f64>> = truth.points_m.iter().map(|p| Point3::from(*p)).collect();
    let estimates: Vec<Point3<f64>> = points.iter().map(|p| p.position_m).collect();
    let truth_used = match_nearest(&truth_points, &estimates, EVALUATION_RADIUS_M);
    let rows: Vec<Value> = truth
        .points_m
        .iter()
        .zip(&truth_used)
        .enumerate()
        .map(|(t, (tp, m))| match m {
            Some((e, d)) => json!({"truth": t, "truth_m": tp, "point": e, "estimate_m": p3(&points[*e].position_m), "error_m": d}),
            None => json!({"truth": t, "truth_m": tp, "point": null, "estimate_m": null, "error_m": null}),
        })
        .collect();
    let errors: Vec<f64> = truth_used.iter().flatten().map(|(_, d)| *d).collect();
    let rmse = (!errors.is_empty())
        .then(|| (errors.iter().map(|d| d * d).sum::<f64>() / errors.len() as f64).sqrt());
    json!({
        "points": rows,
        "rmse_m": rmse,
        "matched": errors.len(),
        "missed": truth.points_m.len() - errors.len(),
        "extra": points.len() - errors.len(),
    })
}

fn model(
    views: &[SonarView],
    features: &[Features],
    correspondences: &[Correspondence],
    points: &[TriangulatedPoint],
    truth: Option<&Truth>,
) -> Result<Vec<u8>, String> {
    let err = |e: crate::core::export::glb::GlbError| e.to_string();
    let mut scene = SceneBuilder::new();
    let point_colour = Rgba::from_srgb_hex(0xE8_4A_27);
    for (i, p) in points.iter().enumerate() {
        let extras = json!({"position_m": p3(&p.position_m), "residual_m": p.residual_m,
                            "elevations_deg": p.elevations_rad.iter().map(|e| e.to_degrees()).collect::<Vec<_>>(),
                            "views": correspondences[i].views});
        scene
            .add(
                NodeId::ROOT,
                &format!("point:{i}"),
                Shape::Marker { centre_m: p3(&p.position_m), size_m: 0.008 },
                point_colour,
                extras,
            )
            .map_err(err)?;
    }
    // Object edges: two features joined by a segment in one view whose correspondences both
    // became points.
    let mut edges: Vec<[usize; 2]> = Vec::new();
    for (view, f) in features.iter().enumerate() {
        for [a, b] in &f.edges {
            let find = |feature: usize| {
                correspondences.iter().position(|c| c.views.contains(&(view, feature)))
            };
            if let (Some(pa), Some(pb)) = (find(*a), find(*b)) {
                let edge = [pa.min(pb), pa.max(pb)];
                if pa != pb && !edges.contains(&edge) {
                    edges.push(edge);
                }
            }
        }
    }
    if !edges.is_empty() {
        let segments: Vec<[[f64; 3]; 2]> = edges
            .iter()
            .map(|[a, b]| [p3(&points[*a].position_m), p3(&points[*b].position_m)])
            .collect();
        scene
            .add(
                NodeId::ROOT,
                "edges:object",
                Shape::Lines { segments_m: segments },
                Rgba::from_srgb_hex(0xF2_C1_4E),
                json!({"edges": edges}),
            )
            .map_err(err)?;
    }
    for (k, v) in views.iter().enumerate() {
        let g = &v.geometry;
        let (az0, az1) = g.azimuth_limits_rad();
        let half = g.elevation_fov_rad / 2.0;
        let corner = |az: f64, el: f64| {
            p3(&v.pose.to_world(
                &Spherical { range_m: g.range_max_m, azimuth_rad: az, elevation_rad: el }
                    .to_point(),
            ))
        };
        let corners =
            [corner(az0, -half), corner(az1, -half), corner(az1, half), corner(az0, half)];
        let extras = json!({"view": k, "position_m": p3(&Point3::from(v.pose.position_m())), "range_min_m": g.range_min_m, "range_max_m": g.range_max_m,
                            "azimuth_fov_deg": (az1 - az0).to_degrees(), "elevation_fov_deg": g.elevation_fov_rad.to_degrees()});
        scene
            .add(
                NodeId::ROOT,
                &format!("sensor:view{k}"),
                Shape::frustum(p3(&Point3::from(v.pose.position_m())), corners),
                Rgba::from_srgb_hex(0x3A_7B_D5),
                extras,
            )
            .map_err(err)?;
    }
    if let Some(t) = truth {
        for (i, p) in t.points_m.iter().enumerate() {
            scene
                .add(
                    NodeId::ROOT,
                    &format!("truth:point:{i}"),
                    Shape::Marker { centre_m: *p, size_m: 0.006 },
                    Rgba::from_srgb_hex(0x2E_B8_5C).with_alpha(0.6),
                    json!({"truth_m": p}),
                )
                .map_err(err)?;
        }
    }
    scene.to_glb().map_err(err)
}

/// The `evaluation` block against cases worked out by hand (the API tests judge accuracy from
/// the truth themselves; these judge the evaluator).
#[cfg(test)]
mod evaluation_tests {
    use super::*;

    fn point(x: f64, y: f64, z: f64) -> TriangulatedPoint {
        TriangulatedPoint {
            position_m: Point3::new(x, y, z),
            initial_m: Point3::new(x, y, z),
            arc_distance_m: 0.0,
            elevations_rad: vec![0.0, 0.0],
            view_residuals_m: vec![0.0, 0.0],
            residual_m: 0.0,
            iterations: 0,
        }
    }

    /// Three corners of a triangle, 0.1 m sides along x and y.
    fn truth() -> Truth {
        Truth {
            points_m: vec![[1.0, 0.0, 0.5], [1.1, 0.0, 0.5], [1.0, 0.1, 0.5]],
            ..Truth::default()
        }
    }

    fn close(v: &Value, want: f64) -> bool {
        v.as_f64().is_some_and(|v| (v - want).abs() < 1e-12)
    }

    #[test]
    fn a_point_5_mm_off_is_5_mm_off() {
        let points = [point(1.0, 0.0, 0.505), point(1.1, 0.0, 0.5), point(1.0, 0.1, 0.5)];
        let e = evaluate(&truth(), &points);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(3), &json!(0), &json!(0)));
        assert!(close(&e["points"][0]["error_m"], 0.005), "{e}");
        assert!(close(&e["points"][1]["error_m"], 0.0) && close(&e["points"][2]["error_m"], 0.0));
        // RMSE over three points, one 5 mm off: 5 / √3 mm.
        assert!(close(&e["rmse_m"], 0.005 / 3.0_f64.sqrt()), "{e}");
        assert_eq!(e["points"][0]["truth_m"], json!([1.0, 0.0, 0.5]));
        assert_eq!(e["points"][0]["estimate_m"], json!([1.0, 0.0, 0.505]));
    }

    #[test]
    fn a_missed_vertex_and_a_spurious_point() {
        // The third corner not measured; a point 0.3 m away from everything (a ghost pair).
        let points = [point(1.103, 0.004, 0.5), point(1.4, 0.3, 0.2), point(1.0, 0.0, 0.5)];
        let e = evaluate(&truth(), &points);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(2), &json!(1), &json!(1)));
        assert_eq!((&e["points"][0]["point"], &e["points"][1]["point"]), (&json!(2), &json!(0)));
        assert!(close(&e["points"][0]["error_m"], 0.0), "{e}");
        assert!(close(&e["points"][1]["error_m"], 0.005), "3-4-5 mm: {e}");
        assert_eq!(e["points"][2]["point"], Value::Null);
        assert_eq!(e["points"][2]["error_m"], Value::Null);
        // RMSE over the two matched only: √((0² + 5²) / 2) mm.
        assert!(close(&e["rmse_m"], 0.005 / 2.0_f64.sqrt()), "{e}");
    }

    #[test]
    fn an_estimate_past_the_radius_measures_nothing_and_one_estimate_serves_one_corner() {
        // 31 mm from the first corner: beyond the 30 mm radius.
        let e = evaluate(&truth(), &[point(1.0, -0.031, 0.5)]);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(0), &json!(3), &json!(1)));
        assert_eq!(e["rmse_m"], Value::Null);
        // 2 mm from the first corner, 98 mm from the second: only the first is measured.
        let e = evaluate(&truth(), &[point(1.002, 0.0, 0.5)]);
        assert_eq!((&e["matched"], &e["missed"]), (&json!(1), &json!(2)));
        assert!(close(&e["points"][0]["error_m"], 0.002), "{e}");
        // Two estimates near one corner: the closer is its match, the other is extra.
        let e = evaluate(&truth(), &[point(1.0, 0.0, 0.51), point(1.0, 0.0, 0.502)]);
        assert_eq!(e["points"][0]["point"], json!(1));
        assert_eq!((&e["matched"], &e["extra"]), (&json!(1), &json!(1)));
        // No estimate at all.
        let e = evaluate(&truth(), &[]);
        assert_eq!((&e["matched"], &e["missed"], &e["extra"]), (&json!(0), &json!(3), &json!(0)));
    }
}
