//! Axis-aligned planes from a segmentation and a point cloud in the room frame (layout paper
//! §3.3, audio-visual paper §3.5): a total-least-squares plane per segment (the eigenvector of
//! the smallest eigenvalue of the points' scatter, refitted once without outliers), the
//! Manhattan filter (a normal more than 0.2 rad from every axis is rejected, the audio-visual
//! paper's threshold), the reliability filter (too far from the camera, or seen at too grazing
//! an angle), snapping to the nearest axis, and merging of close parallel planes.
//!
//! Points must be in the aligned room frame with the top camera at the origin (SPEC §1), e.g.
//! [`super::segment::points_from_range`] of the range map of the aligned top image. Every
//! plane's normal faces the camera. Which planes bound the room and the object cuboids live in
//! [`super::cuboids`].

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use super::align::Axis;
use super::segment::Segmentation;

/// Tunables of [`fit_planes`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlaneParams {
    /// Fewest valid points a segment needs for a plane.
    pub min_points: usize,
    /// Largest angle between a fitted normal and its nearest axis (audio-visual paper §3.5:
    /// planes with σ²_n > 0.2 rad are eliminated), radians.
    pub max_axis_angle_rad: f64,
    /// Planes whose centroid is farther from the camera are unreliable and dropped, metres.
    pub max_distance_m: f64,
    /// Largest angle between the plane normal and the direction to the camera, radians.
    pub max_view_angle_rad: f64,
    /// Points farther than this from a plane (or 3 robust standard deviations, whichever is
    /// larger) are outliers of the refit, metres.
    pub inlier_distance_m: f64,
    /// Share of inliers left out at each end when taking a plane's in-plane bounds.
    pub bounds_quantile: f64,
    /// Parallel planes facing the same way whose offsets differ by at most this are merged...
    pub merge_offset_m: f64,
    /// ...when their rectangles are at most this far apart in both in-plane axes, metres.
    pub merge_gap_m: f64,
}

impl Default for PlaneParams {
    fn default() -> Self {
        Self {
            min_points: 60,
            max_axis_angle_rad: 0.2,
            max_distance_m: 20.0,
            max_view_angle_rad: 85f64.to_radians(),
            inlier_distance_m: 0.02,
            bounds_quantile: 0.01,
            merge_offset_m: 0.05,
            merge_gap_m: 0.3,
        }
    }
}

/// A total-least-squares plane through points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TlsPlane {
    pub centroid: Vector3<f64>,
    /// Unit normal (sign arbitrary).
    pub normal: Vector3<f64>,
    /// RMS orthogonal distance of the points, metres.
    pub rms_m: f64,
    pub count: usize,
}

/// Total-least-squares (orthogonal regression) plane: the centroid and the eigenvector of the
/// smallest eigenvalue of the scatter matrix. `None` for fewer than 3 points or collinear ones.
///
/// ```
/// use avrecon::core::vision::planes::fit_plane_tls;
/// use nalgebra::Vector3;
/// let points: Vec<_> = (0..25)
///     .map(|i| Vector3::new((i % 5) as f64, (i / 5) as f64, 2.0 + 0.1 * (i % 5) as f64))
///     .collect();
/// let plane = fit_plane_tls(&points).expect("a plane");
/// let want = Vector3::new(-0.1, 0.0, 1.0).normalize();
/// assert!(plane.normal.dot(&want).abs() > 1.0 - 1e-9 && plane.rms_m < 1e-9);
/// ```
pub fn fit_plane_tls(points: &[Vector3<f64>]) -> Option<TlsPlane> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vector3<f64>>() / n;
    let mut scatter = Matrix3::<f64>::zeros();
    for p in points {
        let d = p - centroid;
        scatter += d * d.transpose();
    }
    let eigen = SymmetricEigen::new(scatter);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]));
    // Collinear or coincident points leave two eigenvalues near zero.
    let (middle, largest) = (eigen.eigenvalues[order[1]], eigen.eigenvalues[order[2]]);
    if middle.is_nan() || middle <= 1e-12 * largest.max(1e-300) {
        return None;
    }
    let normal = eigen.eigenvectors.column(order[0]).into_owned().normalize();
    let rms_m = (eigen.eigenvalues[order[0]].max(0.0) / n).sqrt();
    Some(TlsPlane { centroid, normal, rms_m, count: points.len() })
}

/// What a plane is in the block world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlaneRole {
    /// Part of a wall, the floor or the ceiling (normal into the room).
    Boundary,
    /// A face of an object (normal out of the object, toward the camera).
    Object,
}

