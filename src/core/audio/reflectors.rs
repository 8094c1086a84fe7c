//! From picked arrivals to acoustic reflectors (paper §3.4, corrected): image sources, reflector
//! planes, specular points, higher-order echoes kept but rejected, a planar array's up/down
//! ambiguity, and the audio-only room box.
//!
//! All positions are in the **array frame** (origin at the array centre, axes of the array,
//! metres); `source_m` is the loudspeaker there. A reflection arriving `toa_s` after the
//! emission from unit direction `u` comes from the image source `I = c · toa · u`.
//!
//! - **Plane** ([`PlaneModel::Bisector`], default): the image source is the loudspeaker `S`
//!   mirrored in the reflector, so the reflector is the perpendicular bisector of `S` and `I`:
//!   normal `n = (I − S)/|I − S|` (pointing away from the room, toward the reflector), offset
//!   `n·(I + S)/2`, so `n·p = offset` on the plane. Exact for any loudspeaker position.
//!   [`PlaneModel::MidpointToArray`] is the paper's: the plane through `I/2` with normal `I/|I|`,
//!   right only when the loudspeaker sits at the array centre.
//! - **Manhattan snap** (`snap_to_axes`, default on): the delay is measured far better than the
//!   direction (a planar array's elevation near its own plane is off by degrees, which tilts the
//!   plane and moves where it crosses its axis by centimetres). An echo whose direction lies
//!   within `axis_direction_tolerance_rad` of an axis-aligned plane's image ([`aligned_snap`])
//!   is therefore given that plane, exactly perpendicular to the axis: its image is the source
//!   with that one coordinate changed, `|I| = c · toa` fixes that coordinate
//!   ([`snap_to_axis`]), and the direction only chose the axis and side.
//! - **Reflection point**: the specular point of the path `S → X → R` (receiver `R` = array
//!   centre). For `X` on the plane `|S − X| = |I − X|`, so the path length `|I − X| + |X − R|`
//!   is least, and the law of reflection holds, where the segment `R → I` crosses the plane:
//!   `X = R + s (I − R)`, `s = (offset − n·R) / (n·(I − R))`. (The paper's midpoint `I/2` is
//!   this point only when `S = R`.)
//! - **Higher orders**: peaks are taken in order of arrival; one whose delay and direction match
//!   (within tolerances) an image of `S` mirrored in a sequence of 2…`max_order` accepted
//!   planes is kept with `accepted: false` and reason `second_order` / `third_order`, and builds
//!   no geometry. With `array_height_m` the floor at `−array_height_m` counts as such a plane
//!   even when no floor reflection was picked (a table may shadow it).
//! - **Up/down**: a planar array gives `|el|` only. Of the two candidates, the one that snaps
//!   to an axis wins when only one does, the one nearer its snapped image when both snap to a
//!   wall axis (the room's axes are the array's); for two horizontal
//!   candidates `array_height_m` decides (the downward one is the floor if it lands at
//!   `−array_height_m`, impossible if below it); otherwise the upward one is kept and the
//!   reflector is marked [`ElevationSign::Ambiguous`].
//! - **Room** ([`audio_room`]): per axis, the two walls that best explain every echo read
//!   straight along that axis (snapped to it, accepted or not). Along an axis with walls `a <
//!   0 < b` and the loudspeaker at `s`, the images are `2a − s`, `2b − s` (first order), `s ±
//!   2L` (second, `L = b − a`), `2b − s + 2L`, `2a − s − 2L` (third), in general `s + 2kL`
//!   and `2a − s + 2kL`, every order the analysed echoes reach. Each pair of candidate
//!   walls — from first-order readings, the floor at `−array_height_m`, or one wall inferred
//!   from a multiple with the other (its own echo hidden in the direct sound) — scores one per
//!   other reflector a multiple explains, minus a half per reflector read as a plane beyond a
//!   wall that nothing explains (no echo comes from behind a wall), minus one for an inferred
//!   wall whose own echo would have been clear of the direct sound yet no echo was picked at
//!   its delay and azimuth, minus one for a wall placed by a planar array's reading taken with
//!   the other sign whose own-sign reading the opposite wall explains (one echo, two walls). The
//!   best pair wins (ties: fewer inferred walls, a measured floor, the farther walls); a wall
//!   from a reading of unknown elevation sign only when it scores strictly better than every
//!   pair without one. The walls are fitted from the first `early_echoes_s` (25 ms) of echoes
//!   first; a side left open is sought among all of them with the found walls held, and kept
//!   only when another echo confirms it as one of its multiples (later echoes are mostly
//!   multiples, many through a third wall). Verdicts follow: readings a multiple explains
//!   become `second_order` / `third_order` / `higher_order`, a reading beyond a wall that nothing explains `beyond_boundary`, and a
//!   planar array's floor/ceiling reading takes the sign the fit chose. Accepted reflectors
//!   that are not walls are object planes. (Taking each side's farthest plane, as before, took
//!   a floor–ceiling multiple for the ceiling whenever the ceiling's own echo came within a
//!   millisecond of the direct sound.)
//!
//! Not here: beamforming, peak picking, the room frame transform (the caller rotates and
//! translates to the room frame).

use std::f64::consts::PI;

use serde::Serialize;

use super::beamformer::direction_vector;
use super::peaks::Peak;

/// How a reflector plane is placed from its image source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PlaneModel {
    /// Perpendicular bisector of loudspeaker and image source (exact).
    #[default]
    Bisector,
    /// The paper's: through the midpoint of image source and array centre.
    MidpointToArray,
}

/// Tunables of reflector localisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectorParams {
    pub plane_model: PlaneModel,
    /// Delay tolerance of the higher-order test, seconds (default 0.15 ms ≈ 5 cm of path).
    pub order_delay_tolerance_s: f64,
    /// Azimuth tolerance of the higher-order test, radians of arc at the measured elevation
    /// (`Δaz · cos el`; default 5°).
    pub order_azimuth_tolerance_rad: f64,
    /// Elevation tolerance of the higher-order test, radians (default 20°: a planar or flat
    /// array measures elevation far worse than azimuth, and an echo arriving together with its
    /// mirror image in floor or ceiling is read between the two — seen 16–18° off on the
    /// paper's rooms).
    pub order_elevation_tolerance_rad: f64,
    /// Highest order tested (default 3; 1 disables the test).
    pub max_order: usize,
    /// A plane is axis-aligned when its normal is within this of an axis, radians (default 10°).
    pub axis_tolerance_rad: f64,
    /// An echo is an axis-aligned plane's when its direction is within this of that plane's
    /// image, radians (default 5°; see [`aligned_snap`]).
    pub axis_direction_tolerance_rad: f64,
    /// For a planar array, the elevation tolerance of that test at the array's plane, radians
    /// (default 12°; it is a tolerance on `cos el`, so much tighter away from the plane).
    pub planar_elevation_tolerance_rad: f64,
    /// How close a downward horizontal plane must be to `−array_height_m` to be the floor,
    /// metres (default 0.10); also how far past a wall a plane must lie to be beyond it.
    pub floor_tolerance_m: f64,
    /// An echo arriving within this of the direct sound may be hidden in it, seconds (default
    /// 1.5 ms: twice the peak picker's suppression radius); a wall whose own echo would have
    /// come that early may be placed from its multiples alone (see [`audio_room`]).
    pub direct_masking_s: f64,
    /// Re-place an axis-aligned plane from the delay alone (module docs, "Manhattan snap";
    /// default true). Applies to [`PlaneModel::Bisector`].
    pub snap_to_axes: bool,
    /// The room fit first uses only the echoes within this of the direct sound, where
    /// first-order echoes dominate, seconds (default 25 ms); a side it leaves open is then
    /// sought among all echoes with the walls it found held, and kept only when another echo
    /// confirms it as one of its multiples (see [`audio_room`]). Later echoes are mostly
    /// multiples, many through a third wall that the axis fit cannot model.
    pub early_echoes_s: f64,
    /// Whether a wall found only after `early_echoes_s` needs a multiple to confirm it
    /// (default true; off where the manifest fixed the window to span the room's echoes).
    pub confirm_late_walls: bool,
}

impl Default for ReflectorParams {
    fn default() -> Self {
        Self {
            plane_model: PlaneModel::Bisector,
            order_delay_tolerance_s: 0.15e-3,
            order_azimuth_tolerance_rad: 5.0_f64.to_radians(),
            order_elevation_tolerance_rad: 20.0_f64.to_radians(),
            max_order: 3,
            axis_tolerance_rad: 10.0_f64.to_radians(),
            axis_direction_tolerance_rad: 5.0_f64.to_radians(),
            planar_elevation_tolerance_rad: 12.0_f64.to_radians(),
            floor_tolerance_m: 0.10,
            direct_masking_s: 1.5e-3,
            snap_to_axes: true,
            early_echoes_s: 25.0e-3,
            confirm_late_walls: true,
        }
    }
}

