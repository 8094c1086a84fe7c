//! The whole sonar measurement on decoded frames: features of every view, association across
//! views, one triangulated 3D point per correspondence. Pure; the job pipeline calls it (or the
//! three stages separately, to report progress between them) and turns the result into JSON, the
//! `.glb` and the `features_view{k}.png` artifacts.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::associate::{AssociationError, AssociationParams, Correspondence, ViewObservation, associate};
use super::features::{FeatureError, FeatureParams, Features, extract_features};
use super::geometry::{PolarImage, SonarGeometry};
use super::triangulate::{TriangulatedPoint, TriangulationError, TriangulationParams, triangulate};
use crate::core::geometry::Pose;

/// One decoded frame with its sensor geometry and pose.
#[derive(Debug, Clone, PartialEq)]
pub struct SonarView {
    pub image: PolarImage,
    pub geometry: SonarGeometry,
    pub pose: Pose,
}

/// Tunables of every stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeasureParams {
    pub features: FeatureParams,
    pub association: AssociationParams,
    pub triangulation: TriangulationParams,
}

/// What [`measure`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Per view, in input order.
    pub features: Vec<Features>,
    pub correspondences: Vec<Correspondence>,
    /// One per correspondence, same order.
    pub points: Vec<TriangulatedPoint>,
    /// Wall time of the stages `features`, `associate`, `triangulate`, milliseconds.
    pub timings_ms: Vec<(&'static str, f64)>,
}

/// Why a measurement failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasureError {
    #[error("view {view}: {source}")]
    Features { view: usize, source: FeatureError },
    #[error(transparent)]
    Association(#[from] AssociationError),
    #[error("correspondence {index}: {source}")]
    Triangulation { index: usize, source: TriangulationError },
}

