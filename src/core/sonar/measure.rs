//! The whole sonar measurement on decoded frames: features of every view, association across
//! views (two-view pairs that a third view's dark frame contradicts dropped), one triangulated
//! 3D point per correspondence. Pure; the job pipeline calls it with an observer (its stages,
//! progress and the `features_view{k}.png` artifacts) and turns the result into JSON and the
//! `.glb`; the accuracy bench calls it as it is.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::associate::{
    AssociationError, AssociationParams, Correspondence, ViewObservation, associate,
};
use super::features::{FeatureError, FeatureParams, Features, extract_features_seen_from};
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeasureParams {
    pub features: FeatureParams,
    pub association: AssociationParams,
    pub triangulation: TriangulationParams,
    /// With three or more views, a two-view correspondence is dropped when its point projects
    /// into another view's fan where that frame is dark: the mean of the 5 × 3 pixels (range ×
    /// beams) around it below this fraction of the view's ROI threshold at that range. That
    /// view would have seen a surface there. A point hidden behind the object's own faces
    /// projects into its image, or behind it into its acoustic shadow — dark, but a nearer
    /// return in the same beams (ROI pixels at a smaller range) explains it — and is kept, and
    /// so is one on a face lit at grazing incidence. `None`: kept always.
    pub dark_pair_fraction: Option<f32>,
}