/// The measurement setup in the array frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setup {
    /// Loudspeaker position, metres, array frame.
    pub source_m: [f64; 3],
    pub speed_of_sound_mps: f64,
    /// Height of the array centre above the floor, metres (SPEC §3), if known.
    pub array_height_m: Option<f64>,
    /// A planar array: it measures the direction's projection onto its plane (see
    /// [`aligned_snap`]).
    pub planar_array: bool,
}

/// A plane `normal · p = offset_m`, `normal` a unit vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Plane {
    pub normal: [f64; 3],
    pub offset_m: f64,
}

/// Why a reflector builds no geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// Explained as a second-order image of accepted planes.
    SecondOrder,
    /// Explained as a third-order image.
    ThirdOrder,
    /// Explained by the room fit as an image of order four or more of one axis's walls.
    HigherOrder,
    /// The plane would put the array centre behind the reflector.
    BehindArray,
    /// The image source coincides with the loudspeaker.
    Degenerate,
    /// Read as a plane beyond the room's boundary on its axis that no image of the room's
    /// walls explains (see [`audio_room`]).
    BeyondBoundary,
}

impl Reason {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SecondOrder => "second_order",
            Self::ThirdOrder => "third_order",
            Self::HigherOrder => "higher_order",
            Self::BehindArray => "behind_array",
            Self::Degenerate => "degenerate",
            Self::BeyondBoundary => "beyond_boundary",
        }
    }
}

/// How the elevation's sign was settled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ElevationSign {
    /// The array measured it (3D array, or a peak in the array plane).
    Measured,
    /// Only one of the two candidates gives an axis-aligned plane.
    ByAxisAlignment,
    /// Settled with `array_height_m`.
    ByArrayHeight,
    /// Matched as a higher-order image with that sign.
    ByHigherOrderMatch,
    /// Settled by the room fit: that sign's image is one of the room's (see [`audio_room`]).
    ByRoomFit,
    /// Not settled; the upward candidate is reported.
    Ambiguous,
}

/// One reflection turned into geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Reflector {
    /// From the emission, seconds.
    pub toa_s: f64,
    pub azimuth_rad: f64,
    /// With its sign as settled (see `elevation_sign`).
    pub elevation_rad: f64,
    pub amplitude: f64,
    pub image_source_m: [f64; 3],
    /// Specular reflection point on the plane; `None` when the geometry has none.
    pub point_m: Option<[f64; 3]>,
    pub plane: Plane,
    pub accepted: bool,
    pub reason: Option<Reason>,
    pub elevation_sign: ElevationSign,
    /// For a higher-order echo, the indices (into the returned list) of the planes, in order;
    /// [`ASSUMED_FLOOR`] stands for the floor placed from `array_height_m`.
    pub explained_by: Vec<usize>,
    /// How much the measurement supports it, in [0, 1], when that is not its amplitude: for an
    /// echo-labelled image ([`super::labelling`]) the fraction of microphones that heard it
    /// times how well their times fit it.
    pub support: Option<f64>,
}

/// In [`Reflector::explained_by`], the floor at `−array_height_m` (no reflector of its own).
pub const ASSUMED_FLOOR: usize = usize::MAX;

/// The SPEC §4 `reflectors` entry (degrees at the API edge).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReflectorRecord {
    pub toa_s: f64,
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub amplitude: f64,
    pub image_source_m: [f64; 3],
    pub point_m: Option<[f64; 3]>,
    pub plane: Plane,
    pub accepted: bool,
    pub reason: Option<Reason>,
}

impl Reflector {
    /// The confidence a plane from this reflector carries: its [`Reflector::support`], else
    /// its amplitude (a perfect reflector's echo scores about 1), within [0, 1].
    pub fn confidence(&self) -> f64 {
        self.support.unwrap_or(self.amplitude).clamp(0.0, 1.0)
    }

    pub fn record(&self) -> ReflectorRecord {
        ReflectorRecord {
            toa_s: self.toa_s,
            azimuth_deg: self.azimuth_rad.to_degrees(),
            elevation_deg: self.elevation_rad.to_degrees(),
            amplitude: self.amplitude,
            image_source_m: self.image_source_m,
            point_m: self.point_m,
            plane: self.plane,
            accepted: self.accepted,
            reason: self.reason,
        }
    }
}

/// What can go wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReflectorError {
    #[error("invalid {field}: {why}")]
    BadSetup { field: &'static str, why: String },
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn angle(a: [f64; 3], b: [f64; 3]) -> f64 {
    let n = norm(a) * norm(b);
    if n > 0.0 { (dot(a, b) / n).clamp(-1.0, 1.0).acos() } else { PI }
}

/// The emission time, seconds from sample 0, when the direct sound arrives at the array centre
/// at `direct_arrival_s` from a loudspeaker `source_distance_m` away.
pub fn emission_time_from_direct_s(
    direct_arrival_s: f64,
    source_distance_m: f64,
    speed_of_sound_mps: f64,
) -> f64 {
    direct_arrival_s - source_distance_m / speed_of_sound_mps
}

/// A time measured from the direct sound's arrival, referred to the emission.
pub fn toa_from_direct_reference_s(
    after_direct_s: f64,
    source_distance_m: f64,
    speed_of_sound_mps: f64,
) -> f64 {
    after_direct_s + source_distance_m / speed_of_sound_mps
}

/// The image source `c · toa · u(az, el)`, metres, array frame.
pub fn image_source_m(
    toa_s: f64,
    azimuth_rad: f64,
    elevation_rad: f64,
    speed_of_sound_mps: f64,
) -> [f64; 3] {
    scale(direction_vector(azimuth_rad, elevation_rad), speed_of_sound_mps * toa_s)
}

/// The perpendicular bisector of `source_m` and `image_m`, normal toward the image; `None` when
/// they coincide.
pub fn bisector_plane(source_m: [f64; 3], image_m: [f64; 3]) -> Option<Plane> {
    let d = sub(image_m, source_m);
    let len = norm(d);
    if len <= 1e-9 {
        return None;
    }
    let normal = scale(d, 1.0 / len);
    Some(Plane { normal, offset_m: dot(normal, scale(add(image_m, source_m), 0.5)) })
}

/// The paper's plane: through `image/2`, normal along `image`; `None` for an image at the
/// array centre.
pub fn midpoint_plane(image_m: [f64; 3]) -> Option<Plane> {
    let len = norm(image_m);
    if len <= 1e-9 {
        return None;
    }
    Some(Plane { normal: scale(image_m, 1.0 / len), offset_m: 0.5 * len })
}

/// `p` mirrored in `plane`.
pub fn mirror(plane: &Plane, p: [f64; 3]) -> [f64; 3] {
    sub(p, scale(plane.normal, 2.0 * (dot(plane.normal, p) - plane.offset_m)))
}

/// The specular point of the path source → plane → `receiver_m` given the source's image
/// `image_m` in the plane: where the segment receiver → image crosses it (module docs); `None`
/// when the segment does not cross the plane.
pub fn specular_point(plane: &Plane, receiver_m: [f64; 3], image_m: [f64; 3]) -> Option<[f64; 3]> {
    let dir = sub(image_m, receiver_m);
    let den = dot(plane.normal, dir);
    if den.abs() <= 1e-12 {
        return None;
    }
    let s = (plane.offset_m - dot(plane.normal, receiver_m)) / den;
    (0.0..=1.0).contains(&s).then(|| add(receiver_m, scale(dir, s)))
}

/// Whether a measured image direction agrees with a predicted one within the higher-order
/// test's azimuth and elevation tolerances.
fn direction_matches(measured: [f64; 3], predicted: [f64; 3], params: &ReflectorParams) -> bool {
    let (az_m, el_m) = super::beamformer::direction_angles(measured);
    let (az_p, el_p) = super::beamformer::direction_angles(predicted);
    let d_az = (az_m - az_p + PI).rem_euclid(2.0 * PI) - PI;
    (d_az * el_m.cos()).abs() <= params.order_azimuth_tolerance_rad
        && (el_m - el_p).abs() <= params.order_elevation_tolerance_rad
}

/// One candidate reading of a peak (one elevation sign).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    elevation_rad: f64,
    /// The image source: measured, or snapped with the plane.
    image_m: [f64; 3],
    /// The image source as measured (`c · toa · u`).
    measured_image_m: [f64; 3],
    /// The plane the reflector reports: from the measured direction, or its axis-aligned snap.
    plane: Option<Plane>,
    /// The axis of the snap, when the echo matched an axis-aligned plane ([`aligned_snap`]).
    axis: Option<usize>,
}

fn candidate(
    peak: &Peak,
    elevation_rad: f64,
    setup: &Setup,
    params: &ReflectorParams,
) -> Candidate {
    let image =
        image_source_m(peak.toa_s, peak.azimuth_rad, elevation_rad, setup.speed_of_sound_mps);
    let measured_plane = match params.plane_model {
        PlaneModel::Bisector => bisector_plane(setup.source_m, image),
        PlaneModel::MidpointToArray => midpoint_plane(image),
    };
    let planar = setup.planar_array || peak.elevation_ambiguous;
    let snapped = (params.snap_to_axes && params.plane_model == PlaneModel::Bisector)
        .then(|| aligned_snap(setup.source_m, image, planar, params))
        .flatten();
    match snapped {
        Some((axis, image_m, plane)) => Candidate {
            elevation_rad,
            image_m,
            measured_image_m: image,
            plane: Some(plane),
            axis: Some(axis),
        },
        None => Candidate {
            elevation_rad,
            image_m: image,
            measured_image_m: image,
            plane: measured_plane,
            axis: None,
        },
    }
}

