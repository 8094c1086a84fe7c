//! 3D position of a feature seen in two or more sonar views (paper §III, improved).
//!
//! A feature at range `r` and azimuth `θ` of a view lies on an *elevation arc*: the points
//! `r (cos φ sin θ, cos φ cos θ, sin φ)` of the sonar frame for `|φ| ≤ aperture / 2`.
//! The paper (eq. 6–7) takes the midpoint of the closest approach between two discretised arcs.
//! Here that is only the start: the closest approach is refined on the continuous arc parameters,
//! then the 3D point is refined by Levenberg–Marquardt over every view of the correspondence,
//! minimising range residuals in units of the range bin and azimuth residuals in units of the beam
//! spacing, with the elevation in each view kept inside its aperture (a stiff penalty during the
//! iterations, then an exact projection onto the boundary).
//!
//! Finding which features belong together lives in [`super::associate`].

use nalgebra::{Matrix2, Matrix3, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::associate::{Correspondence, ViewObservation};
use super::features::Feature;
use super::geometry::{SonarGeometry, Spherical};
use crate::core::geometry::Pose;

/// One measurement: a feature's range and azimuth in a view with a known pose, and the scales its
/// residuals are measured in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcObservation {
    pub pose: Pose,
    pub range_m: f64,
    pub azimuth_rad: f64,
    /// Half the elevation aperture: `|φ| ≤ half_aperture_rad`.
    pub half_aperture_rad: f64,
    /// Range residual scale: the range bin height, metres.
    pub range_scale_m: f64,
    /// Azimuth residual scale: the beam spacing at this azimuth, radians.
    pub azimuth_scale_rad: f64,
}

impl ArcObservation {
    /// The observation of `feature` in a view of geometry `geometry` at `pose`.
    pub fn new(geometry: &SonarGeometry, pose: &Pose, feature: &Feature) -> Self {
        Self::from_polar(geometry, pose, feature.range_m, feature.azimuth_rad)
    }

    /// The observation of a point at `(range_m, azimuth_rad)`.
    pub fn from_polar(
        geometry: &SonarGeometry,
        pose: &Pose,
        range_m: f64,
        azimuth_rad: f64,
    ) -> Self {
        Self {
            pose: *pose,
            range_m,
            azimuth_rad,
            half_aperture_rad: (geometry.elevation_fov_rad / 2.0).abs(),
            range_scale_m: geometry.range_step_m().abs().max(1e-9),
            azimuth_scale_rad: beam_spacing_rad(geometry, azimuth_rad),
        }
    }

    /// The arc point at elevation `elevation_rad`, world frame.
    pub fn point_at(&self, elevation_rad: f64) -> Point3<f64> {
        let s = Spherical { range_m: self.range_m, azimuth_rad: self.azimuth_rad, elevation_rad };
        self.pose.to_world(&s.to_point())
    }

    /// d(point_at)/dφ, world frame.
    fn tangent_at(&self, elevation_rad: f64) -> Vector3<f64> {
        let (r, th, ph) = (self.range_m, self.azimuth_rad, elevation_rad);
        let d = Vector3::new(-r * ph.sin() * th.sin(), -r * ph.sin() * th.cos(), r * ph.cos());
        self.pose.world_from_sensor.rotation * d
    }

    /// Size of one resolution cell at this feature, metres: `sqrt(Δr² + (r Δθ)²)`.
    pub fn cell_m(&self) -> f64 {
        self.range_scale_m.hypot(self.range_m * self.azimuth_scale_rad)
    }

    /// Range, azimuth and elevation of a world point in this view.
    pub fn spherical_of(&self, p_in_world: &Point3<f64>) -> Spherical {
        Spherical::from_point(&self.pose.to_sensor(p_in_world))
    }

    /// Image-plane distance, metres, between this observation and the projection of a world
    /// point: `sqrt(Δr² + (r Δθ)²)` (elevation ignored: the image has none).
    pub fn image_distance_m(&self, p_in_world: &Point3<f64>) -> f64 {
        let s = self.spherical_of(p_in_world);
        (s.range_m - self.range_m)
            .hypot(self.range_m * wrap_angle(s.azimuth_rad - self.azimuth_rad))
    }
}