/// Features, correspondences and 3D points from two or more views.
///
/// # Errors
/// [`MeasureError::Features`] when a frame does not match its geometry,
/// [`MeasureError::Association`] for fewer than two views or an unusable view,
/// [`MeasureError::Triangulation`] for non-finite measurements.
pub fn measure(views: &[SonarView], params: &MeasureParams) -> Result<Measurement, MeasureError> {
    let mut timings_ms = Vec::new();
    let clock = Instant::now();
    let features: Vec<Features> = views
        .par_iter()
        .enumerate()
        .map(|(view, v)| {
            extract_features(&v.image, &v.geometry, &params.features)
                .map_err(|source| MeasureError::Features { view, source })
        })
        .collect::<Result<_, _>>()?;
    timings_ms.push(("features", clock.elapsed().as_secs_f64() * 1e3));

    let clock = Instant::now();
    let observations: Vec<ViewObservation> = views
        .iter()
        .zip(&features)
        .map(|(v, f)| ViewObservation { geometry: v.geometry.clone(), pose: v.pose, features: f.features.clone() })
        .collect();
    let correspondences = associate(&observations, &params.association)?;
    timings_ms.push(("associate", clock.elapsed().as_secs_f64() * 1e3));

    let clock = Instant::now();
    let points = correspondences
        .iter()
        .enumerate()
        .map(|(index, c)| {
            triangulate(&observations, c, &params.triangulation)
                .map_err(|source| MeasureError::Triangulation { index, source })
        })
        .collect::<Result<Vec<_>, _>>()?;
    timings_ms.push(("triangulate", clock.elapsed().as_secs_f64() * 1e3));
    Ok(Measurement { features, correspondences, points, timings_ms })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sonar::Spherical;
    use crate::core::sonar::triangulate::look_at;
    use nalgebra::Point3;

    /// A crude stand-in for the simulator: the prism's top triangle drawn as a filled,
    /// anti-aliased polygon between the projections of its three vertices. Enough to exercise the
    /// chain end to end; the real renderer lives in `synth`.
    fn render(g: &SonarGeometry, pose: &Pose, vertices: &[Point3<f64>]) -> PolarImage {
        let px: Vec<(f64, f64)> = vertices
            .iter()
            .map(|p| {
                let s = Spherical::from_point(&pose.to_sensor(p));
                (g.row_of_range(s.range_m), g.col_of_azimuth(s.azimuth_rad))
            })
            .collect();
        let mut img = PolarImage::zeros(g.rows, g.beams());
        let inside = |r: f64, c: f64| {
            let mut sign = 0.0;
            for k in 0..px.len() {
                let (a, b) = (px[k], px[(k + 1) % px.len()]);
                let cross = (b.0 - a.0) * (c - a.1) - (b.1 - a.1) * (r - a.0);
                if sign == 0.0 {
                    sign = cross.signum();
                } else if cross * sign < 0.0 {
                    return false;
                }
            }
            true
        };
        for r in 0..g.rows {
            for c in 0..g.beams() {
                let mut hits = 0;
                for i in 0..6 {
                    for j in 0..6 {
                        let (rr, cc) = (r as f64 - 0.5 + (i as f64 + 0.5) / 6.0, c as f64 - 0.5 + (j as f64 + 0.5) / 6.0);
                        hits += usize::from(inside(rr, cc));
                    }
                }
                img.set(r, c, 0.85 * hits as f32 / 36.0);
            }
        }
        img
    }

    #[test]
    fn prism_top_is_measured_end_to_end_from_two_and_three_views() {
        // ARIS Explorer 3000-like fan at 1.35 m; the paper's 110 mm triangle.
        let g = SonarGeometry::uniform(0.7, 2.2, 400, 128, 30f64.to_radians(), 14f64.to_radians());
        let r = 0.11 / 3f64.sqrt();
        let tops: Vec<Point3<f64>> = (0..3)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * f64::from(k) / 3.0 + 0.4;
                Point3::new(r * a.cos(), r * a.sin(), 0.0)
            })
            .collect();
        let o = Point3::origin();
        let poses = [
            look_at([0.0, -1.25, 0.5], o, 0.0),
            look_at([1.1, -0.5, 0.5], o, 50.0),
            look_at([-0.9, 0.8, 0.6], o, -40.0),
        ];
        for n in [2usize, 3] {
            let views: Vec<SonarView> = poses[..n]
                .iter()
                .map(|pose| SonarView { image: render(&g, pose, &tops), geometry: g.clone(), pose: *pose })
                .collect();
            let m = measure(&views, &MeasureParams::default()).expect("valid views");
            for (v, f) in m.features.iter().enumerate() {
                assert_eq!(f.features.len(), 3, "view {v}: {:?}", f.features);
                for t in &tops {
                    let s = Spherical::from_point(&poses[v].to_sensor(t));
                    let (r, c) = (g.row_of_range(s.range_m), g.col_of_azimuth(s.azimuth_rad));
                    let d = f.features.iter().map(|q| (q.row - r).hypot(q.col - c)).fold(f64::INFINITY, f64::min);
                    eprintln!("view {v} vertex at ({r:.2}, {c:.2}) el {:.2}°: feature off by {d:.3} px", s.elevation_rad.to_degrees());
                }
            }
            for p in &m.points { eprintln!("{:?} {:?} res {:.2e}", p.position_m, p.elevations_rad, p.residual_m); }
            assert_eq!(m.points.len(), 3, "{n} views: {:?}", m.correspondences);
            let mut sum = 0.0;
            for p in &m.points {
                let err = tops.iter().map(|t| (t - p.position_m).norm()).fold(f64::INFINITY, f64::min);
                sum += err * err;
                assert!(p.elevations_rad.iter().all(|e| e.abs() <= g.elevation_fov_rad / 2.0));
            }
            let rmse = (sum / 3.0).sqrt();
            eprintln!("{n} views, rendered triangle: vertex RMSE {:.2} mm", rmse * 1e3);
            assert!(rmse < 0.004, "{n} views: RMSE {rmse}");
            assert!(m.correspondences.iter().all(|c| c.views.len() == n));
        }
    }
}