/// The axis-aligned plane an echo comes from, if any, tested where the error is measured: per
/// axis the snapped image ([`snap_to_axis`]: as far from the array centre as the measured one,
/// on its side of the source), kept when its direction matches the measured one: within
/// `axis_direction_tolerance_rad` in azimuth (as arc) and in elevation — for a planar array,
/// which measures the direction's projection onto its plane, in the length of that projection
/// (`cos el`), within what `planar_elevation_tolerance_rad` is at the plane (an elevation read
/// 8.6° for 0° near the plane is 1 % of the projection; the same 1 % is under 1.5° at 60°).
/// Of several axes, the nearest in angle. (Testing the bisector plane's normal instead
/// magnifies the direction error by `|I| / |I − S|`, 2.7–4× when the loudspeaker stands
/// between the array and the wall: it dropped walls whose echo came in 3° off, and took
/// multiples through floor or ceiling for walls.)
fn aligned_snap(
    source_m: [f64; 3],
    image_m: [f64; 3],
    planar: bool,
    params: &ReflectorParams,
) -> Option<(usize, [f64; 3], Plane)> {
    let tol = params.axis_direction_tolerance_rad;
    let (az_m, el_m) = super::beamformer::direction_angles(image_m);
    let matches = |snapped: [f64; 3]| {
        let (az_p, el_p) = super::beamformer::direction_angles(snapped);
        let d_az = (az_m - az_p + PI).rem_euclid(2.0 * PI) - PI;
        let in_azimuth = (d_az * el_m.cos()).abs() <= tol;
        let in_elevation = if planar {
            (el_m.cos() - el_p.cos()).abs() <= 1.0 - params.planar_elevation_tolerance_rad.cos()
        } else {
            (el_m - el_p).abs() <= tol
        };
        in_azimuth && in_elevation
    };
    (0..3)
        .filter_map(|axis| snap_to_axis(source_m, image_m, axis).map(|(i, p)| (axis, i, p)))
        .filter(|(_, snapped, _)| matches(*snapped))
        .min_by(|a, b| angle(image_m, a.1).total_cmp(&angle(image_m, b.1)))
}

/// The image of `source_m` in the plane perpendicular to `axis` that lies as far from the
/// array centre as the measured `image_m` and on its side of the source: the other two
/// coordinates are the source's, so only the delay places the plane. `None` when no such plane
/// exists (the delay is shorter than the source's distance off that axis).
pub fn snap_to_axis(
    source_m: [f64; 3],
    image_m: [f64; 3],
    axis: usize,
) -> Option<([f64; 3], Plane)> {
    let off_axis: f64 = (0..3).filter(|&b| b != axis).map(|b| source_m[b] * source_m[b]).sum();
    let along = dot(image_m, image_m) - off_axis;
    if along <= 0.0 {
        return None;
    }
    let side = if image_m[axis] >= source_m[axis] { 1.0 } else { -1.0 };
    // The image's coordinate on the axis: on the measured image's side of the source.
    let mut coordinate = along.sqrt();
    if (coordinate - source_m[axis]) * side < 0.0 {
        coordinate = -coordinate;
        if (coordinate - source_m[axis]) * side < 0.0 {
            return None;
        }
    }
    let mut snapped = source_m;
    snapped[axis] = coordinate;
    let mut normal = [0.0; 3];
    normal[axis] = side;
    let wall = 0.5 * (coordinate + source_m[axis]);
    Some((snapped, Plane { normal, offset_m: side * wall }))
}

/// Images of the source in sequences of 2…`max_order` planes (no plane twice in a row), with
/// the sequence; an image that lies where the source or a lower-order image does is left out
/// (with perpendicular planes A, B the sequence A, B, A is B's own first-order image: a floor's
/// first echo after a wall's must not be taken for a third-order one).
fn higher_order_images(
    planes: &[(usize, Plane)],
    source: [f64; 3],
    max_order: usize,
) -> Vec<([f64; 3], Vec<usize>)> {
    // Images within a millimetre are the same image.
    let key = |p: [f64; 3]| p.map(|x| (x * 1000.0).round() as i64);
    let mut seen: std::collections::HashSet<[i64; 3]> = std::collections::HashSet::new();
    seen.insert(key(source));
    let mut out = Vec::new();
    let mut frontier: Vec<([f64; 3], Vec<usize>)> =
        planes.iter().map(|(i, p)| (mirror(p, source), vec![*i])).collect();
    seen.extend(frontier.iter().map(|(image, _)| key(*image)));
    for _ in 2..=max_order {
        let mut next = Vec::new();
        for (image, seq) in &frontier {
            for (i, p) in planes {
                if seq.last() != Some(i) {
                    let mut s = seq.clone();
                    s.push(*i);
                    next.push((mirror(p, *image), s));
                }
            }
        }
        // Kept in the frontier (a longer sequence may lead somewhere new), reported once.
        for (image, seq) in &next {
            if seen.insert(key(*image)) {
                out.push((*image, seq.clone()));
            }
        }
        frontier = next;
    }
    out
}

/// Turn reflections (times from the emission, see `peaks::separate_direct`) into reflectors,
/// in order of arrival.
///
/// # Errors
/// [`ReflectorError::BadSetup`] for a non-finite source or height, or a non-positive speed of
/// sound.
pub fn locate_reflectors(
    reflections: &[Peak],
    setup: &Setup,
    params: &ReflectorParams,
) -> Result<Vec<Reflector>, ReflectorError> {
    if setup.source_m.iter().any(|v| !v.is_finite()) {
        return Err(ReflectorError::BadSetup { field: "source_m", why: "not finite".into() });
    }
    if !(setup.speed_of_sound_mps.is_finite() && setup.speed_of_sound_mps > 0.0) {
        return Err(ReflectorError::BadSetup {
            field: "speed_of_sound_mps",
            why: "must be positive".into(),
        });
    }
    if setup.array_height_m.is_some_and(|h| !(h.is_finite() && h > 0.0)) {
        return Err(ReflectorError::BadSetup {
            field: "array_height_m",
            why: "must be > 0".into(),
        });
    }
    let c = setup.speed_of_sound_mps;
    let mut peaks: Vec<Peak> = reflections.to_vec();
    peaks.sort_by(|a, b| a.toa_s.total_cmp(&b.toa_s));
    let mut out: Vec<Reflector> = Vec::with_capacity(peaks.len());
    let mut accepted: Vec<(usize, Plane)> = Vec::new();
    for peak in &peaks {
        let ambiguous = peak.elevation_ambiguous && peak.elevation_rad.abs() > 1e-9;
        let el = peak.elevation_rad.abs();
        let cands: Vec<Candidate> = if ambiguous {
            vec![candidate(peak, el, setup, params), candidate(peak, -el, setup, params)]
        } else {
            vec![candidate(peak, peak.elevation_rad, setup, params)]
        };
        let build = |cand: &Candidate, sign: ElevationSign| {
            let plane = cand.plane.unwrap_or(Plane { normal: [0.0, 0.0, 1.0], offset_m: 0.0 });
            Reflector {
                toa_s: peak.toa_s,
                azimuth_rad: peak.azimuth_rad,
                elevation_rad: cand.elevation_rad,
                amplitude: peak.amplitude,
                image_source_m: cand.image_m,
                point_m: cand.plane.and_then(|p| specular_point(&p, [0.0; 3], cand.image_m)),
                plane,
                accepted: true,
                reason: None,
                elevation_sign: sign,
                explained_by: Vec::new(),
                support: None,
            }
        };

        // Higher-order test, over the accepted planes and the floor known from the array
        // height (a floor shadowed at first order still makes floor–ceiling echoes).
        let mut known = accepted.clone();
        if let Some(h) = setup.array_height_m {
            known.push((ASSUMED_FLOOR, Plane { normal: [0.0, 0.0, -1.0], offset_m: h }));
        }
        let images = higher_order_images(&known, setup.source_m, params.max_order);
        let matched = images.iter().find_map(|(image, seq)| {
            let delay = norm(*image) / c;
            if (delay - peak.toa_s).abs() > params.order_delay_tolerance_s {
                return None;
            }
            cands
                .iter()
                .find(|cd| direction_matches(cd.measured_image_m, *image, params))
                .map(|cd| (*cd, seq.clone()))
        });
        if let Some((cand, seq)) = matched {
            let sign =
                if ambiguous { ElevationSign::ByHigherOrderMatch } else { ElevationSign::Measured };
            let mut r = build(&cand, sign);
            r.accepted = false;
            r.reason = Some(if seq.len() == 2 { Reason::SecondOrder } else { Reason::ThirdOrder });
            r.explained_by = seq;
            out.push(r);
            continue;
        }

        let (cand, sign) = if ambiguous {
            resolve_sign(&cands, setup, params)
        } else {
            (cands[0], ElevationSign::Measured)
        };
        let mut r = build(&cand, sign);
        match cand.plane {
            None => {
                r.accepted = false;
                r.reason = Some(Reason::Degenerate);
            }
            Some(p) if p.offset_m <= 0.0 || r.point_m.is_none() => {
                r.accepted = false;
                r.reason = Some(Reason::BehindArray);
            }
            Some(p) => accepted.push((out.len(), p)),
        }
        out.push(r);
    }
    Ok(out)
}

