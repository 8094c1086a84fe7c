//! Block world from axis-aligned planes (layout paper §3.5, audio-visual paper §3.5): the room
//! box and object cuboids.
//!
//! - **Room box.** Per direction (−x, +x, −y, +y, −z, +z) the farthest plane on that side of the
//!   camera among the large ones (an area of at least 0.5 m² and a tenth of that side's largest
//!   plane) bounds the room; its normal already faces the camera, i.e. into the room. A small
//!   wall plane the floor or ceiling runs on past is not the wall but an object in front of one
//!   vision cannot see (a featureless wall). A side without a bounding plane is flagged, so that
//!   fusion (audio) can replace it, and placed where the floor and ceiling planes reach toward
//!   it (walls), else at the point cloud's extreme (a quantile). Planes within a tolerance of a
//!   boundary become part of it.
//! - **Objects.** Every other plane inside the room is extruded away from the camera (along its
//!   inward-pointing −normal) through the point cloud: along the extrusion, points not on the
//!   room's boundaries and inside the plane's rectangle (grown by a margin, so the object's other
//!   visible faces count) are binned, and the extrusion stops at the first empty stretch longer
//!   than a gap, or at the room boundary (reached when the run ends within the boundary
//!   tolerance plus a gap of it, since points near a boundary are not counted). Cuboids of the same object (from its top, front and
//!   side faces) overlap and are merged into their union.
//!
//! Coordinates are the room frame with the top camera at the origin. Labels and materials are
//! not assigned here.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::align::Axis;
use super::planes::{Plane, PlaneRole, merge_until_stable};

/// Tunables of [`block_world`] (lengths in metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CuboidParams {
    /// A plane can bound the room when its area is at least this, m² (a side with no such plane
    /// is taken from the point cloud: a featureless wall leaves only scraps, and a scrap near
    /// the camera's nadir put a wall 1.8 m inside the room)...
    pub min_boundary_area_m2: f64,
    /// ...and at least this fraction of its side's largest plane (a patch of the outdoors seen
    /// through a window, or of a neighbour's floor, must not move the room's floor).
    pub min_boundary_area_fraction: f64,
    /// A wall's farthest plane is not the wall when the floor's or the ceiling's plane runs on
    /// past it by more than this, metres (default 0.3): it stands in front of a wall vision
    /// cannot see, and the side is placed where they reach (flagged as bounded by no plane, like
    /// a wall with no plane at all)...
    pub floor_overrun_m: f64,
    /// ...and the plane covers less than this share of the wall the floor and ceiling span
    /// (default 0.5; with only one of them seen, less than this share of its width).
    pub overrun_max_wall_share: f64,
    /// Planes this close to a boundary, facing the same way, are part of it; points this close
    /// to a boundary do not count as object occupancy.
    pub boundary_tolerance_m: f64,
    /// A side without a plane is placed at this quantile of the points' extent in that direction.
    pub fallback_quantile: f64,
    /// Object planes smaller than this make no cuboid, m².
    pub min_object_area_m2: f64,
    /// Length of an occupancy bin along the extrusion.
    pub bin_m: f64,
    /// Points a bin needs to count as occupied.
    pub min_bin_points: usize,
    /// The extrusion stops at the first run of empty bins at least this long.
    pub gap_m: f64,
    /// The plane's rectangle is grown by this in both in-plane axes when collecting occupancy.
    pub footprint_margin_m: f64,
    /// Thinnest cuboid (a face with nothing seen behind it).
    pub min_thickness_m: f64,
    /// Two cuboids merge when their intersection holds at least this share of the smaller one's
    /// volume.
    pub merge_overlap: f64,
}

impl Default for CuboidParams {
    fn default() -> Self {
        Self {
            min_boundary_area_m2: 0.5,
            min_boundary_area_fraction: 0.1,
            floor_overrun_m: 0.3,
            overrun_max_wall_share: 0.5,
            boundary_tolerance_m: 0.1,
            fallback_quantile: 0.995,
            min_object_area_m2: 0.02,
            bin_m: 0.02,
            min_bin_points: 2,
            gap_m: 0.12,
            footprint_margin_m: 0.05,
            min_thickness_m: 0.05,
            merge_overlap: 0.3,
        }
    }
}