impl Default for MeasureParams {
    fn default() -> Self {
        Self {
            features: FeatureParams::default(),
            association: AssociationParams::default(),
            triangulation: TriangulationParams::default(),
            dark_pair_fraction: Some(0.3),
        }
    }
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

/// What association and triangulation see of each view: its geometry, pose and features.
pub fn observations(views: &[SonarView], features: &[Features]) -> Vec<ViewObservation> {
    views
        .iter()
        .zip(features)
        .map(|(v, f)| ViewObservation {
            geometry: v.geometry.clone(),
            pose: v.pose,
            features: f.features.clone(),
        })
        .collect()
}

/// What [`measure_observed`] tells its caller as it goes (the job pipeline: stage, progress,
/// the `features_view{k}.png` artifacts); an `Err` from either hook stops the measurement.
pub trait MeasureObserver {
    type Error: From<MeasureError>;
    /// A stage begins: `features`, `associate`, then `triangulate`.
    fn stage(&mut self, _name: &'static str) -> Result<(), Self::Error> {
        Ok(())
    }
    /// The features of view `index` (of `of`) are found; called in view order.
    fn features(
        &mut self,
        _index: usize,
        _of: usize,
        _view: &SonarView,
        _found: &Features,
    ) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Observes nothing.
struct Unobserved;

impl MeasureObserver for Unobserved {
    type Error = MeasureError;
}

/// Features, correspondences and 3D points from two or more views.
///
/// # Errors
/// [`MeasureError::Features`] when a frame does not match its geometry,
/// [`MeasureError::Association`] for fewer than two views or an unusable view,
/// [`MeasureError::Triangulation`] for non-finite measurements.
pub fn measure(views: &[SonarView], params: &MeasureParams) -> Result<Measurement, MeasureError> {
    measure_observed(views, params, &mut Unobserved)
}

/// [`measure`], telling `observer` of each stage and each view's features.
///
/// # Errors
/// As [`measure`], converted, or the observer's own.
pub fn measure_observed<O: MeasureObserver>(
    views: &[SonarView],
    params: &MeasureParams,
    observer: &mut O,
) -> Result<Measurement, O::Error> {
    let mut timings_ms = Vec::new();
    observer.stage("features")?;
    let clock = Instant::now();
    let features: Vec<Features> = views
        .par_iter()
        .enumerate()
        .map(|(view, v)| {
            extract_features_seen_from(
                &v.image,
                &v.geometry,
                Some(&v.pose.rotation()),
                &params.features,
            )
            .map_err(|source| MeasureError::Features { view, source })
        })
        .collect::<Result<_, _>>()?;
    timings_ms.push(("features", clock.elapsed().as_secs_f64() * 1e3));
    for (k, (v, f)) in views.iter().zip(&features).enumerate() {
        observer.features(k, views.len(), v, f)?;
    }

    observer.stage("associate")?;
    let clock = Instant::now();
    let observations = observations(views, &features);
    let mut correspondences =
        associate(&observations, &params.association).map_err(MeasureError::from)?;
    drop_dark_pairs(views, &features, &observations, &mut correspondences, params);
    timings_ms.push(("associate", clock.elapsed().as_secs_f64() * 1e3));

    observer.stage("triangulate")?;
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

/// With three or more views and [`MeasureParams::dark_pair_fraction`] set, drops the two-view
/// correspondences whose point projects into a dark part of another view's fan (see there).
pub fn drop_dark_pairs(
    views: &[SonarView],
    features: &[Features],
    observations: &[ViewObservation],
    correspondences: &mut Vec<Correspondence>,
    params: &MeasureParams,
) {
    let Some(fraction) = params.dark_pair_fraction else { return };
    if views.len() < 3 {
        return;
    }
    correspondences.retain(|c| {
        c.views.len() >= 3
            || triangulate(observations, c, &params.triangulation).is_ok_and(|p| {
                !views.iter().zip(features).enumerate().any(|(k, (v, f))| {
                    !c.views.iter().any(|&(cv, _)| cv == k)
                        && is_dark_at(v, f, &p.position_m, fraction)
                })
            })
    });
}

/// Whether `p_in_world` lies inside `view`'s fan where its frame is darker than `fraction` of
/// its row's ROI threshold (mean over 5 range bins × 3 beams around it) and not in the shadow
/// of a nearer return (no ROI pixel in those beams more than 2 range bins nearer).
fn is_dark_at(
    view: &SonarView,
    found: &Features,
    p_in_world: &nalgebra::Point3<f64>,
    fraction: f32,
) -> bool {
    let p = view.pose.to_sensor(p_in_world);
    let image = &view.image;
    if !view.geometry.contains(&p) || image.data.len() != image.rows * image.cols {
        return false;
    }
    let s = super::geometry::Spherical::from_point(&p);
    let (row, col) = (
        view.geometry.row_of_range(s.range_m).round() as isize,
        view.geometry.col_of_azimuth(s.azimuth_rad).round() as isize,
    );
    let (mut sum, mut n) = (0.0f32, 0.0f32);
    for r in (row - 2..=row + 2).filter(|&r| r >= 0 && (r as usize) < image.rows) {
        for c in (col - 1..=col + 1).filter(|&c| c >= 0 && (c as usize) < image.cols) {
            sum += image.get(r as usize, c as usize);
            n += 1.0;
        }
    }
    let threshold =
        found.roi_row_thresholds.get(row as usize).copied().unwrap_or(found.roi_threshold);
    if n == 0.0 || sum / n >= fraction * threshold {
        return false;
    }
    let shadowed = (col - 1..=col + 1).filter(|&c| c >= 0 && (c as usize) < image.cols).any(|c| {
        (0..(row - 2).clamp(0, image.rows as isize))
            .any(|r| found.roi_mask.get(r as usize * image.cols + c as usize) == Some(&true))
    });
    !shadowed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sonar::Spherical;
    use crate::core::sonar::features::extract_features;
    use crate::core::sonar::features::tests::{fan_polygon_image, speckle};
    use crate::core::sonar::triangulate::look_at;
    use nalgebra::Point3;

    /// A crude stand-in for the simulator: the top triangle of the paper's prism (side 110 mm)
    /// drawn as a filled, anti-aliased polygon between the projections of its vertices, its sides
    /// straight in the fan plane as those of a flat face near elevation 0 are, seen
    /// from three poses around it at about 1.35 m by an ARIS Explorer 3000-like fan. Enough to
    /// exercise the chain end to end; the real renderer lives in `synth`.
    fn scene(n: usize, noise_seed: Option<u64>) -> (Vec<SonarView>, Vec<Point3<f64>>) {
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
        let views = poses[..n]
            .iter()
            .enumerate()
            .map(|(v, pose)| {
                let px: Vec<(f64, f64)> = tops
                    .iter()
                    .map(|p| {
                        let s = Spherical::from_point(&pose.to_sensor(p));
                        (g.row_of_range(s.range_m), g.col_of_azimuth(s.azimuth_rad))
                    })
                    .collect();
                let mut image = fan_polygon_image(&g, &px, 0.7);
                if let Some(seed) = noise_seed {
                    speckle(&mut image, 0.04, seed * 10 + v as u64);
                }
                SonarView { image, geometry: g.clone(), pose: *pose }
            })
            .collect();
        (views, tops)
    }

    /// Vertex RMSE of a measurement, after checking its shape: three points, each from all views,
    /// inside every aperture.
    fn rmse(m: &Measurement, n: usize, truth: &[Point3<f64>], aperture_rad: f64) -> f64 {
        assert_eq!(m.points.len(), 3, "{n} views: {:?}", m.correspondences);
        assert!(m.correspondences.iter().all(|c| c.views.len() == n), "{:?}", m.correspondences);
        let mut sum = 0.0;
        for p in &m.points {
            let err = truth.iter().map(|t| (t - p.position_m).norm()).fold(f64::INFINITY, f64::min);
            sum += err * err;
            assert!(p.elevations_rad.iter().all(|e| e.abs() <= aperture_rad / 2.0));
        }
        (sum / 3.0).sqrt()
    }

    #[test]
    fn prism_top_is_measured_end_to_end_from_two_and_three_views() {
        for (n, limit_mm) in [(2usize, 1.5), (3, 1.0)] {
            let (views, truth) = scene(n, None);
            let m = measure(&views, &MeasureParams::default()).expect("valid views");
            for (v, f) in m.features.iter().enumerate() {
                assert_eq!(f.features.len(), 3, "view {v}: {:?}", f.features);
                assert_eq!(f.edges.len(), 3, "view {v}: {:?}", f.edges);
            }
            let e = rmse(&m, n, &truth, views[0].geometry.elevation_fov_rad) * 1e3;
            eprintln!("{n} views, clean triangle: vertex RMSE {e:.2} mm, {:?}", m.timings_ms);
            assert!(e < limit_mm, "{n} views: RMSE {e:.2} mm");
        }
    }

    #[test]
    fn speckled_prism_top_is_still_measured() {
        for (n, limit_mm) in [(2usize, 10.0), (3, 5.0)] {
            let mut sum = 0.0;
            for seed in 1..=6 {
                let (views, truth) = scene(n, Some(seed));
                let m = measure(&views, &MeasureParams::default()).expect("valid views");
                sum += rmse(&m, n, &truth, views[0].geometry.elevation_fov_rad).powi(2);
            }
            let e = (sum / 6.0).sqrt() * 1e3;
            eprintln!("{n} views, speckled triangle: vertex RMSE {e:.2} mm over 6 seeds");
            assert!(e < limit_mm, "{n} views: RMSE {e:.2} mm");
        }
    }

    #[test]
    fn a_point_is_dark_only_inside_the_fan_off_the_lit_image_and_out_of_its_shadow() {
        let (views, truth) = scene(3, None);
        let v = &views[2];
        let found =
            extract_features(&v.image, &v.geometry, &FeatureParams::default()).expect("valid");
        // A vertex lies on the view's bright triangle; a point 0.2 rad to the side of it inside
        // the fan lies in the dark; one behind the sonar is outside the fan.
        assert!(!is_dark_at(v, &found, &truth[0], 0.3));
        let range_m = Spherical::from_point(&v.pose.to_sensor(&truth[0])).range_m;
        let beside = Spherical { range_m, azimuth_rad: 0.2, elevation_rad: 0.0 }.to_point();
        assert!(is_dark_at(v, &found, &v.pose.to_world(&beside), 0.3));
        let behind = v.pose.to_world(&Point3::new(0.0, -1.0, 0.0));
        assert!(!is_dark_at(v, &found, &behind, 0.3));
        // In the vertex's beam but 0.3 m farther: dark, but in the triangle's shadow, so no
        // evidence against a point there.
        let s = Spherical::from_point(&v.pose.to_sensor(&truth[0]));
        let shadowed = Spherical { range_m: s.range_m + 0.3, ..s }.to_point();
        assert!(
            v.image.get(
                v.geometry.row_of_range(s.range_m + 0.3).round() as usize,
                v.geometry.col_of_azimuth(s.azimuth_rad).round() as usize
            ) < 0.3
                * found.roi_row_thresholds
                    [v.geometry.row_of_range(s.range_m + 0.3).round() as usize]
        );
        assert!(!is_dark_at(v, &found, &v.pose.to_world(&shadowed), 0.3));
    }

    #[test]
    fn a_mismatched_frame_is_reported_with_its_view() {
        let (mut views, _) = scene(2, None);
        views[1].image = PolarImage::zeros(10, 10);
        assert!(matches!(
            measure(&views, &MeasureParams::default()),
            Err(MeasureError::Features { view: 1, .. })
        ));
    }
}