/// Choose between the upward (`cands[0]`) and downward (`cands[1]`) readings.
fn resolve_sign(
    cands: &[Candidate],
    setup: &Setup,
    params: &ReflectorParams,
) -> (Candidate, ElevationSign) {
    let (up, down) = (cands[0], cands[1]);
    match (up.axis, down.axis) {
        (Some(_), None) => (up, ElevationSign::ByAxisAlignment),
        (None, Some(_)) => (down, ElevationSign::ByAxisAlignment),
        (Some(2), Some(2)) => {
            let Some(h) = setup.array_height_m else { return (up, ElevationSign::Ambiguous) };
            let Some(p) = down.plane else { return (up, ElevationSign::Ambiguous) };
            let z_down = p.offset_m / p.normal[2];
            if (z_down + h).abs() <= params.floor_tolerance_m {
                (down, ElevationSign::ByArrayHeight)
            } else if z_down < -h - params.floor_tolerance_m {
                (up, ElevationSign::ByArrayHeight)
            } else {
                (up, ElevationSign::Ambiguous)
            }
        }
        // Both snap: the right sign's snapped image lies nearer the measured direction.
        (Some(_), Some(_)) => {
            let off = |c: &Candidate| angle(c.measured_image_m, c.image_m);
            if off(&down) < off(&up) {
                (down, ElevationSign::ByAxisAlignment)
            } else {
                (up, ElevationSign::ByAxisAlignment)
            }
        }
        (None, None) => (up, ElevationSign::Ambiguous),
    }
}

pub use crate::core::geometry::Side;

/// One wall, floor or ceiling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Boundary {
    pub side: Side,
    /// Coordinate of the plane on its axis, metres (negative for the − sides).
    pub offset_m: f64,
    /// The reflector it comes from; `None` for a floor placed from `array_height_m`.
    pub reflector: Option<usize>,
    /// The order of that reflector's echo: 1 when the side's own first-order echo placed it,
    /// 2 or 3 when it was placed from a multiple between it and the opposite side (its own
    /// echo hidden in the direct sound), 0 for the placed floor.
    pub echo_order: usize,
}

/// The room as audio alone sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct AudioRoom {
    /// In [`Side::ALL`] order; `None` where no reflector was found.
    pub boundaries: [Option<Boundary>; 6],
    /// Accepted reflectors that are not boundaries (nearer, or not axis-aligned).
    pub object_planes: Vec<usize>,
    /// Accepted reflectors whose elevation sign is unknown (planar array, no `array_height_m`
    /// or not decisive); they build no boundary.
    pub ambiguous: Vec<usize>,
}

impl AudioRoom {
    pub fn boundary(&self, side: Side) -> Option<&Boundary> {
        self.boundaries[side as usize].as_ref()
    }
    /// `(min_m, max_m)` when all six boundaries are known.
    pub fn box_m(&self) -> Option<([f64; 3], [f64; 3])> {
        let mut min = [0.0; 3];
        let mut max = [0.0; 3];
        for side in Side::ALL {
            let b = self.boundary(side)?;
            if side.sign() < 0.0 {
                min[side.axis()] = b.offset_m
            } else {
                max[side.axis()] = b.offset_m
            }
        }
        Some((min, max))
    }
}

/// One echo read as coming straight along an axis: its image differs from the loudspeaker in
/// that coordinate only.
#[derive(Debug, Clone, Copy)]
struct AxisReading {
    reflector: usize,
    /// The image's coordinate on the axis.
    image: f64,
    /// The other elevation sign of a planar array's floor/ceiling reading.
    flipped: bool,
    /// The reading's elevation sign was not settled ([`ElevationSign::Ambiguous`]).
    unsettled: bool,
}

/// One wall of an axis hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisWall {
    coordinate: f64,
    reflector: Option<usize>,
    /// See [`Boundary::echo_order`].
    order: usize,
    flipped: bool,
    /// Placed by a reading whose elevation sign was not settled.
    unsettled: bool,
}

/// The images of the loudspeaker at `s` in an axis's two walls `a < b` that lie within `reach`
/// of the array centre: its coordinate and the walls it reflects in, in order (0 the lower
/// wall, 1 the upper; the order is the sequence's length). With both walls (`L = b − a`) they
/// are `s + 2kL` (order `2|k|`, k ≠ 0) and `2a − s + 2kL` (order `|2k − 1|`); with one wall
/// only its own image.
fn axis_images(lo: Option<f64>, hi: Option<f64>, s: f64, reach: f64) -> Vec<(f64, Vec<usize>)> {
    let (a, b) = match (lo, hi) {
        (Some(a), Some(b)) => (a, b),
        (one_lo, one_hi) => {
            let single = one_lo.map(|a| (2.0 * a - s, vec![0]));
            return single.into_iter().chain(one_hi.map(|b| (2.0 * b - s, vec![1]))).collect();
        }
    };
    let l = b - a;
    // Alternating walls: `n` reflections starting at wall `first`.
    let alternate = |first: usize, n: usize| (0..n).map(|i| (first + i) % 2).collect::<Vec<_>>();
    let mut out = Vec::new();
    // Every image of step k lies at least 2(k − 1)L − |2a − s| from the centre; the step cap
    // keeps a degenerate (near-zero) L finite.
    for k in 1..=16 {
        if 2.0 * (k as f64 - 1.0) * l - (2.0 * a - s).abs() - s.abs() > reach {
            break;
        }
        for (image, walls) in [
            (s + 2.0 * k as f64 * l, alternate(0, 2 * k)),
            (s - 2.0 * k as f64 * l, alternate(1, 2 * k)),
            (2.0 * a - s + 2.0 * k as f64 * l, alternate(1, 2 * k - 1)),
            (2.0 * a - s - 2.0 * (k - 1) as f64 * l, alternate(0, 2 * k - 1)),
        ] {
            if image.abs() <= reach {
                out.push((image, walls));
            }
        }
    }
    out
}

/// How a hypothesis accounts for an axis's readings.
#[derive(Debug, Clone)]
struct AxisScore {
    /// Per reading: the matched image's wall sequence, if any.
    matched: Vec<Option<Vec<usize>>>,
    score: f64,
}

/// Score walls `lo`, `hi` on an axis: each reflector other than the walls' own that a
/// multiple of the two walls explains counts one; a reflector read as a plane beyond a wall that no
/// image explains counts minus a half (no echo comes from behind a wall); a wall placed from a
/// multiple whose own first-order echo would have arrived clear of the direct sound and within
/// the analysed echoes, yet was not picked, counts minus one.
fn score_axis(
    readings: &[AxisReading],
    lo: Option<AxisWall>,
    hi: Option<AxisWall>,
    geometry: &AxisGeometry,
) -> AxisScore {
    let images = axis_images(
        lo.map(|w| w.coordinate),
        hi.map(|w| w.coordinate),
        geometry.source,
        geometry.reach(),
    );
    let matched: Vec<Option<Vec<usize>>> = readings
        .iter()
        .map(|r| {
            images
                .iter()
                .filter(|(image, _)| {
                    (geometry.delay(*image) - geometry.delay(r.image)).abs() <= geometry.tolerance_s
                        && (image - geometry.source) * (r.image - geometry.source) > 0.0
                })
                .min_by_key(|(_, seq)| seq.len())
                .map(|(_, seq)| seq.clone())
        })
        .collect();
    let mut explained: Vec<usize> = Vec::new();
    let mut beyond: Vec<usize> = Vec::new();
    for (r, m) in readings.iter().zip(&matched) {
        if let Some(seq) = m {
            if seq.len() >= 2 {
                explained.push(r.reflector);
            }
            continue;
        }
        if geometry.beyond(r.image, lo, hi) {
            beyond.push(r.reflector);
        }
    }
    explained.sort_unstable();
    explained.dedup();
    // The echoes that place the walls explain themselves: only the others are evidence.
    let defining: Vec<usize> = [lo, hi].into_iter().flatten().filter_map(|w| w.reflector).collect();
    // A reflector with a matched reading is not also beyond.
    let matched_any: Vec<usize> = readings
        .iter()
        .zip(&matched)
        .filter(|(_, m)| m.is_some())
        .map(|(r, _)| r.reflector)
        .collect();
    beyond.retain(|i| !matched_any.contains(i));
    beyond.sort_unstable();
    beyond.dedup();
    let unheard = [lo, hi]
        .into_iter()
        .flatten()
        .filter(|w| w.order >= 2)
        .filter(|w| {
            let image = 2.0 * w.coordinate - geometry.source;
            let t = geometry.delay(image);
            t > geometry.direct_s + geometry.masking_s
                && t <= geometry.last_s
                && !geometry.heard(image)
        })
        .count();
    // A wall placed by a planar array's reading taken with the other sign, when the same echo
    // read with its own sign is the opposite wall's: one echo stands for both walls. That is
    // so where the array stands midway (both echoes arrive together), but any echo read both
    // ways makes a box — below a floor at `h`, a ceiling at the height that mirrors it — whose
    // multiples explain the real ceiling's echo too; its own echo was not heard apart, so it
    // weighs against the box as an unheard wall does.
    let doubled = [(lo, 1usize), (hi, 0usize)]
        .into_iter()
        .filter(|(w, other)| {
            w.is_some_and(|w| {
                w.flipped
                    && readings.iter().zip(&matched).any(|(r, m)| {
                        Some(r.reflector) == w.reflector
                            && !r.flipped
                            && m.as_deref() == Some(&[*other][..])
                    })
            })
        })
        .count();
    let evidence = explained.iter().filter(|i| !defining.contains(i)).count();
    // A multiple the box predicts is strong evidence (a chance reading lands within the delay
    // tolerance of it rarely); a reading beyond a wall is weak evidence against (a multiple
    // through a third wall can pass the axis test).
    // A wall whose echo also placed the opposite one counts as a wall from a multiple.
    let score = evidence as f64 - 0.5 * beyond.len() as f64 - unheard as f64 - doubled as f64;
    AxisScore { matched, score }
}