/// Why no block world could be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CuboidError {
    #[error("side {side} of the room has neither a plane nor points")]
    NoEvidence { side: &'static str },
}

/// The six sides in the order `-x, +x, -y, +y, -z, +z`.
pub const SIDES: [&str; 6] = ["-x", "+x", "-y", "+y", "-z", "+z"];

/// One side of the room box.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoomSide {
    /// `-x`, `+x`, …
    pub name: &'static str,
    pub axis: Axis,
    /// The boundary's coordinate along `axis`, metres.
    pub offset_m: f64,
    /// Id of the plane that bounds it; `None` when it came from the point cloud.
    pub plane: Option<usize>,
    /// Ids of all planes that are part of this boundary.
    pub planes: Vec<usize>,
    /// A wall's: how far the floor's and the ceiling's planes reach toward it (the farther of
    /// the two), when either has one.
    pub reach_m: Option<f64>,
}

/// The room box: inward-facing boundaries.
#[derive(Debug, Clone, PartialEq)]
pub struct RoomBox {
    pub min_m: Vector3<f64>,
    pub max_m: Vector3<f64>,
    pub sides: Vec<RoomSide>,
}

/// An object cuboid (faces pointing outward).
#[derive(Debug, Clone, PartialEq)]
pub struct Cuboid {
    pub id: usize,
    pub min_m: Vector3<f64>,
    pub max_m: Vector3<f64>,
    /// Ids of the planes it was extruded from.
    pub planes: Vec<usize>,
}

impl Cuboid {
    pub fn volume_m3(&self) -> f64 {
        let d = self.max_m - self.min_m;
        d.x.max(0.0) * d.y.max(0.0) * d.z.max(0.0)
    }
}

/// The block-world model: planes with their roles, the room box, the object cuboids.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockWorld {
    pub planes: Vec<Plane>,
    pub room: RoomBox,
    pub cuboids: Vec<Cuboid>,
}

/// Builds the block world of the module docs from planes (room frame, normals facing the
/// camera at the origin) and the point cloud they came from.
///
/// ```
/// use avrecon::core::vision::align::Axis;
/// use avrecon::core::vision::cuboids::{block_world, CuboidParams};
/// use avrecon::core::vision::planes::{Plane, PlaneRole};
/// use nalgebra::Vector3;
/// // Six walls of a 4 × 4 × 3 m room, the camera 1 m below its centre.
/// let wall = |axis: Axis, offset: f64| {
///     let a = axis.index();
///     let (mut lo, mut hi) = (Vector3::new(-2.0, -2.0, -2.0), Vector3::new(2.0, 2.0, 1.0));
///     lo[a] = offset;
///     hi[a] = offset;
///     Plane { id: 0, axis, offset_m: offset, normal: -axis.unit() * offset.signum(),
///             fitted_normal: -axis.unit() * offset.signum(), bounds_min_m: lo, bounds_max_m: hi,
///             inliers: 1000, rms_m: 0.0, role: PlaneRole::Object, segments: vec![] }
/// };
/// let mut planes: Vec<Plane> = [(Axis::X, -2.0), (Axis::X, 2.0), (Axis::Y, -2.0),
///     (Axis::Y, 2.0), (Axis::Z, -2.0), (Axis::Z, 1.0)].iter().map(|&(a, o)| wall(a, o)).collect();
/// for (id, p) in planes.iter_mut().enumerate() { p.id = id; }
/// let world = block_world(&planes, &[], &CuboidParams::default()).expect("closed room");
/// assert_eq!(world.room.max_m, Vector3::new(2.0, 2.0, 1.0));
/// assert!(world.planes.iter().all(|p| p.role == PlaneRole::Boundary));
/// assert!(world.cuboids.is_empty());
/// ```
///
/// # Errors
/// [`CuboidError::NoEvidence`] when a side has neither a plane nor points.
pub fn block_world(
    planes: &[Plane],
    points_in_room: &[Vector3<f64>],
    params: &CuboidParams,
) -> Result<BlockWorld, CuboidError> {
    let mut planes = planes.to_vec();
    let mut room = room_box(&planes, points_in_room, params)?;
    let cuboids = furnish(&mut planes, &mut room, points_in_room, params);
    Ok(BlockWorld { planes, room, cuboids })
}

