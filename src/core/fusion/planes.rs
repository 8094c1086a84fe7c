//! Sound's reflection points as planes (the audio-visual paper §3.5), and their merging with
//! vision's planes. Pure functions on the vision half's depth and segmentation and the audio
//! half's accepted reflection points, all in the room frame with the top camera at the origin.
//!
//! A reflection point is projected onto the segmentation of the aligned top image; when its
//! segment's points fit a plane within the generous angle of the reflector's axis
//! ([`FusionParams::segment_max_axis_angle_rad`]), the plane at sound's offset over the
//! segment's pixels (their rays cut by that plane) stands for it, else a square patch
//! ([`FusionParams::patch_m`]) at the point. Sound's planes then merge with vision's parallel
//! ones of the same surface, keeping sound's offset (it ranges to millimetres).

use nalgebra::Vector3;
use serde::Serialize;

use super::sides::FusionParams;
use crate::core::vision::align::Axis;
use crate::core::vision::depth::DepthMap;
use crate::core::vision::equirect::Equirect;
use crate::core::vision::planes::{
    Plane, PlaneParams, PlaneRole, StereoNoise, absorb, merge_until_stable, plane_from_points,
    quantile,
};
use crate::core::vision::segment::Segmentation;

/// An accepted reflection point of sound, in the room frame (top camera at the origin), with
/// the reflector's plane normal and confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AudioPoint {
    /// Index of the reflector in the result's `reflectors`.
    pub reflector: usize,
    pub point_m: Vector3<f64>,
    pub normal: Vector3<f64>,
    pub confidence: f64,
}

/// How a reflection point's plane got its rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Extent {
    /// No plane: the reflector is too far from every axis, or its plane runs through the camera.
    None,
    /// Over the pixels of the segment the point projects onto.
    Segment,
    /// A square patch at the point.
    Patch,
}

/// What became of one reflection point.
#[derive(Debug, Clone, PartialEq)]
pub struct PointPlane {
    /// The plane the point stands for, an object plane at sound's offset.
    pub plane: Option<Plane>,
    /// The segment the point projects onto.
    pub segment: Option<u32>,
    /// How the plane got its extent; `None` for a normal that names no axis at all.
    pub extent: Option<Extent>,
}