/// What the axis fit needs to know about the setup.
struct AxisGeometry {
    axis: usize,
    source_m: [f64; 3],
    /// Every picked echo, snapped or not: time of arrival and azimuth.
    echoes: Vec<(f64, f64)>,
    /// Azimuth tolerance of [`Self::heard`], radians of arc.
    heard_azimuth_rad: f64,
    /// The loudspeaker's coordinate on the axis.
    source: f64,
    /// Squared distance of the loudspeaker from the axis through the array centre.
    off_axis_sq: f64,
    speed_of_sound_mps: f64,
    tolerance_s: f64,
    wall_tolerance_m: f64,
    direct_s: f64,
    masking_s: f64,
    last_s: f64,
}

impl AxisGeometry {
    /// Arrival time of an image on the axis, from the emission.
    fn delay(&self, image: f64) -> f64 {
        (image * image + self.off_axis_sq).sqrt() / self.speed_of_sound_mps
    }
    /// Whether some picked echo, snapped to an axis or not, arrives when and (in azimuth)
    /// where the image at `image` on the axis would: a wall's own echo heard with its
    /// direction read too far off to be snapped was still heard.
    fn heard(&self, image: f64) -> bool {
        let mut p = self.source_m;
        p[self.axis] = image;
        let (azimuth, elevation) = super::beamformer::direction_angles(p);
        let t = self.delay(image);
        self.echoes.iter().any(|&(toa, az)| {
            let d_az = (az - azimuth + PI).rem_euclid(2.0 * PI) - PI;
            (toa - t).abs() <= self.tolerance_s
                && (d_az * elevation.cos()).abs() <= self.heard_azimuth_rad
        })
    }
    /// How far from the array centre an image can lie and still arrive within the analysed
    /// echoes.
    fn reach(&self) -> f64 {
        (self.last_s + self.tolerance_s) * self.speed_of_sound_mps
    }
    /// Whether a reading, as a first-order plane, lies beyond one of the walls.
    fn beyond(&self, image: f64, lo: Option<AxisWall>, hi: Option<AxisWall>) -> bool {
        let plane = 0.5 * (image + self.source);
        lo.is_some_and(|w| plane < w.coordinate - self.wall_tolerance_m)
            || hi.is_some_and(|w| plane > w.coordinate + self.wall_tolerance_m)
    }
}

/// The walls of one axis that best explain its readings (module docs, "Room").
fn fit_axis(
    readings: &[AxisReading],
    floor: Option<AxisWall>,
    held: (Option<AxisWall>, Option<AxisWall>),
    geometry: &AxisGeometry,
) -> (Option<AxisWall>, Option<AxisWall>, AxisScore) {
    let s = geometry.source;
    let first_order = |r: &AxisReading| AxisWall {
        coordinate: 0.5 * (r.image + s),
        reflector: Some(r.reflector),
        order: 1,
        flipped: r.flipped,
        unsettled: r.unsettled,
    };
    // With `array_height_m` known the floor is there: a lower wall elsewhere is not the floor.
    let lo_ok = |w: &AxisWall| {
        w.coordinate < s.min(0.0)
            && floor
                .is_none_or(|f| (w.coordinate - f.coordinate).abs() <= geometry.wall_tolerance_m)
    };
    let hi_ok = |w: &AxisWall| w.coordinate > s.max(0.0);
    let mut los: Vec<AxisWall> = readings.iter().map(first_order).filter(lo_ok).collect();
    los.extend(floor);
    let his: Vec<AxisWall> = readings.iter().map(first_order).filter(hi_ok).collect();
    // A wall inferred from a multiple with the opposite one: images above the source are
    // s + 2L (order 2) and 2b − s + 2L (order 3), below s − 2L and 2a − s − 2L.
    let inferred = |anchor: &AxisWall, upper: bool| -> Vec<AxisWall> {
        let mut out = Vec::new();
        for r in readings {
            let z = r.image;
            let mut push = |coordinate: f64, order: usize| {
                out.push(AxisWall {
                    coordinate,
                    reflector: Some(r.reflector),
                    order,
                    flipped: r.flipped,
                    unsettled: r.unsettled,
                })
            };
            let a_or_b = anchor.coordinate;
            if upper {
                let a = a_or_b;
                if z > s {
                    push(a + 0.5 * (z - s), 2);
                    push(0.25 * (z + s + 2.0 * a), 3);
                } else {
                    push(a + 0.5 * (s - z), 2);
                    push(a + 0.5 * (2.0 * a - s - z), 3);
                }
            } else {
                let b = a_or_b;
                if z < s {
                    push(b - 0.5 * (s - z), 2);
                    push(0.25 * (z + s + 2.0 * b), 3);
                } else {
                    push(b - 0.5 * (z - s), 2);
                    push(b - 0.5 * (z - (2.0 * b - s)), 3);
                }
            }
        }
        out
    };
    let mut hypotheses: Vec<(Option<AxisWall>, Option<AxisWall>)> = Vec::new();
    let lo_options: Vec<Option<AxisWall>> = std::iter::once(None)
        .filter(|_| floor.is_none())
        .chain(los.iter().copied().map(Some))
        .collect();
    for lo in &lo_options {
        hypotheses.push((*lo, None));
        for hi in &his {
            hypotheses.push((*lo, Some(*hi)));
        }
        if let Some(a) = lo {
            for hi in inferred(a, true).into_iter().filter(hi_ok) {
                hypotheses.push((*lo, Some(hi)));
            }
        }
    }
    for hi in &his {
        for lo in inferred(hi, false).into_iter().filter(lo_ok) {
            if floor.is_none() {
                hypotheses.push((Some(lo), Some(*hi)));
            }
        }
    }
    // Ties: fewer walls from multiples, then a measured floor over the placed one, then the
    // farther walls (a nearer plane may be an object in front of the wall).
    let key = |lo: &Option<AxisWall>, hi: &Option<AxisWall>| {
        let walls = [lo, hi].into_iter().flatten();
        let inferred = walls.clone().filter(|w| w.order >= 2).count() * 2
            + walls.clone().filter(|w| w.order == 0).count();
        let reach: f64 = walls.map(|w| w.coordinate.abs()).sum();
        (inferred, reach)
    };
    // One echo places one wall; a held wall stays.
    hypotheses.retain(|(lo, hi)| {
        !matches!((lo, hi), (Some(l), Some(h)) if l.reflector.is_some() && l.reflector == h.reflector)
    });
    if held.0.is_some() || held.1.is_some() {
        hypotheses.retain(|(lo, hi)| {
            held.0.is_none_or(|w| *lo == Some(w)) && held.1.is_none_or(|w| *hi == Some(w))
        });
        hypotheses.push(held);
    }
    let scored: Vec<(Option<AxisWall>, Option<AxisWall>, AxisScore)> = hypotheses
        .into_iter()
        .map(|(lo, hi)| {
            let score = score_axis(readings, lo, hi, geometry);
            (lo, hi, score)
        })
        .collect();
    let best = |settled_only: bool| {
        scored
            .iter()
            .filter(|(lo, hi, _)| {
                !settled_only || ![lo, hi].into_iter().flatten().any(|w| w.unsettled)
            })
            .max_by(|a, b| {
                let (ia, ra) = key(&a.0, &a.1);
                let (ib, rb) = key(&b.0, &b.1);
                a.2.score.total_cmp(&b.2.score).then(ib.cmp(&ia)).then(ra.total_cmp(&rb))
            })
    };
    // A wall from a reading of unknown elevation sign only where its multiples decide it:
    // the box must explain strictly more than any box without such a wall.
    let chosen = match (best(false), best(true)) {
        (Some(any), Some(settled)) if any.2.score <= settled.2.score => Some(settled),
        (any, settled) => any.or(settled),
    };
    match chosen {
        Some((lo, hi, score)) => (*lo, *hi, score.clone()),
        None => (None, None, score_axis(readings, None, None, geometry)),
    }
}

