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
use rayon::prelude::*;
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
    /// A point is fitted only when at least `min_support` of the other pixels within this
    /// many pixels of it (a square window, wrapping in azimuth) have a point too, pixels
    /// (0 = every point). Lone matches inside a masked band (the occluded strip behind an
    /// object's edge, a featureless patch) are mostly wrong, and a segment made of such a band
    /// would otherwise yield a plane reaching across the gap.
    pub support_radius_px: usize,
    /// See `support_radius_px` (a share in [0, 1]).
    pub min_support: f64,
    /// A plane's extent along each in-plane axis must be at least this many times the spread
    /// that range noise alone gives its points along that axis. Stereo noise lies along the
    /// rays, so that spread is the fit's RMS along the normal over the rays' median |cosine|
    /// with the normal, times their median |component| along the axis. A vertical baseline
    /// resolves little depth toward the poles, where a narrow strip of floor under the camera
    /// otherwise fits a vertical sheet as tall as its noise.
    pub min_extent_over_noise: f64,
    /// The matcher's disparity noise, pixels (rows), for [`StereoNoise`].
    pub disparity_sigma_px: f64,
    /// A plane's RMS (about the snapped plane) may exceed `inlier_distance_m` only up to this
    /// many times the RMS [`StereoNoise`] predicts for its points: a segment that straddles a
    /// depth edge, or holds the wrong matches of an occluded strip, scatters far more than
    /// any surface the pair resolves, and a surface the snap leaves that far from its points
    /// is not where the model would put it.
    pub max_rms_over_noise: f64,
}

/// What the stereo pair's range noise depends on: a disparity error of σ_δ radians moves a
/// point at range r, at angle θ from the baseline, by σ_r = r² σ_δ / (b sin θ) along its ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoNoise {
    /// The baseline b, metres.
    pub baseline_m: f64,
    /// The baseline's direction in the points' frame (unit), from the bottom camera to the top.
    pub baseline_dir: Vector3<f64>,
    /// Radians per disparity pixel (π / image height for an equirectangular pair).
    pub rad_per_px: f64,
}