/// The plane sound's reflection point stands for (module docs). `evidence_stride` thins the
/// segment's pixels whose rays are cut by the plane (1 = every pixel).
///
/// ```
/// use avrecon::core::fusion::planes::{AudioPoint, Extent, plane_of_point};
/// use avrecon::core::fusion::sides::FusionParams;
/// use avrecon::core::vision::depth::DepthMap;
/// use avrecon::core::vision::planes::{PlaneParams, StereoNoise};
/// use avrecon::core::vision::segment::Segmentation;
/// use nalgebra::Vector3;
/// // No range anywhere: a reflection point 2 m along +x becomes a 0.5 m patch there.
/// let (w, h) = (16, 8);
/// let depth = DepthMap { width: w, height: h, range_m: vec![f32::NAN; w * h] };
/// let segmentation =
///     Segmentation { width: w, height: h, labels: vec![0; w * h], sizes: vec![w * h], normal_axes: Vec::new() };
/// let point = AudioPoint {
///     reflector: 0,
///     point_m: Vector3::new(2.0, 0.0, 0.0),
///     normal: Vector3::new(-1.0, 0.0, 0.0),
///     confidence: 0.8,
/// };
/// let noise =
///     StereoNoise { baseline_m: 0.2, baseline_dir: Vector3::z(), rad_per_px: std::f64::consts::PI / 8.0 };
/// let found = plane_of_point(
///     &point, &depth, &segmentation, &noise, &FusionParams::default(), &PlaneParams::default(), 1,
/// );
/// assert_eq!(found.extent, Some(Extent::Patch));
/// let plane = found.plane.unwrap();
/// assert_eq!(plane.offset_m, 2.0);
/// assert!((plane.bounds_max_m.y - plane.bounds_min_m.y - 0.5).abs() < 1e-12);
/// ```
pub fn plane_of_point(
    point: &AudioPoint,
    depth: &DepthMap,
    segmentation: &Segmentation,
    noise: &StereoNoise,
    fusion: &FusionParams,
    planes: &PlaneParams,
    evidence_stride: usize,
) -> PointPlane {
    let n = point.normal;
    let p = point.point_m;
    let a = (0..3).max_by(|&i, &j| n[i].abs().total_cmp(&n[j].abs())).unwrap_or(0);
    let tilt = (n[a].abs() / n.norm().max(1e-12)).clamp(0.0, 1.0).acos();
    let Some(axis) = Axis::from_index(a) else {
        return PointPlane { plane: None, segment: None, extent: None };
    };
    if tilt > fusion.segment_max_axis_angle_rad || p[a].abs() < 1e-3 || !tilt.is_finite() {
        return PointPlane { plane: None, segment: None, extent: Some(Extent::None) };
    }
    let offset = p[a];
    let image = Equirect::new(depth.width, depth.height);
    let w = image.width;
    let segment = image.nearest_index(&p).map(|i| segmentation.labels[i]);
    let pixels: Vec<usize> = match segment {
        Some(label) => {
            (0..segmentation.labels.len()).filter(|&i| segmentation.labels[i] == label).collect()
        }
        None => Vec::new(),
    };
    let seen: Vec<Vector3<f64>> =
        pixels.iter().filter_map(|&i| depth.point_in_top(i % w, i / w)).collect();
    let generous =
        PlaneParams { max_axis_angle_rad: fusion.segment_max_axis_angle_rad, ..planes.clone() };
    let aligned = plane_from_points(&seen, noise, &generous).is_some_and(|q| q.axis == axis);
    // The segment's pixels' rays cut by sound's plane, on the camera's side of the plane.
    let mut cut: [Vec<f64>; 3] = Default::default();
    if aligned {
        for &i in pixels.iter().step_by(evidence_stride.max(1)) {
            let d = image.ray((i % w) as f64, (i / w) as f64);
            let t = offset / d[a];
            if d[a].abs() > 1e-9 && t > 0.0 {
                let q = d * t;
                for k in 0..3 {
                    cut[k].push(q[k]);
                }
            }
        }
    }
    let normal = -axis.unit() * offset.signum();
    let (mut min_m, mut max_m) = (p, p);
    let extent = if aligned && cut[a].len() >= 3 {
        for k in (0..3).filter(|&k| k != a) {
            min_m[k] = quantile(&mut cut[k], planes.bounds_quantile);
            max_m[k] = quantile(&mut cut[k], 1.0 - planes.bounds_quantile);
        }
        Extent::Segment
    } else {
        let half = 0.5 * fusion.patch_m;
        for k in (0..3).filter(|&k| k != a) {
            (min_m[k], max_m[k]) = (p[k] - half, p[k] + half);
        }
        Extent::Patch
    };
    (min_m[a], max_m[a]) = (offset, offset);
    let plane = Plane {
        id: 0,
        axis,
        offset_m: offset,
        normal,
        fitted_normal: normal,
        bounds_min_m: min_m,
        bounds_max_m: max_m,
        inliers: seen.len().max(1),
        rms_m: 0.0,
        role: PlaneRole::Object,
        segments: segment.into_iter().collect(),
    };
    PointPlane { plane: Some(plane), segment, extent: Some(extent) }
}

/// Merges the planes of one surface until none is left to merge, where at least one of the two
/// is sound's (`heard`): same axis and side, offsets within [`FusionParams::tolerance`], and
/// rectangles no farther apart than `merge_gap_m` in the plane. The merged plane takes sound's
/// offset when exactly one of the two was heard; `join` merges their payloads.
pub fn merge_with_heard<T>(
    items: &mut Vec<(Plane, T)>,
    heard: impl Fn(&T) -> bool,
    join: impl Fn(&mut T, T),
    fusion: &FusionParams,
    merge_gap_m: f64,
) {
    let same_surface = |a: &(Plane, T), b: &(Plane, T)| {
        let (pa, pb) = (&a.0, &b.0);
        let (u, v) = pa.in_plane_axes();
        (heard(&a.1) || heard(&b.1))
            && pa.axis == pb.axis
            && pa.side() == pb.side()
            && (pa.offset_m - pb.offset_m).abs()
                <= fusion.tolerance(pa.offset_m.abs().max(pb.offset_m.abs()))
            && [u, v].iter().all(|&k| {
                let gap = (pa.bounds_min_m[k] - pb.bounds_max_m[k])
                    .max(pb.bounds_min_m[k] - pa.bounds_max_m[k]);
                gap <= merge_gap_m
            })
    };
    merge_until_stable(items, same_surface, |into, other| {
        // Sound's offset where one of the two is sound's (it ranges to millimetres).
        let offset = match (heard(&into.1), heard(&other.1)) {
            (true, false) => Some(into.0.offset_m),
            (false, true) => Some(other.0.offset_m),
            _ => None,
        };
        absorb(&mut into.0, other.0);
        if let Some(offset) = offset {
            let a = into.0.axis.index();
            into.0.offset_m = offset;
            (into.0.bounds_min_m[a], into.0.bounds_max_m[a]) = (offset, offset);
        }
        join(&mut into.1, other.1);
    });
}