/// Flip a planar array's floor/ceiling reading to its other elevation sign.
fn flip_vertical(r: &mut Reflector, source_m: [f64; 3]) {
    r.elevation_rad = -r.elevation_rad;
    r.image_source_m[2] = -r.image_source_m[2];
    let side = if r.image_source_m[2] >= source_m[2] { 1.0 } else { -1.0 };
    let wall = 0.5 * (r.image_source_m[2] + source_m[2]);
    r.plane = Plane { normal: [0.0, 0.0, side], offset_m: side * wall };
    r.point_m = specular_point(&r.plane, [0.0; 3], r.image_source_m);
}

/// The audio-only room (module docs, "Room"): per axis, the two walls that best explain every
/// echo read along that axis, first-order and multiple alike; the reflectors' verdicts
/// (`accepted`, `reason`, a planar array's elevation sign) are brought in line with it. A
/// missing floor is placed at `−array_height_m` when that is known.
pub fn audio_room(
    reflectors: &mut [Reflector],
    setup: &Setup,
    params: &ReflectorParams,
) -> AudioRoom {
    let mut boundaries: [Option<Boundary>; 6] = [None; 6];
    let c = setup.speed_of_sound_mps;
    let direct_s = norm(setup.source_m) / c;
    let last_s = reflectors.iter().map(|r| r.toa_s).fold(direct_s, f64::max);
    let usable =
        |r: &Reflector| !matches!(r.reason, Some(Reason::BehindArray | Reason::Degenerate));
    let echoes: Vec<(f64, f64)> = reflectors.iter().map(|r| (r.toa_s, r.azimuth_rad)).collect();
    for axis in 0..3 {
        let mut readings = Vec::new();
        for (i, r) in reflectors.iter().enumerate().filter(|(_, r)| usable(r)) {
            // Snapped to this axis ([`aligned_snap`]); a plane only near it is another echo.
            if (r.plane.normal[axis].abs() - 1.0).abs() > 1e-9 {
                continue;
            }
            let image = 2.0 * r.plane.offset_m / r.plane.normal[axis] - setup.source_m[axis];
            let unsettled = r.elevation_sign == ElevationSign::Ambiguous;
            readings.push(AxisReading { reflector: i, image, flipped: false, unsettled });
            if axis == 2 && r.elevation_sign != ElevationSign::Measured {
                readings.push(AxisReading {
                    reflector: i,
                    image: -image,
                    flipped: true,
                    unsettled,
                });
            }
        }
        let off_axis_sq: f64 =
            (0..3).filter(|&b| b != axis).map(|b| setup.source_m[b].powi(2)).sum();
        let geometry_until = |last_s: f64| AxisGeometry {
            axis,
            source_m: setup.source_m,
            echoes: echoes.clone(),
            heard_azimuth_rad: 2.0 * params.axis_direction_tolerance_rad,
            source: setup.source_m[axis],
            off_axis_sq,
            speed_of_sound_mps: c,
            tolerance_s: params.order_delay_tolerance_s,
            wall_tolerance_m: params.floor_tolerance_m,
            direct_s,
            masking_s: params.direct_masking_s,
            last_s,
        };
        let geometry = geometry_until(last_s);
        let floor = (axis == 2).then_some(setup.array_height_m).flatten().map(|h| AxisWall {
            coordinate: -h,
            reflector: None,
            order: 0,
            flipped: false,
            unsettled: false,
        });
        // The early echoes first; a side left open from all of them, the found walls held.
        let early_s = (direct_s + params.early_echoes_s).min(last_s);
        let early: Vec<AxisReading> =
            readings.iter().copied().filter(|r| reflectors[r.reflector].toa_s <= early_s).collect();
        let (lo, hi, _) = fit_axis(&early, floor, (None, None), &geometry_until(early_s));
        let (lo, hi, fit) = if lo.is_some() && hi.is_some() {
            (lo, hi, score_axis(&readings, lo, hi, &geometry))
        } else {
            let held = (lo, hi);
            let (lo, hi, fit) = fit_axis(&readings, floor, held, &geometry);
            // A wall found only among the later echoes, most of them multiples, must be
            // confirmed by one: another echo that one of its images explains.
            let confirmed = |k: usize, wall: Option<AxisWall>| {
                !params.confirm_late_walls
                    || wall.is_none_or(|w| {
                        readings.iter().zip(&fit.matched).any(|(r, m)| {
                            Some(r.reflector) != w.reflector
                                && m.as_ref().is_some_and(|seq| seq.len() >= 2 && seq.contains(&k))
                        })
                    })
            };
            let lo = if held.0.is_none() && !confirmed(0, lo) { None } else { lo };
            let hi = if held.1.is_none() && !confirmed(1, hi) { None } else { hi };
            (lo, hi, score_axis(&readings, lo, hi, &geometry))
        };
        let walls = [lo, hi];
        let wall_index = |k: usize| walls[k].and_then(|w| w.reflector).unwrap_or(ASSUMED_FLOOR);
        // Verdicts: a reading matched by a wall's own image is that wall (or a repeat of it),
        // one matched by a multiple is that order, one beyond a wall unexplained is rejected.
        let mut settled: Vec<usize> = Vec::new();
        for (reading, matched) in readings.iter().zip(&fit.matched) {
            let i = reading.reflector;
            if settled.contains(&i) {
                continue;
            }
            let Some(seq) = matched else { continue };
            settled.push(i);
            let r = &mut reflectors[i];
            if reading.flipped {
                flip_vertical(r, setup.source_m);
                r.elevation_sign = ElevationSign::ByRoomFit;
            } else if r.elevation_sign == ElevationSign::Ambiguous {
                r.elevation_sign = ElevationSign::ByRoomFit;
            }
            if seq.len() == 1 {
                r.accepted = true;
                r.reason = None;
                r.explained_by.clear();
            } else {
                r.accepted = false;
                r.reason = Some(match seq.len() {
                    2 => Reason::SecondOrder,
                    3 => Reason::ThirdOrder,
                    _ => Reason::HigherOrder,
                });
                r.explained_by = seq.iter().map(|&k| wall_index(k)).collect();
            }
        }
        for reading in readings.iter().filter(|r| !r.flipped) {
            let i = reading.reflector;
            if !settled.contains(&i)
                && reflectors[i].accepted
                && geometry.beyond(reading.image, lo, hi)
            {
                reflectors[i].accepted = false;
                reflectors[i].reason = Some(Reason::BeyondBoundary);
            }
        }
        for (k, wall) in walls.into_iter().enumerate() {
            let Some(w) = wall else { continue };
            let side = Side::ALL[2 * axis + k];
            boundaries[side as usize] = Some(Boundary {
                side,
                offset_m: w.coordinate,
                reflector: w.reflector,
                echo_order: w.order,
            });
        }
    }
    let is_boundary = |i: usize| boundaries.iter().flatten().any(|b| b.reflector == Some(i));
    let mut object_planes = Vec::new();
    let mut ambiguous = Vec::new();
    for (i, r) in reflectors.iter().enumerate().filter(|(_, r)| r.accepted) {
        if is_boundary(i) {
            continue;
        }
        if r.elevation_sign == ElevationSign::Ambiguous {
            ambiguous.push(i);
        } else {
            object_planes.push(i);
        }
    }
    AudioRoom { boundaries, object_planes, ambiguous }
}

#[cfg(test)]
mod tests {
    use super::super::beamformer::direction_angles;
    use super::*;

    const C: f64 = 343.0;

    fn axis_plane(side: Side, coordinate: f64) -> Plane {
        let mut normal = [0.0; 3];
        normal[side.axis()] = side.sign();
        Plane { normal, offset_m: coordinate * side.sign() }
    }

    /// The exact arrival of the image of `source` in `planes` (in order).
    fn peak_of(source: [f64; 3], planes: &[Plane], ambiguous: bool) -> Peak {
        let image = planes.iter().fold(source, |p, pl| mirror(pl, p));
        let (az, el) = direction_angles(image);
        let toa = norm(image) / C;
        Peak {
            arrival_s: toa,
            toa_s: toa,
            azimuth_rad: az,
            elevation_rad: if ambiguous { el.abs() } else { el },
            elevation_ambiguous: ambiguous && el.abs() > 1e-6,
            energy: 1.0,
            level: 1.0,
            amplitude: 0.9,
        }
    }

    fn setup(source_m: [f64; 3], array_height_m: Option<f64>) -> Setup {
        Setup { source_m, speed_of_sound_mps: C, array_height_m, planar_array: false }
    }