impl StereoNoise {
    /// σ_r of a point (camera at the origin) for a disparity noise of `sigma_px`; sin θ is
    /// held at or above sin 5°, the polar caps the matcher leaves out.
    pub fn range_sigma_m(&self, p: &Vector3<f64>, sigma_px: f64) -> f64 {
        let r = p.norm();
        let sin = (p.cross(&self.baseline_dir).norm() / r.max(1e-9)).max(5f64.to_radians().sin());
        r * r * sigma_px * self.rad_per_px / (self.baseline_m.max(1e-9) * sin)
    }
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
            support_radius_px: 2,
            min_support: 0.8,
            min_extent_over_noise: 4.0,
            disparity_sigma_px: 0.25,
            max_rms_over_noise: 4.0,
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
pub fn plane_from_points(
    points: &[Vector3<f64>],
    noise: &StereoNoise,
    params: &PlaneParams,
) -> Option<Plane> {
    plane_from_surface(points, &[], noise, params)
}

/// As [`plane_from_points`], with the room axis each point's own surface normal is nearest
/// (`normal_axes`, one per point, or empty when unknown): the plane's rectangle is taken from
/// its inliers whose normal lies along the plane's axis, when at least half of them do. At a
/// face's edge the fit's band takes in points of other surfaces — the floor a cabinet's side
/// stands on, the smear of ranges where the matcher crosses from a box to the wall behind it —
/// and those run on past the face's corners; their own normals point elsewhere.
pub fn plane_from_surface(
    points: &[Vector3<f64>],
    normal_axes: &[Option<Axis>],
    noise: &StereoNoise,
    params: &PlaneParams,
) -> Option<Plane> {
    if points.len() < params.min_points.max(3) {
        return None;
    }
    let first = fit_plane_tls(points)?;
    // Refit without outliers (robust scale from the median absolute distance).
    let distances: Vec<f64> =
        points.iter().map(|p| first.normal.dot(&(p - first.centroid)).abs()).collect();
    let sigma = 1.4826 * quantile(&mut distances.clone(), 0.5);
    let limit = (3.0 * sigma).max(params.inlier_distance_m);
    let kept_index: Vec<usize> = (0..points.len()).filter(|&i| distances[i] <= limit).collect();
    let kept: Vec<Vector3<f64>> = kept_index.iter().map(|&i| points[i]).collect();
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
    let along: Vec<Vector3<f64>> = if normal_axes.len() == points.len() {
        kept_index.iter().filter(|&&i| normal_axes[i] == Some(axis)).map(|&i| points[i]).collect()
    } else {
        Vec::new()
    };
    let outline = if 2 * along.len() >= inliers.len() { &along } else { &inliers };
    let (mut bounds_min_m, mut bounds_max_m) = (Vector3::zeros(), Vector3::zeros());
    for i in 0..3 {
        if i == a {
            bounds_min_m[i] = offset;
            bounds_max_m[i] = offset;
        } else {
            let mut values: Vec<f64> = outline.iter().map(|p| p[i]).collect();
            bounds_min_m[i] = quantile(&mut values, params.bounds_quantile);
            bounds_max_m[i] = quantile(&mut values, 1.0 - params.bounds_quantile);
        }
    }
    if !extent_beyond_noise(&inliers, a, rms_m, (&bounds_min_m, &bounds_max_m), params) {
        return None;
    }
    let predicted = (inliers
        .iter()
        .map(|p| (noise.range_sigma_m(p, params.disparity_sigma_px) * p[a] / p.norm()).powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt();
    if rms_m > params.inlier_distance_m.max(params.max_rms_over_noise * predicted) {
        return None;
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

/// Whether the rectangle of a plane along `axis` (RMS `rms_m` about it) is wider, in both in-plane
/// axes, than [`PlaneParams::min_extent_over_noise`] times the spread range noise alone gives
/// its points (the camera at the origin).
fn extent_beyond_noise(
    points: &[Vector3<f64>],
    axis: usize,
    rms_m: f64,
    (min, max): (&Vector3<f64>, &Vector3<f64>),
    params: &PlaneParams,
) -> bool {
    let rays: Vec<Vector3<f64>> = points.iter().filter_map(|p| p.try_normalize(1e-9)).collect();
    let median_abs = |k: usize| {
        let mut values: Vec<f64> = rays.iter().map(|d| d[k].abs()).collect();
        let mid = values.len() / 2;
        *values.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    if rays.is_empty() {
        return false;
    }
    let cos_normal = median_abs(axis).max(1e-3);
    (0..3).filter(|&k| k != axis).all(|k| {
        let spread = rms_m / cos_normal * median_abs(k);
        max[k] - min[k] >= params.min_extent_over_noise * spread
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
    noise: &StereoNoise,
    params: &PlaneParams,
) -> Vec<Plane> {
    assert_eq!(points_in_room.len(), segmentation.labels.len(), "one point slot per pixel");
    let supported = supported_points(
        (segmentation.width, segmentation.height),
        points_in_room,
        params.support_radius_px,
        params.min_support,
    );
    // Per segment, its supported points and the axis each one's normal lies along.
    #[derive(Clone, Default)]
    struct Bucket {
        points: Vec<Vector3<f64>>,
        normal_axes: Vec<Option<Axis>>,
    }
    let mut per_segment = vec![Bucket::default(); segmentation.count()];
    for (i, (label, point)) in segmentation.labels.iter().zip(points_in_room).enumerate() {
        if let (Some(p), Some(bucket), true) =
            (point, per_segment.get_mut(*label as usize), supported[i])
        {
            bucket.points.push(*p);
            bucket.normal_axes.push(segmentation.normal_axes.get(i).copied().flatten());
        }
    }
    let planes: Vec<Plane> = per_segment
        .par_iter()
        .enumerate()
        .filter_map(|(label, bucket)| {
            let mut plane = plane_from_surface(&bucket.points, &bucket.normal_axes, noise, params)?;
            plane.segments = vec![label as u32];
            Some(plane)
        })
        .collect();
    merge_planes(planes, params)
}

/// Per pixel of a `(width, height)` grid: whether it has a point and at least `min_share` of
/// the other pixels within `radius` (a square window, columns wrapping, rows clipped) have one
/// too. Window sums along each row first, then over the window's rows.
fn supported_points(
    (width, height): (usize, usize),
    points: &[Option<Vector3<f64>>],
    radius: usize,
    min_share: f64,
) -> Vec<bool> {
    let has: Vec<bool> = points.iter().map(Option::is_some).collect();
    if radius == 0 || width == 0 {
        return has;
    }
    let r = radius.min((width - 1) / 2);
    // Row sums over the window in u (wrapping), then column sums over the window in v.
    let mut row_counts = vec![0u32; width * height];
    for v in 0..height {
        let row = &has[v * width..(v + 1) * width];
        let mut sum: u32 = (0..=2 * r).map(|k| u32::from(row[(k + width - r) % width])).sum();
        for u in 0..width {
            row_counts[v * width + u] = sum;
            sum += u32::from(row[(u + r + 1) % width]);
            sum -= u32::from(row[(u + width - r) % width]);
        }
    }
    let mut supported = vec![false; width * height];
    for v in 0..height {
        let (v0, v1) = (v.saturating_sub(r), (v + r).min(height - 1));
        let others = ((v1 - v0 + 1) * (2 * r + 1) - 1) as f64;
        for u in (0..width).filter(|&u| has[v * width + u]) {
            let count: u32 = (v0..=v1).map(|k| row_counts[k * width + u]).sum();
            supported[v * width + u] = f64::from(count - 1) >= min_share * others;
        }
    }
    supported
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

/// A 0.2 m vertical baseline on a 512-row pair, for tests.
#[cfg(test)]
pub(crate) fn test_noise() -> StereoNoise {
    StereoNoise {
        baseline_m: 0.2,
        baseline_dir: Vector3::z(),
        rad_per_px: std::f64::consts::PI / 512.0,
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
        let plane =
            plane_from_points(&points, &test_noise(), &PlaneParams::default()).expect("a plane");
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
                    // A 0.2 m patch, small enough that the snap stays within inlier_distance_m.
                    let (x, y) = ((i % 20) as f64 * 0.01 - 0.1, (i / 20) as f64 * 0.01 - 0.1);
                    Vector3::new(x, y, -1.5 + angle.tan() * x)
                })
                .collect()
        };
        let params = PlaneParams::default();
        assert!(plane_from_points(&tilted(0.19), &test_noise(), &params).is_some());
        assert!(plane_from_points(&tilted(0.21), &test_noise(), &params).is_none());
    }

    #[test]
    fn a_face_is_bounded_by_the_points_that_face_along_it() {
        // A cabinet's side at x = −1.7 (y from −0.9 to 0.3, z from −1.5 to −0.5), and in its
        // fit's band the floor beside its foot running on to y = −1.3, as a segment that
        // crossed the edge holds them.
        let mut points = Vec::new();
        let mut axes = Vec::new();
        for i in 0..60 {
            for k in 0..50 {
                points.push(Vector3::new(
                    -1.7,
                    -0.9 + 1.2 * i as f64 / 59.0,
                    -1.5 + k as f64 / 49.0,
                ));
                axes.push(Some(Axis::X));
            }
        }
        for i in 0..200 {
            let y = -1.3 + 1.6 * (i % 100) as f64 / 99.0;
            points.push(Vector3::new(-1.7 + 0.01 * (i / 100) as f64, y, -1.5));
            axes.push(Some(Axis::Z));
        }
        let params = PlaneParams::default();
        let face = plane_from_surface(&points, &axes, &test_noise(), &params).expect("a plane");
        assert_eq!(face.axis, Axis::X);
        assert!((face.bounds_min_m.y + 0.9).abs() < 0.02, "{:?}", face.bounds_min_m);
        // Without the normals the floor's points stretch the face past its corner.
        let stretched = plane_from_points(&points, &test_noise(), &params).expect("a plane");
        assert!(stretched.bounds_min_m.y < -1.0, "{:?}", stretched.bounds_min_m);
    }

    #[test]
    fn lone_points_in_a_masked_band_have_no_support() {
        // A 12×8 grid: the left half has points, the right half only one.
        let (w, h) = (12, 8);
        let mut points = vec![None; w * h];
        for v in 0..h {
            for u in 0..6 {
                points[v * w + u] = Some(Vector3::new(1.0, 0.0, 0.0));
            }
        }
        points[4 * w + 9] = Some(Vector3::new(1.0, 0.0, 0.0));
        let supported = supported_points((w, h), &points, 2, 0.8);
        assert!(supported[4 * w + 2], "inside the filled half");
        assert!(!supported[4 * w + 9], "the lone point");
        assert!(!supported[4 * w + 5], "the filled half's edge: 14 of 24 neighbours");
        assert!(supported[4 * w + 3], "two columns in: 19 of 24 neighbours");
        // Columns wrap: the left edge sees no points beyond u = 0 either (u = 11 is empty).
        assert!(!supported[4 * w]);
    }

    #[test]
    fn a_strip_of_noisy_floor_under_the_camera_is_no_vertical_plane() {
        // A floor strip 1.5 m below the camera at y = 0.11, 1.2 m long and 1 cm wide, its
        // points scattered ±8 cm along their (nearly vertical) rays: the scatter fits a
        // vertical sheet y = 0.11 about 16 cm tall.
        let points: Vec<Vector3<f64>> = (0..600)
            .map(|i| {
                let x = -0.6 + 1.2 * (i % 100) as f64 / 99.0;
                let y = 0.105 + 0.01 * (i / 100) as f64 / 5.0;
                let floor = Vector3::new(x, y, -1.5);
                let jitter = 0.08 * ((i * 37 % 17) as f64 / 8.0 - 1.0);
                floor * (1.0 + jitter / floor.norm())
            })
            .collect();
        let sheet = fit_plane_tls(&points).expect("a fit");
        assert!(sheet.normal.y.abs() > 0.95, "the scatter does fit a vertical sheet");
        assert!(plane_from_points(&points, &test_noise(), &PlaneParams::default()).is_none());
        // A wall patch in front of the camera with the same scatter along its rays is kept.
        let wall: Vec<Vector3<f64>> = (0..600)
            .map(|i| {
                let p = Vector3::new(
                    -0.6 + 1.2 * (i % 30) as f64 / 29.0,
                    2.0,
                    -0.5 + (i / 30) as f64 * 0.05,
                );
                let jitter = 0.004 * ((i * 37 % 17) as f64 / 8.0 - 1.0);
                p * (1.0 + jitter / p.norm())
            })
            .collect();
        let plane = plane_from_points(&wall, &test_noise(), &PlaneParams::default());
        assert_eq!(plane.map(|p| p.axis), Some(Axis::Y));
    }

    #[test]
    fn a_plane_the_snap_leaves_far_from_its_points_is_dropped() {
        // 10° from horizontal (within the Manhattan filter's 0.2 rad) over 1.8 m: snapped to
        // z, its ends lie 15 cm off, far beyond the range noise 2 m from the camera.
        let tilt = 10f64.to_radians().tan();
        let points: Vec<Vector3<f64>> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f64 * 0.095 - 0.9, 1.2 + (i / 20) as f64 * 0.05);
                Vector3::new(x, y, -0.8 + tilt * x)
            })
            .collect();
        assert!(plane_from_points(&points, &test_noise(), &PlaneParams::default()).is_none());
        let params = PlaneParams { max_rms_over_noise: f64::INFINITY, ..PlaneParams::default() };
        assert!(plane_from_points(&points, &test_noise(), &params).is_some());
    }

    #[test]
    fn close_parallel_planes_merge_far_ones_do_not() {
        let params = PlaneParams::default();
        let patch = |x0: f64, z: f64| -> Plane {
            let points: Vec<Vector3<f64>> = (0..100)
                .map(|i| Vector3::new(x0 + (i % 10) as f64 * 0.05, (i / 10) as f64 * 0.05, z))
                .collect();
            plane_from_points(&points, &test_noise(), &params).expect("a plane")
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
        let planes = fit_planes(&segmentation, &points, &test_noise(), &PlaneParams::default());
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