/// The room box of the module docs: per side the farthest large plane, else the point cloud's
/// extreme (the sides' plane lists are filled by [`furnish`]).
///
/// # Errors
/// [`CuboidError::NoEvidence`] when a side has neither a plane nor points.
pub fn room_box(
    planes: &[Plane],
    points_in_room: &[Vector3<f64>],
    params: &CuboidParams,
) -> Result<RoomBox, CuboidError> {
    // The bounding plane per side, floor and ceiling first: a wall's is checked against them.
    let mut bounding: [Option<&Plane>; 6] = [None; 6];
    // Per wall side how far the floor and ceiling planes reach toward it, and whether they run
    // on past its plane.
    let mut reach_to: [Option<f64>; 6] = [None; 6];
    let mut overrun: [bool; 6] = [false; 6];
    for k in [4, 5, 0, 1, 2, 3] {
        let axis = Axis::from_index(k / 2).unwrap_or(Axis::X);
        let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
        let on_side: Vec<&Plane> =
            planes.iter().filter(|p| p.axis == axis && p.side() == sign).collect();
        let largest = on_side.iter().map(|p| p.area_m2()).fold(0.0, f64::max);
        let least = params.min_boundary_area_m2.max(params.min_boundary_area_fraction * largest);
        let farthest = on_side
            .into_iter()
            .filter(|p| p.area_m2() >= least)
            .max_by(|a, b| a.offset_m.abs().total_cmp(&b.offset_m.abs()));
        // A small wall plane the floor or the ceiling runs on past is something in front of a
        // wall vision cannot see (a featureless one): the wall is where they reach. (A large
        // one stays: a mirror in it shows the floor running on.)
        let a = axis.index();
        let horizontal: Vec<&Plane> = [bounding[4], bounding[5]].into_iter().flatten().collect();
        if a < 2 && !horizontal.is_empty() {
            let reach = |z: &&Plane| if sign > 0.0 { z.bounds_max_m[a] } else { z.bounds_min_m[a] };
            let reach = sign * horizontal.iter().map(|z| sign * reach(z)).fold(f64::MIN, f64::max);
            reach_to[k] = Some(reach);
            let across = 1 - a; // the other horizontal axis
            let span = |p: &Plane| p.bounds_max_m[across] - p.bounds_min_m[across];
            let share = params.overrun_max_wall_share;
            // Small against the wall: by area between floor and ceiling when both are seen,
            // else by its width against the one that is (a white ceiling often has no plane).
            let small = |p: &Plane| match (bounding[4], bounding[5]) {
                (Some(floor), Some(ceiling)) => {
                    p.area_m2() < share * span(floor) * (ceiling.offset_m - floor.offset_m)
                }
                _ => span(p) < share * span(horizontal[0]),
            };
            overrun[k] = farthest
                .is_some_and(|p| small(p) && sign * (reach - p.offset_m) > params.floor_overrun_m);
        }
        bounding[k] = farthest.filter(|_| !overrun[k]);
    }
    let mut sides = Vec::with_capacity(6);
    for (k, name) in SIDES.iter().enumerate() {
        let axis = Axis::from_index(k / 2).unwrap_or(Axis::X);
        let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
        // A wall no plane bounds is where the floor and ceiling reach, else the points' extent.
        let (offset_m, plane) = match (bounding[k], reach_to[k]) {
            (Some(p), _) => (p.offset_m, Some(p.id)),
            (None, Some(reach)) => (reach, None),
            (None, None) => {
                let mut values: Vec<f64> =
                    points_in_room.iter().map(|p| sign * p[axis.index()]).collect();
                if values.is_empty() {
                    return Err(CuboidError::NoEvidence { side: name });
                }
                values.sort_by(f64::total_cmp);
                let at = (params.fallback_quantile.clamp(0.0, 1.0) * (values.len() - 1) as f64)
                    .round() as usize;
                (sign * values[at.min(values.len() - 1)], None)
            }
        };
        let reach_m = reach_to[k];
        sides.push(RoomSide { name, axis, offset_m, plane, planes: Vec::new(), reach_m });
    }
    let min_m = Vector3::new(sides[0].offset_m, sides[2].offset_m, sides[4].offset_m);
    let max_m = Vector3::new(sides[1].offset_m, sides[3].offset_m, sides[5].offset_m);
    Ok(RoomBox { min_m, max_m, sides })
}