    #[test]
    fn bisector_is_exact_and_midpoint_is_not_for_an_offset_loudspeaker() {
        let source = [0.3, -1.2, 0.1];
        let walls = [(Side::PosX, 2.0), (Side::NegY, -2.5), (Side::NegZ, -1.1)];
        let peaks: Vec<Peak> =
            walls.iter().map(|&(s, o)| peak_of(source, &[axis_plane(s, o)], false)).collect();
        let exact = locate_reflectors(&peaks, &setup(source, None), &ReflectorParams::default())
            .expect("reflectors");
        let paper = ReflectorParams {
            plane_model: PlaneModel::MidpointToArray,
            ..ReflectorParams::default()
        };
        let midpoint = locate_reflectors(&peaks, &setup(source, None), &paper).expect("reflectors");
        let mut worst_midpoint = 0.0_f64;
        for r in &exact {
            let (side, coord) = walls
                .iter()
                .copied()
                .find(|(s, _)| (r.plane.normal[s.axis()] - s.sign()).abs() < 1e-9)
                .expect("an axis-aligned normal");
            assert!((r.plane.offset_m / r.plane.normal[side.axis()] - coord).abs() < 1e-9);
            // The specular point: on the plane, path length = image distance, equal angles.
            let x = r.point_m.expect("point");
            assert!((dot(r.plane.normal, x) - r.plane.offset_m).abs() < 1e-9);
            let path = norm(sub(x, source)) + norm(x);
            assert!((path - norm(r.image_source_m)).abs() < 1e-9);
            let n = r.plane.normal;
            let incidence = angle(sub(x, source), n);
            let reflection = angle(n, sub([0.0; 3], x));
            assert!((incidence - (PI - reflection)).abs() < 1e-9);
        }
        for r in &midpoint {
            let (side, coord) = walls
                .iter()
                .copied()
                .max_by(|a, b| {
                    r.plane.normal[a.0.axis()].abs().total_cmp(&r.plane.normal[b.0.axis()].abs())
                })
                .expect("walls");
            let at = r.plane.offset_m / r.plane.normal[side.axis()];
            worst_midpoint = worst_midpoint.max((at - coord).abs());
        }
        // The paper's midpoint is off by decimetres here (and tilted).
        assert!(worst_midpoint > 0.1, "midpoint error {worst_midpoint} m");
        // With the loudspeaker at the array centre both agree.
        let centred: Vec<Peak> =
            walls.iter().map(|&(s, o)| peak_of([0.0; 3], &[axis_plane(s, o)], false)).collect();
        let a = locate_reflectors(&centred, &setup([0.0; 3], None), &paper).expect("r");
        let b = locate_reflectors(&centred, &setup([0.0; 3], None), &ReflectorParams::default())
            .expect("r");
        for (x, y) in a.iter().zip(&b) {
            assert!((x.plane.offset_m - y.plane.offset_m).abs() < 1e-9);
        }
    }

    #[test]
    fn the_manhattan_snap_places_a_wall_from_the_delay_alone() {
        use super::super::beamformer::direction_vector;
        let source = [0.3, -1.2, 0.1];
        let wall = axis_plane(Side::PosX, 2.0);
        let image = mirror(&wall, source);
        // The direction read 4° too high (a planar array near its own plane), the delay exact.
        let (az, el) = direction_angles(image);
        let measured = scale(direction_vector(az, el + 4.0_f64.to_radians()), norm(image));
        let tilted = bisector_plane(source, measured).expect("plane");
        let crossing = tilted.offset_m / tilted.normal[0];
        assert!((crossing - 2.0).abs() > 0.005, "the tilted plane is off: {crossing}");
        let (snapped, plane) = snap_to_axis(source, measured, 0).expect("snap");
        assert!((plane.offset_m - 2.0).abs() < 1e-9 && plane.normal == [1.0, 0.0, 0.0]);
        assert!(norm(sub(snapped, image)) < 1e-9);
        // A -x wall, and a delay too short for any plane on that axis.
        let back = axis_plane(Side::NegX, -1.5);
        let (_, plane) = snap_to_axis(source, mirror(&back, source), 0).expect("snap");
        assert!((plane.offset_m - 1.5).abs() < 1e-9 && plane.normal == [-1.0, 0.0, 0.0]);
        assert!(snap_to_axis(source, [0.1, 0.0, 0.0], 0).is_none());
        // Through the whole chain: the tilted reading gives the exact wall.
        let mut peak = peak_of(source, &[wall], false);
        peak.elevation_rad += 4.0_f64.to_radians();
        let out = locate_reflectors(&[peak], &setup(source, None), &ReflectorParams::default())
            .expect("reflectors");
        assert!((out[0].plane.offset_m - 2.0).abs() < 1e-9, "{:?}", out[0].plane);
        let off = ReflectorParams { snap_to_axes: false, ..ReflectorParams::default() };
        let out = locate_reflectors(&[peak], &setup(source, None), &off).expect("reflectors");
        assert!((out[0].plane.offset_m / out[0].plane.normal[0] - 2.0).abs() > 0.005);
        // An echo 10° off the wall's image in elevation, or 7° in azimuth, is not that wall's
        // (a multiple through the floor or another wall).
        for (d_az, d_el) in [(0.0_f64, 10.0_f64), (7.0, 0.0)] {
            let mut far = peak_of(source, &[wall], false);
            far.elevation_rad += d_el.to_radians();
            far.azimuth_rad += d_az.to_radians() / far.elevation_rad.cos();
            let out = locate_reflectors(&[far], &setup(source, None), &ReflectorParams::default())
                .expect("reflectors");
            assert!(out[0].plane.normal[0] < 1.0 - 1e-6, "{d_az} {d_el}: {:?}", out[0].plane);
        }
    }