/// Beam spacing around `azimuth_rad` (the local column step), radians; a small positive value for
/// a single-beam or degenerate table.
pub fn beam_spacing_rad(geometry: &SonarGeometry, azimuth_rad: f64) -> f64 {
    let az = &geometry.beam_azimuths_rad;
    if az.len() < 2 {
        return 1e-3;
    }
    let j = (geometry.col_of_azimuth(azimuth_rad).floor().max(0.0) as usize).min(az.len() - 2);
    let step = (az[j + 1] - az[j]).abs();
    if step.is_finite() && step > 1e-9 { step } else { 1e-3 }
}

/// Angle wrapped to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

/// The closest approach of two elevation arcs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcApproach {
    /// Midpoint of the two closest arc points (paper eq. 6), world frame.
    pub midpoint_m: Point3<f64>,
    /// Their distance, metres.
    pub distance_m: f64,
    /// Elevations of the two closest points on arc `a` and arc `b`.
    pub elevations_rad: [f64; 2],
}

/// Closest approach of the arcs of `a` and `b`, both elevations inside their apertures: the
/// best pair of `samples` × `samples` discrete arc points (paper eq. 7), then a bounded
/// Gauss–Newton refinement on the two continuous elevations.
pub fn closest_approach(a: &ArcObservation, b: &ArcObservation, samples: usize) -> ArcApproach {
    let n = samples.clamp(2, 512);
    let grid = |o: &ArcObservation| -> Vec<(f64, Point3<f64>)> {
        (0..n)
            .map(|i| {
                let phi =
                    -o.half_aperture_rad + 2.0 * o.half_aperture_rad * i as f64 / (n - 1) as f64;
                (phi, o.point_at(phi))
            })
            .collect()
    };
    let (ga, gb) = (grid(a), grid(b));
    let (mut best, mut phis) = (f64::INFINITY, (0.0, 0.0));
    for (pa, xa) in &ga {
        for (pb, xb) in &gb {
            let d = (xa - xb).norm_squared();
            if d < best {
                best = d;
                phis = (*pa, *pb);
            }
        }
    }
    // Bounded Gauss–Newton (with Levenberg damping) on e(φa, φb) = A(φa) − B(φb).
    let (lim_a, lim_b) = (a.half_aperture_rad, b.half_aperture_rad);
    let mut lambda = 1e-6;
    for _ in 0..60 {
        let e = a.point_at(phis.0) - b.point_at(phis.1);
        let (ta, tb) = (a.tangent_at(phis.0), -b.tangent_at(phis.1));
        let jtj = Matrix2::new(ta.dot(&ta), ta.dot(&tb), ta.dot(&tb), tb.dot(&tb));
        let jte = Vector2::new(ta.dot(&e), tb.dot(&e));
        let mut improved = false;
        for _ in 0..8 {
            let h = jtj
                + Matrix2::from_diagonal(&jtj.diagonal()) * lambda
                + Matrix2::identity() * 1e-30;
            let Some(step) = h.lu().solve(&(-jte)) else { break };
            let next =
                ((phis.0 + step.x).clamp(-lim_a, lim_a), (phis.1 + step.y).clamp(-lim_b, lim_b));
            let cost = (a.point_at(next.0) - b.point_at(next.1)).norm_squared();
            if cost < best {
                let moved = (next.0 - phis.0).abs() + (next.1 - phis.1).abs();
                best = cost;
                phis = next;
                lambda = (lambda * 0.1).max(1e-12);
                improved = moved > 1e-15;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let (xa, xb) = (a.point_at(phis.0), b.point_at(phis.1));
    ArcApproach {
        midpoint_m: Point3::from((xa.coords + xb.coords) / 2.0),
        distance_m: (xa - xb).norm(),
        elevations_rad: [phis.0, phis.1],
    }
}

/// Tunables of the 3D measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TriangulationParams {
    /// Elevation samples per arc for the discrete closest approach (paper's N; 2 to 512).
    pub arc_samples: usize,
    /// Levenberg–Marquardt iteration limit (at most 10 000).
    pub max_iterations: usize,
    /// Elevation violations are penalised as if measured with this fraction of a resolution
    /// cell as their scale (smaller = stiffer).
    pub elevation_penalty_scale: f64,
}

impl Default for TriangulationParams {
    fn default() -> Self {
        Self { arc_samples: 32, max_iterations: 100, elevation_penalty_scale: 1e-3 }
    }
}

/// A measured 3D point.
#[derive(Debug, Clone, PartialEq)]
pub struct TriangulatedPoint {
    /// Refined position, world frame.
    pub position_m: Point3<f64>,
    /// Starting value: the closest-approach midpoint of paper eq. 6–7 (of the best pair of views).
    pub initial_m: Point3<f64>,
    /// Closest-approach distance of that pair of arcs, metres.
    pub arc_distance_m: f64,
    /// Elevation the refined point has in each observation, in the given order, radians; each
    /// within its aperture.
    pub elevations_rad: Vec<f64>,
    /// Image-plane residual `sqrt(Δr² + (r Δθ)²)` in each observation, metres.
    pub view_residuals_m: Vec<f64>,
    /// RMS of `view_residuals_m`, metres.
    pub residual_m: f64,
    /// Levenberg–Marquardt iterations used by the chosen start.
    pub iterations: usize,
}

/// Why a point cannot be measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TriangulationError {
    #[error("a point needs at least 2 views, got {0}")]
    TooFewViews(usize),
    #[error("correspondence names view {view}, but there are {views} views")]
    ViewOutOfRange { view: usize, views: usize },
    #[error("correspondence names feature {feature} of view {view}, which has {features}")]
    FeatureOutOfRange { view: usize, feature: usize, features: usize },
    #[error("correspondence names view {0} twice")]
    RepeatedView(usize),
    #[error("the measurements are not finite or the geometry is degenerate")]
    NotFinite,
}

/// 3D position of the feature that `correspondence` links across `views`.
///
/// # Errors
/// [`TriangulationError`] when the correspondence has fewer than two members, names a view or
/// feature that does not exist or a view twice, or the measurements are not finite.
///
/// ```
/// use avrecon::core::geometry::Pose;
/// use avrecon::core::sonar::associate::{Correspondence, ViewObservation};
/// use avrecon::core::sonar::features::Feature;
/// use avrecon::core::sonar::triangulate::{triangulate, TriangulationParams};
/// use avrecon::core::sonar::{SonarGeometry, Spherical};
/// use nalgebra::Point3;
/// let g = SonarGeometry::uniform(0.5, 5.0, 1000, 128, 0.52, 0.24);
/// let p = Point3::new(0.1, 1.5, -0.05);
/// let poses = [Pose::from_ypr_deg([0.0; 3], [0.0; 3]).unwrap(),
///              Pose::from_ypr_deg([0.0, 0.0, 0.3], [0.0, 0.0, 90.0]).unwrap()];
/// let views: Vec<ViewObservation> = poses.iter().map(|pose| {
///     let s = Spherical::from_point(&pose.to_sensor(&p));
///     let f = Feature::from_polar(&g, s.range_m, s.azimuth_rad);
///     ViewObservation { geometry: g.clone(), pose: *pose, features: vec![f] }
/// }).collect();
/// let c = Correspondence { views: vec![(0, 0), (1, 0)] };
/// let x = triangulate(&views, &c, &TriangulationParams::default()).unwrap();
/// assert!((x.position_m - p).norm() < 1e-6);
/// ```
pub fn triangulate(
    views: &[ViewObservation],
    correspondence: &Correspondence,
    params: &TriangulationParams,
) -> Result<TriangulatedPoint, TriangulationError> {
    let arcs = correspondence_arcs(views, correspondence)?;
    triangulate_arcs(&arcs, params)
}

/// The observations a correspondence names, checked.
///
/// # Errors
/// As [`triangulate`].
pub fn correspondence_arcs(
    views: &[ViewObservation],
    correspondence: &Correspondence,
) -> Result<Vec<ArcObservation>, TriangulationError> {
    let mut seen = Vec::new();
    correspondence
        .views
        .iter()
        .map(|&(view, feature)| {
            let v = views
                .get(view)
                .ok_or(TriangulationError::ViewOutOfRange { view, views: views.len() })?;
            let f = v.features.get(feature).ok_or(TriangulationError::FeatureOutOfRange {
                view,
                feature,
                features: v.features.len(),
            })?;
            if seen.contains(&view) {
                return Err(TriangulationError::RepeatedView(view));
            }
            seen.push(view);
            Ok(ArcObservation::new(&v.geometry, &v.pose, f))
        })
        .collect()
}

/// 3D point from two or more arc observations: every pair's closest approach is a start, each
/// start is refined by bounded Levenberg–Marquardt, and the lowest cost wins.
///
/// # Errors
/// [`TriangulationError::TooFewViews`] for fewer than two observations,
/// [`TriangulationError::NotFinite`] for non-finite measurements or poses.
pub fn triangulate_arcs(
    arcs: &[ArcObservation],
    params: &TriangulationParams,
) -> Result<TriangulatedPoint, TriangulationError> {
    if arcs.len() < 2 {
        return Err(TriangulationError::TooFewViews(arcs.len()));
    }
    let finite = |o: &ArcObservation| {
        [o.range_m, o.azimuth_rad, o.half_aperture_rad, o.range_scale_m, o.azimuth_scale_rad]
            .iter()
            .all(|v| v.is_finite())
            && o.pose.position_m().iter().all(|v| v.is_finite())
            && o.range_m > 0.0
    };
    if !arcs.iter().all(finite) {
        return Err(TriangulationError::NotFinite);
    }
    let penalty = params.elevation_penalty_scale.abs().max(1e-9);
    let mut best: Option<(f64, TriangulatedPoint)> = None;
    for i in 0..arcs.len() {
        for j in i + 1..arcs.len() {
            let start = closest_approach(&arcs[i], &arcs[j], params.arc_samples);
            if !start.midpoint_m.iter().all(|v| v.is_finite()) {
                continue;
            }
            let (x, iterations) =
                refine(arcs, start.midpoint_m, params.max_iterations.min(10_000), penalty);
            let x = project_into_apertures(arcs, x);
            let cost = residuals(arcs, &x, penalty).0.norm_squared();
            if best.as_ref().is_none_or(|(c, _)| cost < *c) && cost.is_finite() {
                let point = describe(arcs, x, start, iterations);
                best = Some((cost, point));
            }
        }
    }
    best.map(|(_, p)| p).ok_or(TriangulationError::NotFinite)
}

fn describe(
    arcs: &[ArcObservation],
    x: Point3<f64>,
    start: ArcApproach,
    iterations: usize,
) -> TriangulatedPoint {
    let view_residuals_m: Vec<f64> = arcs.iter().map(|o| o.image_distance_m(&x)).collect();
    let residual_m =
        (view_residuals_m.iter().map(|r| r * r).sum::<f64>() / arcs.len() as f64).sqrt();
    TriangulatedPoint {
        position_m: x,
        initial_m: start.midpoint_m,
        arc_distance_m: start.distance_m,
        elevations_rad: arcs.iter().map(|o| o.spherical_of(&x).elevation_rad).collect(),
        view_residuals_m,
        residual_m,
        iterations,
    }
}

/// Whitened residuals (range, azimuth, elevation penalty per observation) and their Jacobian.
fn residuals(
    arcs: &[ArcObservation],
    x: &Point3<f64>,
    penalty: f64,
) -> (nalgebra::DVector<f64>, nalgebra::DMatrix<f64>) {
    let mut e = nalgebra::DVector::zeros(3 * arcs.len());
    let mut jac = nalgebra::DMatrix::zeros(3 * arcs.len(), 3);
    for (k, o) in arcs.iter().enumerate() {
        let p = o.pose.to_sensor(x).coords;
        let rot = o.pose.world_from_sensor.rotation;
        let r = p.norm().max(1e-12);
        let h2 = (p.x * p.x + p.y * p.y).max(1e-24);
        let h = h2.sqrt();
        let theta = p.x.atan2(p.y);
        let phi = p.z.atan2(h);
        // Gradients with respect to the sensor-frame point, rotated into the world frame.
        let d_r = rot * (p / r);
        let d_theta = rot * Vector3::new(p.y / h2, -p.x / h2, 0.0);
        let d_phi =
            rot * Vector3::new(-p.x * p.z / (r * r * h), -p.y * p.z / (r * r * h), h / (r * r));
        e[3 * k] = (r - o.range_m) / o.range_scale_m;
        e[3 * k + 1] = wrap_angle(theta - o.azimuth_rad) / o.azimuth_scale_rad;
        jac.set_row(3 * k, &(d_r / o.range_scale_m).transpose());
        jac.set_row(3 * k + 1, &(d_theta / o.azimuth_scale_rad).transpose());
        let excess = phi.abs() - o.half_aperture_rad;
        if excess > 0.0 {
            let scale = o.range_m / (penalty * o.cell_m());
            e[3 * k + 2] = excess * scale;
            jac.set_row(3 * k + 2, &(d_phi * phi.signum() * scale).transpose());
        }
    }
    (e, jac)
}

/// Levenberg–Marquardt on the 3D point; returns the point and the iterations used.
fn refine(
    arcs: &[ArcObservation],
    start: Point3<f64>,
    max_iterations: usize,
    penalty: f64,
) -> (Point3<f64>, usize) {
    let mut x = start;
    let (mut e, mut jac) = residuals(arcs, &x, penalty);
    let mut cost = e.norm_squared();
    let mut lambda = 1e-3;
    for it in 0..max_iterations {
        let jtj: Matrix3<f64> = (jac.transpose() * &jac).fixed_view::<3, 3>(0, 0).into_owned();
        let jte: Vector3<f64> = (jac.transpose() * &e).fixed_view::<3, 1>(0, 0).into_owned();
        let mut accepted = false;
        for _ in 0..10 {
            let h = jtj + Matrix3::from_diagonal(&jtj.diagonal()) * lambda;
            let Some(step) = h.cholesky().map(|c| c.solve(&(-jte))) else {
                lambda *= 10.0;
                continue;
            };
            let next = x + step;
            let (e2, j2) = residuals(arcs, &next, penalty);
            let c2 = e2.norm_squared();
            if c2.is_finite() && c2 <= cost {
                let small = step.norm() <= 1e-13 * (1.0 + x.coords.norm());
                let flat = cost - c2 <= 1e-16 * cost.max(1e-300);
                x = next;
                e = e2;
                jac = j2;
                cost = c2;
                lambda = (lambda * 0.3).max(1e-12);
                accepted = true;
                if small || (flat && step.norm() < 1e-9) {
                    return (x, it + 1);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            return (x, it + 1);
        }
    }
    (x, max_iterations)
}

/// Moves the point, keeping each view's range and azimuth, onto the aperture boundary of every
/// view whose elevation it still exceeds (after the penalty this is a tiny correction).
fn project_into_apertures(arcs: &[ArcObservation], mut x: Point3<f64>) -> Point3<f64> {
    for _ in 0..20 {
        let mut moved = false;
        for o in arcs {
            let mut s = o.spherical_of(&x);
            if s.elevation_rad.abs() > o.half_aperture_rad {
                s.elevation_rad = o.half_aperture_rad.copysign(s.elevation_rad) * (1.0 - 1e-12);
                x = o.pose.to_world(&s.to_point());
                moved = true;
            }
        }
        if !moved {
            break;
        }
    }
    x
}

/// A pose at `position` whose boresight (+y) points at `target`, +x level, then rolled about the
/// boresight by `roll_deg`. For tests.
#[cfg(test)]
pub(crate) fn look_at(position: [f64; 3], target: Point3<f64>, roll_deg: f64) -> Pose {
    let origin = Point3::from(position);
    let forward = (target - origin).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let up = right.cross(&forward);
    let level = nalgebra::Rotation3::from_basis_unchecked(&[right, forward, up]);
    let roll = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), roll_deg.to_radians());
    Pose::new(origin.coords, level * roll)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry() -> SonarGeometry {
        // ARIS Explorer 3000-like: 128 beams over 30°, 14° aperture, 4.5 mm range bins.
        SonarGeometry::uniform(0.5, 5.0, 1000, 128, 30f64.to_radians(), 14f64.to_radians())
    }

    /// Views looking at the origin from different sides, pitched down, rolled.
    fn poses() -> Vec<Pose> {
        let o = Point3::origin();
        vec![
            look_at([0.0, -1.3, 0.45], o, 0.0),
            look_at([1.2, -0.3, 0.7], o, 60.0),
            look_at([-1.0, 0.9, 0.4], o, -45.0),
        ]
    }

    fn observe(g: &SonarGeometry, pose: &Pose, p: &Point3<f64>, quantise: bool) -> ArcObservation {
        let s = Spherical::from_point(&pose.to_sensor(p));
        if quantise {
            let row = g.row_of_range(s.range_m).round();
            let col = g.col_of_azimuth(s.azimuth_rad).round();
            ArcObservation::from_polar(g, pose, g.range_of_row(row), g.azimuth_of_col(col))
        } else {
            ArcObservation::from_polar(g, pose, s.range_m, s.azimuth_rad)
        }
    }

    /// Deterministic points inside all three views.
    fn points(g: &SonarGeometry) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        let mut k = 0u32;
        while out.len() < 60 && k < 100_000 {
            k += 1;
            let u = |s: u32| {
                ((k.wrapping_mul(2_654_435_761).wrapping_add(s * 40_503) % 10_007) as f64)
                    / 10_007.0
            };
            let p = Point3::new(0.3 * (u(1) - 0.5), 0.3 * (u(2) - 0.5), 0.25 * (u(3) - 0.5));
            if poses().iter().all(|q| g.contains(&q.to_sensor(&p))) {
                out.push(p);
            }
        }
        out
    }

    #[test]
    fn the_test_scene_is_seen_by_every_view() {
        assert!(points(&geometry()).len() >= 40);
    }

    #[test]
    fn noise_free_points_are_recovered_exactly_from_two_and_three_views() {
        let g = geometry();
        let ps = poses();
        for p in points(&g) {
            for n in [2, 3] {
                let arcs: Vec<_> = ps[..n].iter().map(|q| observe(&g, q, &p, false)).collect();
                let x = triangulate_arcs(&arcs, &TriangulationParams::default()).expect("ok");
                assert!((x.position_m - p).norm() < 1e-6, "{n} views: {} vs {p}", x.position_m);
                assert!(x.residual_m < 1e-6);
                for (k, q) in ps[..n].iter().enumerate() {
                    let truth = Spherical::from_point(&q.to_sensor(&p)).elevation_rad;
                    assert!((x.elevations_rad[k] - truth).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn quantised_measurements_stay_within_the_bin_sizes_and_beat_the_paper_midpoint() {
        let g = geometry();
        let ps = poses();
        for n in [2usize, 3] {
            let (mut sum_lm, mut sum_mid, mut worst, mut count) = (0.0, 0.0, 0.0f64, 0.0);
            for p in points(&g) {
                let arcs: Vec<_> = ps[..n].iter().map(|q| observe(&g, q, &p, true)).collect();
                let x = triangulate_arcs(&arcs, &TriangulationParams::default()).expect("ok");
                let cell = arcs.iter().map(ArcObservation::cell_m).fold(0.0, f64::max);
                let err = (x.position_m - p).norm();
                assert!(err <= cell, "{n} views: error {err:.4} m exceeds a cell {cell:.4} m");
                worst = worst.max(err);
                sum_lm += err * err;
                sum_mid += (x.initial_m - p).norm_squared();
                count += 1.0;
            }
            let (rms_lm, rms_mid) = ((sum_lm / count).sqrt(), (sum_mid / count).sqrt());
            eprintln!(
                "{n} views, quantised: rms {rms_lm:.5} m (paper midpoint {rms_mid:.5} m), \
                 worst {worst:.5} m"
            );
            // With two views both use the same four numbers and do about equally well; with three,
            // the midpoint of one pair ignores a view and the least-squares point must win.
            let bound = if n == 2 { 1.05 * rms_mid } else { 0.9 * rms_mid };
            assert!(rms_lm < bound, "{n} views: LM {rms_lm} vs midpoint {rms_mid}");
        }
    }

    #[test]
    fn the_elevation_bound_holds_when_measurements_pull_outside_it() {
        let g = geometry();
        let ps = poses();
        let half = g.elevation_fov_rad / 2.0;
        // A point 1° above the aperture of view 0; its measurements are consistent but the
        // bounded solution has to sit on the aperture edge.
        let s0 =
            Spherical { range_m: 1.35, azimuth_rad: 0.05, elevation_rad: half + 1f64.to_radians() };
        let p = ps[0].to_world(&s0.to_point());
        let arcs: Vec<_> = ps[..2].iter().map(|q| observe(&g, q, &p, false)).collect();
        let x = triangulate_arcs(&arcs, &TriangulationParams::default()).expect("ok");
        for (k, e) in x.elevations_rad.iter().enumerate() {
            let lim = arcs[k].half_aperture_rad;
            assert!(e.abs() <= lim + 1e-12, "view {k}: elevation {e} beyond {lim}");
        }
        assert!(
            (x.elevations_rad[0] - half).abs() < 1e-6,
            "sits on the edge: {:?}",
            x.elevations_rad
        );
        assert!(x.residual_m > 1e-4, "inconsistent data cannot fit exactly");
        // Range and azimuth of the constrained view are still honoured.
        assert!((arcs[0].spherical_of(&x.position_m).range_m - 1.35).abs() < 0.01);
    }

    #[test]
    fn closest_approach_matches_a_dense_search() {
        let g = geometry();
        let ps = poses();
        for (k, p) in points(&g).iter().enumerate().take(12) {
            // Perturb the second measurement so the arcs miss each other.
            let a = observe(&g, &ps[0], p, false);
            let mut b = observe(&g, &ps[1], p, false);
            b.range_m += 0.004 * ((k % 5) as f64 - 2.0);
            b.azimuth_rad += 0.002 * ((k % 3) as f64 - 1.0);
            let fast = closest_approach(&a, &b, 16);
            let n = 1500;
            let mut dense = f64::INFINITY;
            for i in 0..=n {
                let pa = a.point_at(
                    -a.half_aperture_rad + 2.0 * a.half_aperture_rad * i as f64 / n as f64,
                );
                for j in 0..=n {
                    let pb = b.point_at(
                        -b.half_aperture_rad + 2.0 * b.half_aperture_rad * j as f64 / n as f64,
                    );
                    dense = dense.min((pa - pb).norm());
                }
            }
            assert!(fast.distance_m <= dense + 1e-9, "{k}: {} > dense {dense}", fast.distance_m);
            assert!(fast.distance_m >= dense - 2e-4, "{k}: {} ≪ dense {dense}", fast.distance_m);
            for (o, e) in [(&a, fast.elevations_rad[0]), (&b, fast.elevations_rad[1])] {
                assert!(e.abs() <= o.half_aperture_rad);
            }
        }
    }

    #[test]
    fn bad_correspondences_are_refused() {
        let g = geometry();
        let view = ViewObservation {
            geometry: g.clone(),
            pose: Pose::identity(),
            features: vec![Feature::from_polar(&g, 1.0, 0.0)],
        };
        let views = vec![view.clone(), view];
        let params = TriangulationParams::default();
        let c = |v: Vec<(usize, usize)>| Correspondence { views: v };
        assert_eq!(
            triangulate(&views, &c(vec![(0, 0)]), &params),
            Err(TriangulationError::TooFewViews(1))
        );
        assert!(matches!(
            triangulate(&views, &c(vec![(0, 0), (2, 0)]), &params),
            Err(TriangulationError::ViewOutOfRange { view: 2, .. })
        ));
        assert!(matches!(
            triangulate(&views, &c(vec![(0, 0), (1, 3)]), &params),
            Err(TriangulationError::FeatureOutOfRange { feature: 3, .. })
        ));
        assert_eq!(
            triangulate(&views, &c(vec![(0, 0), (0, 0)]), &params),
            Err(TriangulationError::RepeatedView(0))
        );
    }
}