/// Furnishes a room box: every plane within the boundary tolerance of a side (facing the same
/// way) becomes part of that boundary and is listed on the side; every other plane is an object
/// face, extruded through the occupancy points into a cuboid; overlapping cuboids are merged.
/// Returns the cuboids, ids `0..n`. (Fusion calls this again with the fused room.)
pub fn furnish(
    planes: &mut [Plane],
    room: &mut RoomBox,
    points_in_room: &[Vector3<f64>],
    params: &CuboidParams,
) -> Vec<Cuboid> {
    for side in room.sides.iter_mut() {
        side.planes.clear();
    }
    for plane in planes.iter_mut() {
        let k = 2 * plane.axis.index() + usize::from(plane.side() > 0.0);
        if (plane.offset_m - room.sides[k].offset_m).abs() <= params.boundary_tolerance_m {
            plane.role = PlaneRole::Boundary;
            room.sides[k].planes.push(plane.id);
        } else {
            plane.role = PlaneRole::Object;
        }
    }
    // Occupancy points: inside the room and off its boundaries.
    let tol = params.boundary_tolerance_m;
    let occupancy: Vec<Vector3<f64>> = points_in_room
        .iter()
        .filter(|p| (0..3).all(|i| p[i] > room.min_m[i] + tol && p[i] < room.max_m[i] - tol))
        .copied()
        .collect();
    let mut cuboids: Vec<Cuboid> = planes
        .iter()
        .filter(|p| p.role == PlaneRole::Object && p.area_m2() >= params.min_object_area_m2)
        .filter_map(|p| extrude(p, room, &occupancy, params))
        .collect();
    merge_cuboids(&mut cuboids, params.merge_overlap);
    for (id, c) in cuboids.iter_mut().enumerate() {
        c.id = id;
    }
    cuboids
}

/// The cuboid of one object plane, or `None` when the plane lies outside the room.
fn extrude(
    plane: &Plane,
    room: &RoomBox,
    occupancy: &[Vector3<f64>],
    params: &CuboidParams,
) -> Option<Cuboid> {
    let a = plane.axis.index();
    let (b, c) = plane.in_plane_axes();
    // Away from the camera: −normal.
    let sign = plane.side();
    let boundary = if sign > 0.0 { room.max_m[a] } else { room.min_m[a] };
    let limit = sign * (boundary - plane.offset_m);
    if limit.is_nan() || limit <= params.boundary_tolerance_m {
        return None;
    }
    let m = params.footprint_margin_m;
    let inside = |p: &Vector3<f64>, k: usize| {
        p[k] >= plane.bounds_min_m[k] - m && p[k] <= plane.bounds_max_m[k] + m
    };
    let bin = params.bin_m.max(1e-3);
    let bins = (limit / bin).ceil() as usize + 1;
    let mut counts = vec![0usize; bins];
    for p in occupancy.iter().filter(|p| inside(p, b) && inside(p, c)) {
        let t = sign * (p[a] - plane.offset_m);
        if t >= -bin && t <= limit {
            counts[((t.max(0.0) / bin) as usize).min(bins - 1)] += 1;
        }
    }
    let max_gap = (params.gap_m / bin).ceil() as usize;
    let (mut last, mut gap) = (0usize, 0usize);
    for (k, &n) in counts.iter().enumerate() {
        if n >= params.min_bin_points.max(1) {
            last = k;
            gap = 0;
        } else {
            gap += 1;
            if gap >= max_gap {
                break;
            }
        }
    }
    let mut depth = ((last + 1) as f64 * bin).clamp(params.min_thickness_m.min(limit), limit);
    // Points near the boundary do not count, so a run that ends there reaches it (an object
    // standing on the floor or against a wall).
    if limit - depth <= params.boundary_tolerance_m + params.gap_m {
        depth = limit;
    }
    let (mut min_m, mut max_m) = (plane.bounds_min_m, plane.bounds_max_m);
    let far = plane.offset_m + sign * depth;
    min_m[a] = plane.offset_m.min(far);
    max_m[a] = plane.offset_m.max(far);
    let min_m = min_m.sup(&room.min_m);
    let max_m = max_m.inf(&room.max_m);
    Some(Cuboid { id: 0, min_m, max_m, planes: vec![plane.id] })
}