    #[test]
    fn a_second_order_echo_is_flagged() {
        let source = [0.4, -0.6, 0.0];
        let px = axis_plane(Side::PosX, 2.0);
        let py = axis_plane(Side::PosY, 1.5);
        let nx = axis_plane(Side::NegX, -1.8);
        let mut second = peak_of(source, &[px, py], false);
        second.toa_s += 0.05e-3; // measurement error within the tolerance
        let peaks = vec![
            peak_of(source, &[px], false),
            peak_of(source, &[py], false),
            peak_of(source, &[nx], false),
            second,
        ];
        let out = locate_reflectors(&peaks, &setup(source, None), &ReflectorParams::default())
            .expect("reflectors");
        let flagged: Vec<&Reflector> = out.iter().filter(|r| !r.accepted).collect();
        assert_eq!(flagged.len(), 1, "{out:#?}");
        assert_eq!(flagged[0].reason, Some(Reason::SecondOrder));
        assert_eq!(flagged[0].explained_by.len(), 2);
        let json = serde_json::to_string(&flagged[0].record()).expect("json");
        assert!(json.contains(r#""reason":"second_order""#), "{json}");
        assert!(json.contains(r#""accepted":false"#));
        assert_eq!(out.iter().filter(|r| r.accepted).count(), 3);
        // Without the test it would have built a phantom plane.
        let off = ReflectorParams { max_order: 1, ..ReflectorParams::default() };
        let out = locate_reflectors(&peaks, &setup(source, None), &off).expect("reflectors");
        assert!(out.iter().all(|r| r.accepted));
    }

    /// With perpendicular planes the sequence wall, floor, wall is the floor's own image: the
    /// floor's first echo, after a wall's, is the floor (measured), not a third-order echo of
    /// the floor placed from `array_height_m`.
    #[test]
    fn a_floor_echo_after_a_wall_echo_is_the_floor() {
        let source = [0.4, -0.9, 0.2];
        let wall = axis_plane(Side::PosX, 1.0);
        let floor = axis_plane(Side::NegZ, -1.2);
        let peaks = vec![peak_of(source, &[wall], false), peak_of(source, &[floor], false)];
        let known = setup(source, Some(1.2));
        let params = ReflectorParams::default();
        let mut out = locate_reflectors(&peaks, &known, &params).expect("reflectors");
        assert!(out[0].toa_s < out[1].toa_s && out.iter().all(|r| r.accepted), "{out:#?}");
        let room = audio_room(&mut out, &known, &params);
        let found = room.boundary(Side::NegZ).expect("floor");
        assert_eq!(found.reflector, Some(1), "measured, not placed: {found:?}");
    }

    /// A ceiling whose own echo arrives half a millisecond after the direct sound is not
    /// picked; its floor–ceiling multiples are. Taking the farthest plane made the first of
    /// them a ceiling 2.1 m too high; the room fit places the ceiling from them instead.
    #[test]
    fn a_ceiling_hidden_in_the_direct_sound_is_placed_from_its_multiples() {
        let source = [6.0, 0.5, 0.3];
        let floor = axis_plane(Side::NegZ, -1.2);
        let ceiling = axis_plane(Side::PosZ, 0.9);
        let wall = axis_plane(Side::PosX, 7.0);
        let direct = norm(source) / C;
        assert!(norm(mirror(&ceiling, source)) / C - direct < 1.0e-3);
        let peaks = vec![
            peak_of(source, &[floor], false),
            peak_of(source, &[wall], false),
            peak_of(source, &[floor, ceiling], false),
            peak_of(source, &[ceiling, floor], false),
        ];
        let known = setup(source, Some(1.2));
        let params = ReflectorParams::default();
        let mut out = locate_reflectors(&peaks, &known, &params).expect("reflectors");
        let room = audio_room(&mut out, &known, &params);
        let top = room.boundary(Side::PosZ).expect("ceiling");
        assert!((top.offset_m - 0.9).abs() < 1e-6, "{top:?}");
        assert_eq!(top.echo_order, 2);
        assert!((room.boundary(Side::NegZ).expect("floor").offset_m + 1.2).abs() < 1e-6);
        assert!((room.boundary(Side::PosX).expect("wall").offset_m - 7.0).abs() < 1e-6);
        let multiples: Vec<&Reflector> =
            out.iter().filter(|r| r.reason == Some(Reason::SecondOrder)).collect();
        assert_eq!(multiples.len(), 2, "{out:#?}");
        assert!(room.object_planes.is_empty(), "{:?}", room.object_planes);
        // Without the second multiple nothing tells the two readings apart: the first is then
        // the ceiling as heard (the fit never invents a wall it has no evidence for).
        let mut out = locate_reflectors(&peaks[..3], &known, &params).expect("reflectors");
        let room = audio_room(&mut out, &known, &params);
        assert_eq!(room.boundary(Side::PosZ).expect("ceiling").echo_order, 1);
    }

    #[test]
    fn a_long_window_s_fourth_order_echoes_are_multiples_not_walls() {
        // Walls 3.5 m apart: the loudspeaker's images 4L away arrive 40 ms after the direct
        // sound, inside the default window; read as first-order planes they lay 7 m out.
        let source = [0.5, 0.8, 0.3];
        let (lo, hi) = (axis_plane(Side::NegX, -1.5), axis_plane(Side::PosX, 2.0));
        let peaks = vec![
            peak_of(source, &[lo], false),
            peak_of(source, &[hi], false),
            peak_of(source, &[lo, hi, lo, hi], false),
            peak_of(source, &[hi, lo, hi, lo], false),
            peak_of(source, &[hi, lo, hi, lo, hi], false),
        ];
        let known = setup(source, None);
        let params = ReflectorParams::default();
        let mut out = locate_reflectors(&peaks, &known, &params).expect("reflectors");
        let room = audio_room(&mut out, &known, &params);
        assert!((room.boundary(Side::NegX).expect("-x").offset_m + 1.5).abs() < 1e-6);
        assert!((room.boundary(Side::PosX).expect("+x").offset_m - 2.0).abs() < 1e-6);
        let multiples: Vec<&Reflector> =
            out.iter().filter(|r| r.reason == Some(Reason::HigherOrder)).collect();
        let mut orders: Vec<usize> = multiples.iter().map(|r| r.explained_by.len()).collect();
        orders.sort_unstable();
        assert_eq!(orders, [4, 4, 5], "{out:#?}");
        assert!(room.object_planes.is_empty(), "{:?}", room.object_planes);
    }

    #[test]
    fn audio_only_room_from_six_boundaries_and_an_object() {
        let source = [0.4, -0.9, 0.2];
        let room = [
            (Side::NegX, -2.0),
            (Side::PosX, 2.5),
            (Side::NegY, -1.5),
            (Side::PosY, 3.0),
            (Side::NegZ, -1.2),
            (Side::PosZ, 1.6),
        ];
        let table = axis_plane(Side::NegZ, -0.45);
        let mut peaks: Vec<Peak> =
            room.iter().map(|&(s, o)| peak_of(source, &[axis_plane(s, o)], false)).collect();
        peaks.push(peak_of(source, &[table], false));
        let params = ReflectorParams::default();
        let mut out = locate_reflectors(&peaks, &setup(source, None), &params).expect("r");
        let found = audio_room(&mut out, &setup(source, None), &params);
        for (side, coord) in room {
            let b = found.boundary(side).expect("boundary");
            assert!((b.offset_m - coord).abs() < 1e-9, "{side:?}: {}", b.offset_m);
        }
        assert_eq!(found.object_planes.len(), 1);
        let obj = &out[found.object_planes[0]];
        assert!((obj.plane.offset_m - 0.45).abs() < 1e-9);
        let (min, max) = found.box_m().expect("box");
        for (got, want) in min.iter().chain(&max).zip([-2.0, -1.5, -1.2, 2.5, 3.0, 1.6]) {
            assert!((got - want).abs() < 1e-9);
        }
        assert!(found.ambiguous.is_empty());
    }

    #[test]
    fn a_planar_arrays_up_down_ambiguity() {
        let source = [0.4, -0.9, 0.2];
        let floor = axis_plane(Side::NegZ, -1.2);
        let ceiling = axis_plane(Side::PosZ, 1.6);
        let wall = axis_plane(Side::PosX, 2.5);
        let peaks: Vec<Peak> =
            [floor, ceiling, wall].iter().map(|p| peak_of(source, &[*p], true)).collect();
        assert!(peaks.iter().all(|p| p.elevation_ambiguous));
        let params = ReflectorParams::default();
        // The wall: only the right sign gives a vertical plane.
        // With the array height, floor and ceiling are settled.
        let known = setup(source, Some(1.2));
        let mut out = locate_reflectors(&peaks, &known, &params).expect("r");
        let room = audio_room(&mut out, &known, &params);
        assert!((room.boundary(Side::NegZ).expect("floor").offset_m + 1.2).abs() < 1e-9);
        assert!((room.boundary(Side::PosZ).expect("ceiling").offset_m - 1.6).abs() < 1e-9);
        assert!((room.boundary(Side::PosX).expect("wall").offset_m - 2.5).abs() < 1e-9);
        let signs: Vec<ElevationSign> = out.iter().map(|r| r.elevation_sign).collect();
        assert!(signs.contains(&ElevationSign::ByArrayHeight));
        assert!(signs.contains(&ElevationSign::ByAxisAlignment));
        // Without it, floor and ceiling are reported, not guessed.
        let unknown = setup(source, None);
        let mut out = locate_reflectors(&peaks, &unknown, &params).expect("r");
        let room = audio_room(&mut out, &unknown, &params);
        assert_eq!(room.ambiguous.len(), 2);
        assert!(room.boundary(Side::NegZ).is_none() && room.boundary(Side::PosZ).is_none());
        assert!(room.boundary(Side::PosX).is_some());
    }

    #[test]
    fn time_references() {
        let (d, c) = (1.5, 343.0);
        let emission = emission_time_from_direct_s(0.010, d, c);
        assert!((emission - (0.010 - d / c)).abs() < 1e-15);
        // An echo 4 ms after the direct sound arrives d/c + 4 ms after the emission.
        assert!((toa_from_direct_reference_s(0.004, d, c) - (0.004 + d / c)).abs() < 1e-15);
        assert!(bisector_plane([1.0, 0.0, 0.0], [1.0, 0.0, 0.0]).is_none());
        let bad = Setup {
            source_m: [f64::NAN, 0.0, 0.0],
            speed_of_sound_mps: c,
            array_height_m: None,
            planar_array: false,
        };
        assert!(locate_reflectors(&[], &bad, &ReflectorParams::default()).is_err());
    }
}

/// The whole chain on spherical waves: beamformer → peaks → reflectors → room.
#[cfg(test)]
mod chain_tests {
    use super::super::beamformer::test_support::{dual_circle_48, point_source_rirs};
    use super::super::beamformer::{Beamformer, BeamformerParams};
    use super::super::peaks::{PeakParams, TimeZero, pick_peaks};
    use super::*;

    #[test]
    fn walls_floor_and_ceiling_from_simulated_responses() {
        let (fs, c) = (48_000, 343.0);
        let source = [0.5, -0.8, 0.0];
        let walls = [(Side::PosX, 2.0), (Side::NegY, -1.6), (Side::NegZ, -1.0), (Side::PosZ, 1.3)];
        let mut sources = vec![(source, 1.0)];
        for (side, coord) in walls {
            let mut normal = [0.0; 3];
            normal[side.axis()] = side.sign();
            let plane = Plane { normal, offset_m: coord * side.sign() };
            sources.push((mirror(&plane, source), 0.9));
        }
        let mics = dual_circle_48();
        let rirs = point_source_rirs(&mics, fs, c, 1800, &sources);
        let bf = Beamformer::new(&mics, fs, c, &BeamformerParams::default()).expect("bf");
        let map = bf.energy_map(&rirs).expect("map");
        let tz = TimeZero::Emission { emission_s: 0.0 };
        let set = pick_peaks(&map, Some((&bf, &rirs)), tz, &PeakParams::default()).expect("peaks");
        let setup = Setup {
            source_m: source,
            speed_of_sound_mps: c,
            array_height_m: Some(1.0),
            planar_array: true,
        };
        let params = ReflectorParams::default();
        let mut found = locate_reflectors(&set.reflections, &setup, &params).expect("reflectors");
        let room = audio_room(&mut found, &setup, &params);
        for (side, coord) in walls {
            let b = room.boundary(side).unwrap_or_else(|| panic!("{side:?}: {found:#?}"));
            assert!(b.reflector.is_some(), "{side:?} from a reflector");
            assert!((b.offset_m - coord).abs() < 0.02, "{side:?}: {} vs {coord}", b.offset_m);
        }
    }
}