/// An axis-aligned plane: `p[axis] = offset_m` over a rectangle.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    pub id: usize,
    pub axis: Axis,
    pub offset_m: f64,
    /// ± the axis, facing the camera (for a boundary that is into the room).
    pub normal: Vector3<f64>,
    /// The total-least-squares normal before snapping, oriented like `normal`.
    pub fitted_normal: Vector3<f64>,
    /// The rectangle: along `axis` both equal `offset_m`.
    pub bounds_min_m: Vector3<f64>,
    pub bounds_max_m: Vector3<f64>,
    pub inliers: usize,
    /// RMS distance of the inliers from the snapped plane, metres.
    pub rms_m: f64,
    pub role: PlaneRole,
    /// The segmentation labels the plane came from.
    pub segments: Vec<u32>,
}

impl Plane {
    /// The two in-plane axes, in increasing order.
    pub fn in_plane_axes(&self) -> (usize, usize) {
        let a = self.axis.index();
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        (b.min(c), b.max(c))
    }

    /// Area of the rectangle, m².
    pub fn area_m2(&self) -> f64 {
        let (b, c) = self.in_plane_axes();
        (self.bounds_max_m[b] - self.bounds_min_m[b])
            * (self.bounds_max_m[c] - self.bounds_min_m[c])
    }

    /// +1 when the plane lies on the positive side of the camera along its axis, else −1.
    pub fn side(&self) -> f64 {
        if self.offset_m >= 0.0 { 1.0 } else { -1.0 }
    }
}

/// Quantile `q` of values (sorted in place), by linear interpolation.
pub(crate) fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    if values.is_empty() {
        return f64::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (values.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    let j = (i + 1).min(values.len() - 1);
    values[i] * (1.0 - f) + values[j] * f
}

/// The axis-aligned plane of one segment's points, or `None` when it fails a filter.
pub fn plane_from_points(points: &[Vector3<f64>], params: &PlaneParams) -> Option<Plane> {
    if points.len() < params.min_points.max(3) {
        return None;
    }
    let first = fit_plane_tls(points)?;
    // Refit without outliers (robust scale from the median absolute distance).
    let distances: Vec<f64> =
        points.iter().map(|p| first.normal.dot(&(p - first.centroid)).abs()).collect();
    let sigma = 1.4826 * quantile(&mut distances.clone(), 0.5);
    let limit = (3.0 * sigma).max(params.inlier_distance_m);
    let kept: Vec<Vector3<f64>> =
        points.iter().zip(&distances).filter(|(_, d)| **d <= limit).map(|(p, _)| *p).collect();
    let tls = fit_plane_tls(&kept)?;
    if kept.len() < params.min_points.max(3) {
        return None;
    }
    // Manhattan filter.
    let a = (0..3).max_by(|&i, &j| tls.normal[i].abs().total_cmp(&tls.normal[j].abs()))?;
    let axis = Axis::from_index(a)?;
    let tilt = tls.normal[a].abs().clamp(0.0, 1.0).acos();
    if tilt > params.max_axis_angle_rad {
        return None;
    }
    // Reliability: distance and viewing angle.
    let distance = tls.centroid.norm();
    if distance.is_nan() || distance <= 0.0 || distance > params.max_distance_m {
        return None;
    }
    let to_camera = -tls.centroid / distance;
    let fitted_normal = if tls.normal.dot(&to_camera) >= 0.0 { tls.normal } else { -tls.normal };
    if fitted_normal.dot(&to_camera).clamp(-1.0, 1.0).acos() > params.max_view_angle_rad {
        return None;
    }
    // Snap: the axis-aligned plane through the inliers' centroid.
    let offset = tls.centroid[a];
    let inliers = kept;
    if offset.abs() < 1e-9 {
        return None;
    }
    let rms_m = (inliers.iter().map(|p| (p[a] - offset).powi(2)).sum::<f64>()
        / inliers.len() as f64)
        .sqrt();
    let normal = -axis.unit() * offset.signum();
    let (mut bounds_min_m, mut bounds_max_m) = (Vector3::zeros(), Vector3::zeros());
    for i in 0..3 {
        if i == a {
            bounds_min_m[i] = offset;
            bounds_max_m[i] = offset;
        } else {
            let mut values: Vec<f64> = inliers.iter().map(|p| p[i]).collect();
            bounds_min_m[i] = quantile(&mut values, params.bounds_quantile);
            bounds_max_m[i] = quantile(&mut values, 1.0 - params.bounds_quantile);
        }
    }
    Some(Plane {
        id: 0,
        axis,
        offset_m: offset,
        normal,
        fitted_normal,
        bounds_min_m,
        bounds_max_m,
        inliers: inliers.len(),
        rms_m,
        role: PlaneRole::Object,
        segments: Vec::new(),
    })
}

/// A plane per segment that passes the filters, then close planes merged; ids are `0..n` in
/// decreasing order of inliers. `points_in_room` holds a point (room frame) or `None` per pixel
/// of the segmentation.
///
/// # Panics
/// When `points_in_room.len()` differs from the segmentation's pixel count.
pub fn fit_planes(
    segmentation: &Segmentation,
    points_in_room: &[Option<Vector3<f64>>],
    params: &PlaneParams,
) -> Vec<Plane> {
    assert_eq!(points_in_room.len(), segmentation.labels.len(), "one point slot per pixel");
    let mut per_segment: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); segmentation.count()];
    for (label, point) in segmentation.labels.iter().zip(points_in_room) {
        if let (Some(p), Some(bucket)) = (point, per_segment.get_mut(*label as usize)) {
            bucket.push(*p);
        }
    }
    let planes: Vec<Plane> = per_segment
        .iter()
        .enumerate()
        .filter_map(|(label, points)| {
            let mut plane = plane_from_points(points, params)?;
            plane.segments = vec![label as u32];
            Some(plane)
        })
        .collect();
    merge_planes(planes, params)
}