fn intersection_volume(a: &Cuboid, b: &Cuboid) -> f64 {
    let d = a.max_m.inf(&b.max_m) - a.min_m.sup(&b.min_m);
    d.x.max(0.0) * d.y.max(0.0) * d.z.max(0.0)
}

/// Merges overlapping cuboids into their unions until none overlap enough.
fn merge_cuboids(cuboids: &mut Vec<Cuboid>, overlap: f64) {
    let overlapping = |a: &Cuboid, b: &Cuboid| {
        let smaller = a.volume_m3().min(b.volume_m3());
        smaller > 0.0 && intersection_volume(a, b) >= overlap * smaller
    };
    merge_until_stable(cuboids, overlapping, |into, other| {
        into.min_m = into.min_m.inf(&other.min_m);
        into.max_m = into.max_m.sup(&other.max_m);
        into.planes.extend(other.planes);
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::vision::planes::{PlaneParams, fit_planes, test_noise, test_plane};
    use crate::core::vision::segment::{SegmentParams, points_from_range, segment, test_scene};

    #[test]
    fn box_room_and_its_box_are_recovered() {
        check_box_room(0.004, 3);
    }

    #[test]
    fn box_room_and_its_box_are_recovered_with_centimetre_depth_noise() {
        // The box's narrow top and side faces merge into one segment that fails the Manhattan
        // filter; the front face alone, extruded through the occupancy, still gives the box.
        check_box_room(0.01, 1);
    }

    fn check_box_room(noise_m: f64, min_object_planes: usize) {
        let scene = test_scene::render(512, noise_m);
        let segmentation =
            segment(scene.image, &scene.rgb, &scene.range_m, &SegmentParams::default())
                .expect("sizes");
        let points = points_from_range(scene.image, &scene.range_m);
        let planes = fit_planes(&segmentation, &points, &test_noise(), &PlaneParams::default());
        let cloud: Vec<Vector3<f64>> = points.iter().flatten().copied().collect();
        let world = block_world(&planes, &cloud, &CuboidParams::default()).expect("room");
        let want_min = Vector3::from(test_scene::ROOM_MIN);
        let want_max = Vector3::from(test_scene::ROOM_MAX);
        let room_error = (world.room.min_m - want_min)
            .abs()
            .max()
            .max((world.room.max_m - want_max).abs().max());
        eprintln!(
            "room {:?} – {:?}: worst wall error {room_error:.4} m",
            world.room.min_m, world.room.max_m
        );
        assert!(world.room.sides.iter().all(|s| s.plane.is_some()));
        assert!(room_error < 0.01, "wall off by {room_error} m");
        for c in &world.cuboids {
            eprintln!("cuboid {} {:?} – {:?} from planes {:?}", c.id, c.min_m, c.max_m, c.planes);
        }
        let box_min = Vector3::from(test_scene::BOX_MIN);
        let box_max = Vector3::from(test_scene::BOX_MAX);
        let errors: Vec<f64> = world
            .cuboids
            .iter()
            .map(|c| (c.min_m - box_min).abs().max().max((c.max_m - box_max).abs().max()))
            .collect();
        let best = errors.iter().copied().fold(f64::INFINITY, f64::min);
        eprintln!("box: worst face error {best:.4} m");
        assert!(best < 0.05, "box off by {best} m");
        // Nothing else of any size.
        let others =
            world.cuboids.iter().zip(&errors).filter(|(c, e)| **e > 0.05 && c.volume_m3() > 0.001);
        assert_eq!(others.count(), 0, "spurious cuboids");
        // Planes of the box are objects, the walls boundaries.
        let objects = world.planes.iter().filter(|p| p.role == PlaneRole::Object).count();
        assert!(objects >= min_object_planes, "box faces: {objects}");
    }

    #[test]
    fn a_small_patch_beyond_the_floor_does_not_move_it() {
        // A 4 × 4 × 3 m room, and 0.8 × 0.8 m of something seen 0.3 m below its floor (the
        // outdoors through a window): above the 0.5 m² floor but under a tenth of the floor's
        // 16 m², so the floor stays.
        let plane = |axis, offset, lo, hi| test_plane(0, axis, offset, lo, hi);
        let (lo, hi) = ([-2.0, -2.0, -2.0], [2.0, 2.0, 1.0]);
        let mut planes: Vec<Plane> = [
            (Axis::X, -2.0),
            (Axis::X, 2.0),
            (Axis::Y, -2.0),
            (Axis::Y, 2.0),
            (Axis::Z, -2.0),
            (Axis::Z, 1.0),
        ]
        .iter()
        .map(|&(a, o)| plane(a, o, lo, hi))
        .collect();
        planes.push(plane(Axis::Z, -2.3, [2.2, 0.0, 0.0], [3.0, 0.8, 0.0]));
        for (id, p) in planes.iter_mut().enumerate() {
            p.id = id;
        }
        let world = block_world(&planes, &[], &CuboidParams::default()).expect("closed room");
        assert_eq!(world.room.min_m.z, -2.0);
        let all = CuboidParams { min_boundary_area_fraction: 0.0, ..CuboidParams::default() };
        let world = block_world(&planes, &[], &all).expect("closed room");
        assert_eq!(world.room.min_m.z, -2.3, "without the fraction the patch wins");

        // No +y wall plane (featureless), a 1 × 0.7 m table front at y = 1 that floor and
        // ceiling run on past: the side is where they reach, bounded by no plane.
        let mut planes: Vec<Plane> =
            planes.into_iter().filter(|p| p.id != 3 && p.id != 6).collect();
        planes.push(plane(Axis::Y, 1.0, [0.0, 0.0, -2.0], [1.0, 0.0, -1.3]));
        for (id, p) in planes.iter_mut().enumerate() {
            p.id = id;
        }
        let world = block_world(&planes, &[], &CuboidParams::default()).expect("closed room");
        assert_eq!((world.room.max_m.y, world.room.sides[3].plane), (2.0, None));

        // The same with no ceiling plane (a white ceiling): the floor alone runs on past the
        // table front, which is narrow against the floor's width.
        let planes: Vec<Plane> = planes.into_iter().filter(|p| p.id != 4).collect();
        let points = [Vector3::new(-1.9, -1.9, -1.9), Vector3::new(1.9, 1.9, 0.9)];
        let world = block_world(&planes, &points, &CuboidParams::default()).expect("a room");
        assert_eq!((world.room.max_m.y, world.room.sides[3].plane), (2.0, None));
    }

    #[test]
    fn a_missing_side_falls_back_to_the_points() {
        let points: Vec<Vector3<f64>> = (0..1000)
            .map(|i| Vector3::new((i % 10) as f64 * 0.3 - 1.5, (i / 100) as f64 * 0.3 - 1.0, -1.2))
            .collect();
        let world = block_world(&[], &points, &CuboidParams::default()).expect("from points");
        assert!(world.room.sides.iter().all(|s| s.plane.is_none()));
        assert!((world.room.max_m.x - 1.2).abs() < 1e-9 && (world.room.min_m.x + 1.5).abs() < 1e-9);
        assert!(matches!(
            block_world(&[], &[], &CuboidParams::default()),
            Err(CuboidError::NoEvidence { side: "-x" })
        ));
    }
}