/// Merge pairs of `items` for which `mergeable` holds (`absorb` folds the second into the first)
/// until no pair is left. The first of a pair keeps its place, so an order by importance stays.
pub(crate) fn merge_until_stable<T>(
    items: &mut Vec<T>,
    mergeable: impl Fn(&T, &T) -> bool,
    absorb: impl Fn(&mut T, T),
) {
    loop {
        let mut merged_any = false;
        let mut i = 0;
        while i < items.len() {
            let mut j = i + 1;
            while j < items.len() {
                if mergeable(&items[i], &items[j]) {
                    let other = items.remove(j);
                    absorb(&mut items[i], other);
                    merged_any = true;
                } else {
                    j += 1;
                }
            }
            i += 1;
        }
        if !merged_any {
            return;
        }
    }
}

/// Merges parallel planes facing the same way whose offsets are within `merge_offset_m` and
/// whose rectangles are within `merge_gap_m` of each other, until none are left; the merged
/// plane's offset is the inlier-weighted mean, its rectangle the union. Ids are renumbered
/// `0..n` in decreasing order of inliers.
pub fn merge_planes(mut planes: Vec<Plane>, params: &PlaneParams) -> Vec<Plane> {
    planes.sort_by_key(|p| std::cmp::Reverse(p.inliers));
    merge_until_stable(&mut planes, |a, b| mergeable(a, b, params), absorb);
    planes.sort_by_key(|p| std::cmp::Reverse(p.inliers));
    for (id, plane) in planes.iter_mut().enumerate() {
        plane.id = id;
    }
    planes
}

fn mergeable(a: &Plane, b: &Plane, params: &PlaneParams) -> bool {
    if a.axis != b.axis || a.side() != b.side() {
        return false;
    }
    if (a.offset_m - b.offset_m).abs() > params.merge_offset_m {
        return false;
    }
    let (u, v) = a.in_plane_axes();
    [u, v].iter().all(|&k| {
        let gap =
            (a.bounds_min_m[k] - b.bounds_max_m[k]).max(b.bounds_min_m[k] - a.bounds_max_m[k]);
        gap <= params.merge_gap_m
    })
}

pub(crate) fn absorb(into: &mut Plane, other: Plane) {
    let (n1, n2) = (into.inliers as f64, other.inliers as f64);
    let offset = (n1 * into.offset_m + n2 * other.offset_m) / (n1 + n2);
    let pooled = n1 * (into.rms_m.powi(2) + (into.offset_m - offset).powi(2))
        + n2 * (other.rms_m.powi(2) + (other.offset_m - offset).powi(2));
    into.rms_m = (pooled / (n1 + n2)).sqrt();
    into.fitted_normal = (into.fitted_normal * n1 + other.fitted_normal * n2).normalize();
    into.offset_m = offset;
    into.bounds_min_m = into.bounds_min_m.inf(&other.bounds_min_m);
    into.bounds_max_m = into.bounds_max_m.sup(&other.bounds_max_m);
    let a = into.axis.index();
    into.bounds_min_m[a] = offset;
    into.bounds_max_m[a] = offset;
    into.inliers += other.inliers;
    into.segments.extend(other.segments);
}

/// For tests: the plane `p[axis] = offset` over `lo … hi`, its normal facing the camera at the
/// origin, 100 inliers, role `Object`.
#[cfg(test)]
pub(crate) fn test_plane(id: usize, axis: Axis, offset: f64, lo: [f64; 3], hi: [f64; 3]) -> Plane {
    let (mut lo, mut hi) = (Vector3::from(lo), Vector3::from(hi));
    lo[axis.index()] = offset;
    hi[axis.index()] = offset;
    let normal = -axis.unit() * offset.signum();
    Plane {
        id,
        axis,
        offset_m: offset,
        normal,
        fitted_normal: normal,
        bounds_min_m: lo,
        bounds_max_m: hi,
        inliers: 100,
        rms_m: 0.0,
        role: PlaneRole::Object,
        segments: vec![],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::vision::segment::{points_from_range, test_scene};

    #[test]
    fn tls_matches_a_tilted_plane_with_outliers() {
        // z = 1.5 + 0.05 x on a grid, with a few far outliers.
        let mut points: Vec<Vector3<f64>> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f64 * 0.1, (i / 20) as f64 * 0.1);
                Vector3::new(x, y, -1.5 + 0.05 * x)
            })
            .collect();
        for k in 0..8 {
            points.push(Vector3::new(0.1 * k as f64, 0.5, -0.8));
        }
        let plane = plane_from_points(&points, &PlaneParams::default()).expect("a plane");
        assert_eq!(plane.axis, Axis::Z);
        assert_eq!(plane.normal, Vector3::z());
        assert_eq!(plane.inliers, 400, "outliers dropped");
        assert!((plane.offset_m - (-1.5 + 0.05 * 0.95)).abs() < 1e-9, "{}", plane.offset_m);
        let tilt = plane.fitted_normal.dot(&Vector3::z()).acos();
        assert!((tilt - 0.05f64.atan()).abs() < 1e-9);
    }

    #[test]
    fn manhattan_filter_rejects_tilted_planes() {
        let tilted = |angle: f64| -> Vec<Vector3<f64>> {
            (0..400)
                .map(|i| {
                    let (x, y) = ((i % 20) as f64 * 0.1 - 1.0, (i / 20) as f64 * 0.1 - 1.0);
                    Vector3::new(x, y, -1.5 + angle.tan() * x)
                })
                .collect()
        };
        let params = PlaneParams::default();
        assert!(plane_from_points(&tilted(0.19), &params).is_some());
        assert!(plane_from_points(&tilted(0.21), &params).is_none());
    }

    #[test]
    fn close_parallel_planes_merge_far_ones_do_not() {
        let params = PlaneParams::default();
        let patch = |x0: f64, z: f64| -> Plane {
            let points: Vec<Vector3<f64>> = (0..100)
                .map(|i| Vector3::new(x0 + (i % 10) as f64 * 0.05, (i / 10) as f64 * 0.05, z))
                .collect();
            plane_from_points(&points, &params).expect("a plane")
        };
        let planes = vec![patch(0.0, -1.0), patch(0.6, -1.03), patch(3.0, -1.0), patch(0.0, -0.8)];
        let merged = merge_planes(planes, &params);
        assert_eq!(merged.len(), 3);
        let big = &merged[0];
        assert_eq!(big.inliers, 200);
        assert!((big.offset_m + 1.015).abs() < 1e-9);
        assert!((big.bounds_max_m.x - 1.05).abs() < 0.02 && big.bounds_min_m.x.abs() < 0.02);
    }

    #[test]
    fn box_room_walls_are_found_within_a_centimetre() {
        let scene = test_scene::render(512, 0.004);
        let segmentation = crate::core::vision::segment::segment(
            scene.image,
            &scene.rgb,
            &scene.range_m,
            &crate::core::vision::segment::SegmentParams::default(),
        )
        .expect("sizes");
        let points = points_from_range(scene.image, &scene.range_m);
        let planes = fit_planes(&segmentation, &points, &PlaneParams::default());
        for p in &planes {
            eprintln!(
                "plane {} {:?} offset {:.4} inliers {} rms {:.4} area {:.2}",
                p.id,
                p.axis,
                p.offset_m,
                p.inliers,
                p.rms_m,
                p.area_m2()
            );
        }
        for (i, (lo, hi)) in test_scene::ROOM_MIN.iter().zip(test_scene::ROOM_MAX).enumerate() {
            for want in [*lo, hi] {
                let found = planes
                    .iter()
                    .filter(|p| p.axis.index() == i)
                    .map(|p| (p.offset_m - want).abs())
                    .fold(f64::INFINITY, f64::min);
                assert!(found < 0.01, "axis {i} wall {want}: nearest plane {found} m off");
            }
        }
    }
}
