//! Manhattan alignment of equirectangular images (layout paper §3.2, eq. 1–2): the rotation
//! `room_from_camera` that turns the scene's straight edges into lines along the room's three
//! axes, and the alignment of a vertical stereo pair to each other.
//!
//! How: the image is projected onto a cube map (six 90° perspective faces, where 3D lines stay
//! straight), Canny edges and probabilistic Hough segments ([`crate::core::sonar::hough`]) are
//! found on every face, and each segment becomes the unit normal of its great circle on the
//! sphere. A 3D line along room axis `e_i` has a great circle whose normal `n` satisfies
//! `e_i · (R n) = 0`, which is the sphere's form of the paper's "horizontal or vertical on its
//! cube face". The rotation is the maximiser of the length-weighted share of segments within a
//! tolerance of some axis (eq. 2 with a smooth kernel): a coarse grid over `R = Rx(α)Ry(β)Rz(γ)`
//! (eq. 1; γ over one quarter turn, α and β within [`AlignParams::max_tilt_rad`]), a finer grid
//! around the best cell, then Gauss–Newton on the inlier segments' residuals `e_i · (R n)`. Lines
//! are detected once, on the unrotated cube; the search rotates their normals, not the image.
//!
//! The 24 rotations that permute and flip the axes fit equally well; [`canonical_room_from_camera`]
//! picks the one of SPEC §1: +z the axis nearest the camera's up, +y the wall axis nearest the
//! camera's forward direction (the image's centre column), +x = y × z. A pair is aligned image by
//! image; the two room frames can then differ by quarter turns about z, resolved photometrically
//! (paper: "rotating one image by a multiple of 90° on the z-axis") in [`align_pair`], which then
//! fits one rotation to both images' segments when the cameras are parallel.
//!
//! Not here: pixel ↔ ray conventions and resampling ([`super::equirect`]), stereo matching.

use image::{Rgb, RgbImage};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::equirect::{self, Equirect};
use crate::core::sonar::hough::{EdgeMap, HoughParams, PixelPoint, Segment, probabilistic_hough};

/// A room axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub const ALL: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    /// 0, 1, 2 for x, y, z.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// The unit vector along the axis.
    pub fn unit(self) -> Vector3<f64> {
        let mut e = Vector3::zeros();
        e[self.index()] = 1.0;
        e
    }

    /// The axis of index 0, 1, 2; `None` otherwise.
    pub fn from_index(i: usize) -> Option<Axis> {
        Axis::ALL.get(i).copied()
    }
}

/// A face of the cube map, named by the axis it looks along in the frame being projected (the
/// camera's for detection, the room's for the artifacts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CubeFace {
    /// Looks along +y (the image centre column).
    Front,
    /// Looks along +x.
    Right,
    /// Looks along −y.
    Back,
    /// Looks along −x.
    Left,
    /// Looks along +z; its bottom edge meets the top edge of `Front`.
    Up,
    /// Looks along −z; its top edge meets the bottom edge of `Front`.
    Down,
}

impl CubeFace {
    pub const ALL: [CubeFace; 6] = [
        CubeFace::Front,
        CubeFace::Right,
        CubeFace::Back,
        CubeFace::Left,
        CubeFace::Up,
        CubeFace::Down,
    ];

    /// `(forward, right, down)`: the face looks along `forward`; its columns grow along `right`
    /// and its rows along `down`.
    pub fn basis(self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
        match self {
            CubeFace::Front => (y, x, -z),
            CubeFace::Right => (x, -y, -z),
            CubeFace::Back => (-y, -x, -z),
            CubeFace::Left => (-x, y, -z),
            CubeFace::Up => (z, x, y),
            CubeFace::Down => (-z, x, -y),
        }
    }

    /// Unit ray through the (fractional) pixel `(row, col)` of a `size`² face; integer
    /// coordinates are pixel centres (the [`crate::core::sonar::hough`] convention).
    ///
    /// ```
    /// use avrecon::core::vision::align::CubeFace;
    /// let d = CubeFace::Front.ray(64, 31.5, 31.5);
    /// assert!((d.y - 1.0).abs() < 1e-12);
    /// ```
    pub fn ray(self, size: usize, row: f64, col: f64) -> Vector3<f64> {
        let (f, r, d) = self.basis();
        let n = size as f64;
        let a = 2.0 * (col + 0.5) / n - 1.0;
        let b = 2.0 * (row + 0.5) / n - 1.0;
        (f + a * r + b * d).normalize()
    }

    /// The face a direction falls on and its fractional `(row, col)`; `None` for a zero vector.
    pub fn project(d: &Vector3<f64>, size: usize) -> Option<(CubeFace, f64, f64)> {
        if d.norm().is_nan() || d.norm() <= 0.0 {
            return None;
        }
        let mut best = (CubeFace::Front, f64::NEG_INFINITY);
        for face in CubeFace::ALL {
            let along = face.basis().0.dot(d);
            if along > best.1 {
                best = (face, along);
            }
        }
        let (face, along) = best;
        let (_, r, dn) = face.basis();
        let n = size as f64;
        let col = (r.dot(d) / along + 1.0) * n / 2.0 - 0.5;
        let row = (dn.dot(d) / along + 1.0) * n / 2.0 - 0.5;
        Some((face, row, col))
    }
}

/// Tunables of line detection on the cube map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LineParams {
    /// Side of a cube face, pixels. 256 matches a 1024-pixel-wide image at the face centre;
    /// larger images are box-downscaled first to about 4 × this width.
    pub face_size_px: usize,
    /// Canny's low hysteresis threshold on the Sobel magnitude of the 8-bit grey face (0–255
    /// input): weaker edge pixels are dropped.
    pub canny_low: f32,
    /// Canny's high threshold: an edge must contain a pixel at least this strong.
    pub canny_high: f32,
    /// Segment extraction; `min_length_px` is in face pixels.
    pub hough: HoughParams,
}

impl Default for LineParams {
    fn default() -> Self {
        Self {
            face_size_px: 256,
            canny_low: 20.0,
            canny_high: 50.0,
            hough: HoughParams {
                vote_threshold: 12,
                min_length_px: 20.0,
                max_gap_px: 2,
                corridor_px: 1.0,
                ..HoughParams::default()
            },
        }
    }
}

/// Tunables of the rotation search (angles in radians).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignParams {
    /// Line detection on the cube map.
    pub lines: LineParams,
    /// Largest pitch and roll (α, β of eq. 1) searched; the rig is assumed roughly upright.
    pub max_tilt_rad: f64,
    /// Grid step of the coarse search over α, β, γ.
    pub coarse_step_rad: f64,
    /// Kernel half-width of the coarse score: a segment within this angle of an axis scores.
    pub coarse_kernel_rad: f64,
    /// Grid step of the fine search (over ± one coarse step around the best coarse cell).
    pub fine_step_rad: f64,
    /// Kernel half-width of the fine score.
    pub fine_kernel_rad: f64,
    /// A segment within this angle of an axis is classified as along it (paper: 1°) and takes
    /// part in the least-squares refinement.
    pub inlier_rad: f64,
    /// Gauss–Newton iterations of the refinement.
    pub refine_iterations: usize,
    /// Fewest classified segments for an alignment to be returned.
    pub min_inliers: usize,
}

impl Default for AlignParams {
    fn default() -> Self {
        Self {
            lines: LineParams::default(),
            max_tilt_rad: 20f64.to_radians(),
            coarse_step_rad: 2f64.to_radians(),
            coarse_kernel_rad: 3f64.to_radians(),
            fine_step_rad: 0.25f64.to_radians(),
            fine_kernel_rad: 1.0f64.to_radians(),
            inlier_rad: 1.0f64.to_radians(),
            refine_iterations: 15,
            min_inliers: 12,
        }
    }
}

/// Why an image could not be aligned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    #[error(
        "image is {width}×{height}; alignment needs a 2:1 equirectangular image of at least 64×32"
    )]
    ImageSize { width: usize, height: usize },
    #[error("pixel buffer holds {len} values, expected {expected}")]
    BufferSize { len: usize, expected: usize },
    #[error("the two images differ in size ({top:?} and {bottom:?})")]
    PairSize { top: (usize, usize), bottom: (usize, usize) },
    #[error(
        "only {found} line segments agree with a Manhattan frame; at least {needed} are needed"
    )]
    TooFewLines { found: usize, needed: usize },
}

/// A line segment found on a cube face, and its great circle in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereSegment {
    pub face: CubeFace,
    /// The segment in face pixels.
    pub segment: Segment,
    /// Unit rays of its endpoints, camera frame.
    pub start: Vector3<f64>,
    pub end: Vector3<f64>,
    /// Unit normal of its great circle, camera frame.
    pub normal: Vector3<f64>,
    /// Angle between its endpoint rays, radians.
    pub length_rad: f64,
}

/// The result of aligning one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// `p_in_room = room_from_camera · p_in_camera`, canonical (SPEC §1).
    pub room_from_camera: Rotation3<f64>,
    /// The segments the search used.
    pub segments: Vec<SphereSegment>,
    /// Per segment: the room axis it runs along, within [`AlignParams::inlier_rad`].
    pub classes: Vec<Option<Axis>>,
    /// Eq. 2's objective at the result: the length-weighted share of classified segments.
    pub score: f64,
    /// RMS angle between the classified segments' great circles and their axes, radians.
    pub rms_rad: f64,
}

impl Alignment {
    /// Number of classified segments.
    pub fn inliers(&self) -> usize {
        self.classes.iter().filter(|c| c.is_some()).count()
    }
}

/// Converts an 8-bit RGB image to interleaved `f32` in [0, 1].
pub fn rgb_to_f32(image: &RgbImage) -> Vec<f32> {
    image.as_raw().iter().map(|&b| f32::from(b) / 255.0).collect()
}

/// Converts interleaved RGB `f32` in [0, 1] to an 8-bit image (values clamped).
///
/// # Panics
/// When `pixels.len() != 3 · width · height`.
pub fn f32_to_rgb(width: usize, height: usize, pixels: &[f32]) -> RgbImage {
    assert_eq!(pixels.len(), width * height * 3, "pixel buffer size");
    let bytes = pixels.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    RgbImage::from_raw(width as u32, height as u32, bytes).unwrap_or_default()
}

fn check_size(image: Equirect, len: usize, channels: usize) -> Result<(), AlignError> {
    if image.width != 2 * image.height || image.height < 32 {
        return Err(AlignError::ImageSize { width: image.width, height: image.height });
    }
    let expected = image.width * image.height * channels;
    if len != expected {
        return Err(AlignError::BufferSize { len, expected });
    }
    Ok(())
}

/// Luminance (Rec. 601) of an interleaved buffer with 1 or 3+ channels.
fn luminance(pixels: &[f32], channels: usize) -> Vec<f32> {
    if channels < 3 {
        return pixels.iter().step_by(channels.max(1)).copied().collect();
    }
    pixels.chunks_exact(channels).map(|p| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]).collect()
}

/// Box-downscales a single-channel equirectangular image by an integer factor.
fn box_downscale(image: Equirect, grey: &[f32], factor: usize) -> (Equirect, Vec<f32>) {
    if factor <= 1 {
        return (image, grey.to_vec());
    }
    let out = Equirect::new(image.width / factor, image.height / factor);
    let norm = 1.0 / (factor * factor) as f32;
    let mut pixels = vec![0.0f32; out.width * out.height];
    for v in 0..out.height {
        for u in 0..out.width {
            let mut sum = 0.0;
            for dv in 0..factor {
                let row = &grey[(v * factor + dv) * image.width..];
                sum += row[u * factor..u * factor + factor].iter().sum::<f32>();
            }
            pixels[v * out.width + u] = sum * norm;
        }
    }
    (out, pixels)
}

/// One cube face (`size`², `channels` interleaved) sampled bilinearly from an equirectangular
/// image: pixel `(row, col)` takes the image along `camera_from_cube · face.ray(row, col)`.
///
/// # Panics
/// When `pixels` is smaller than `image.width · image.height · channels`.
pub fn cube_face(
    image: Equirect,
    pixels: &[f32],
    channels: usize,
    face: CubeFace,
    size: usize,
    camera_from_cube: &Rotation3<f64>,
) -> Vec<f32> {
    let mut out = vec![0.0f32; size * size * channels];
    for row in 0..size {
        for col in 0..size {
            let d = camera_from_cube * face.ray(size, row as f64, col as f64);
            if let Some((u, v)) = image.pixel(&d) {
                let at = (row * size + col) * channels;
                equirect::sample_bilinear(
                    image,
                    pixels,
                    channels,
                    u,
                    v,
                    &mut out[at..at + channels],
                );
            }
        }
    }
    out
}

/// Line segments of an equirectangular image: Canny + probabilistic Hough on each face of its
/// cube map (in the image's own frame), each turned into a great circle.
///
/// `pixels` is interleaved with `channels` values per pixel in [0, 1].
///
/// # Errors
/// [`AlignError::ImageSize`] / [`AlignError::BufferSize`] for a malformed image.
pub fn detect_segments(
    image: Equirect,
    pixels: &[f32],
    channels: usize,
    params: &LineParams,
) -> Result<Vec<SphereSegment>, AlignError> {
    check_size(image, pixels.len(), channels)?;
    let size = params.face_size_px.clamp(16, 4096);
    let grey = luminance(pixels, channels);
    let factor = (image.width / (4 * size)).max(1);
    let (small, grey) = box_downscale(image, &grey, factor);
    let identity = Rotation3::identity();
    let per_face: Vec<Vec<SphereSegment>> = CubeFace::ALL
        .par_iter()
        .map(|&face| {
            let values = cube_face(small, &grey, 1, face, size, &identity);
            let bytes = values.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
            let Some(face_image) = image::GrayImage::from_raw(size as u32, size as u32, bytes)
            else {
                return Vec::new();
            };
            let low = params.canny_low.min(params.canny_high);
            let edges = imageproc::edges::canny(&face_image, low, params.canny_high);
            let map = subpixel_edges(&values, size, edges.as_raw());
            probabilistic_hough(&map, &params.hough)
                .into_iter()
                .filter_map(|segment| sphere_segment(face, size, segment))
                .collect()
        })
        .collect();
    Ok(per_face.into_iter().flatten().collect())
}

/// The edge map of a face with each Canny pixel moved to the sub-pixel peak of the gradient
/// magnitude across the edge (a parabola through three samples along the dominant gradient
/// axis), so that segment directions are not quantised to whole pixels.
fn subpixel_edges(values: &[f32], size: usize, canny: &[u8]) -> EdgeMap {
    let at = |r: usize, c: usize| values[r * size + c];
    let mut magnitude = vec![0.0f32; size * size];
    let mut gradient = vec![(0.0f32, 0.0f32); size * size];
    for r in 1..size.saturating_sub(1) {
        for c in 1..size - 1 {
            // Sobel.
            let gx = (at(r - 1, c + 1) + 2.0 * at(r, c + 1) + at(r + 1, c + 1))
                - (at(r - 1, c - 1) + 2.0 * at(r, c - 1) + at(r + 1, c - 1));
            let gy = (at(r + 1, c - 1) + 2.0 * at(r + 1, c) + at(r + 1, c + 1))
                - (at(r - 1, c - 1) + 2.0 * at(r - 1, c) + at(r - 1, c + 1));
            magnitude[r * size + c] = gx.hypot(gy);
            gradient[r * size + c] = (gx, gy);
        }
    }
    let mut map = EdgeMap::new(size, size);
    for r in 0..size {
        for c in 0..size {
            if canny[r * size + c] == 0 {
                continue;
            }
            let mut point = PixelPoint::new(r as f64, c as f64);
            if r >= 2 && c >= 2 && r + 2 < size && c + 2 < size {
                let (gx, gy) = gradient[r * size + c];
                let m = |rr: usize, cc: usize| f64::from(magnitude[rr * size + cc]);
                let (minus, centre, plus) = if gx.abs() >= gy.abs() {
                    (m(r, c - 1), m(r, c), m(r, c + 1))
                } else {
                    (m(r - 1, c), m(r, c), m(r + 1, c))
                };
                let curvature = minus - 2.0 * centre + plus;
                if curvature < 0.0 {
                    let offset = (0.5 * (minus - plus) / curvature).clamp(-0.5, 0.5);
                    if gx.abs() >= gy.abs() {
                        point.col += offset;
                    } else {
                        point.row += offset;
                    }
                }
            }
            map.set(r, c, point);
        }
    }
    map
}

fn sphere_segment(face: CubeFace, size: usize, segment: Segment) -> Option<SphereSegment> {
    let start = face.ray(size, segment.start.row, segment.start.col);
    let end = face.ray(size, segment.end.row, segment.end.col);
    let cross = start.cross(&end);
    let norm = cross.norm();
    if norm.is_nan() || norm <= 1e-9 {
        return None;
    }
    let length_rad = norm.atan2(start.dot(&end));
    Some(SphereSegment { face, segment, start, end, normal: cross / norm, length_rad })
}

/// Eq. 1: `R(α, β, γ) = Rx(α) Ry(β) Rz(γ)`.
fn rotation_xyz(alpha: f64, beta: f64, gamma: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), alpha)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), beta)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), gamma)
}

/// Smooth form of eq. 2: Σ w · max_i (1 − (e_i·Rn / sin τ)²)₊.
fn score(normals: &[(Vector3<f64>, f64)], r: &Matrix3<f64>, kernel_rad: f64) -> f64 {
    let inv = 1.0 / kernel_rad.sin().max(1e-9);
    normals
        .iter()
        .map(|(n, w)| {
            let m = r * n;
            let best = m.x.abs().min(m.y.abs()).min(m.z.abs()) * inv;
            w * (1.0 - best * best).max(0.0)
        })
        .sum()
}

/// The best `(α, β, γ)` on a grid `centre ± span` with the given step.
fn grid_search(
    normals: &[(Vector3<f64>, f64)],
    centre: (f64, f64, f64),
    span: (f64, f64, f64),
    step: f64,
    kernel_rad: f64,
) -> (f64, f64, f64) {
    let steps = |s: f64| (s / step).round().max(0.0) as i64;
    let (na, nb, ng) = (steps(span.0), steps(span.1), steps(span.2));
    let gammas: Vec<f64> = (-ng..=ng).map(|k| centre.2 + k as f64 * step).collect();
    let best = gammas
        .par_iter()
        .map(|&gamma| {
            let mut best = (f64::NEG_INFINITY, centre);
            for ia in -na..=na {
                for ib in -nb..=nb {
                    let angles = (centre.0 + ia as f64 * step, centre.1 + ib as f64 * step, gamma);
                    let r = rotation_xyz(angles.0, angles.1, angles.2);
                    let s = score(normals, r.matrix(), kernel_rad);
                    if s > best.0 {
                        best = (s, angles);
                    }
                }
            }
            best
        })
        .reduce(|| (f64::NEG_INFINITY, centre), |a, b| if b.0 > a.0 { b } else { a });
    best.1
}

/// The axis a great-circle normal (already in the room frame) is nearest to lie along, with
/// `|e_i · m|` (the sine of its angle to the axis).
fn nearest_axis(m: &Vector3<f64>) -> (Axis, f64) {
    let mut best = (Axis::X, m.x.abs());
    for (axis, value) in [(Axis::Y, m.y.abs()), (Axis::Z, m.z.abs())] {
        if value < best.1 {
            best = (axis, value);
        }
    }
    best
}

/// Iteratively reweighted Gauss–Newton on `Σ w ρ(e_i · R n)` (Tukey's ρ) over the segments within
/// `inlier_rad` of an axis.
fn refine(
    normals: &[(Vector3<f64>, f64)],
    mut r: Rotation3<f64>,
    inlier_rad: f64,
    iterations: usize,
) -> Rotation3<f64> {
    let limit = inlier_rad.sin();
    for _ in 0..iterations {
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        for (n, w) in normals {
            let m = r * n;
            let (axis, value) = nearest_axis(&m);
            if value > limit {
                continue;
            }
            let e = axis.unit();
            let residual = e.dot(&m);
            let jacobian = m.cross(&e);
            // Tukey's biweight inside the band: near-misses count less than clean lines.
            let tukey = (1.0 - (residual / limit).powi(2)).powi(2);
            h += *w * tukey * jacobian * jacobian.transpose();
            g += *w * tukey * residual * jacobian;
        }
        // A little damping keeps a direction without constraints (e.g. yaw with only vertical
        // lines) where it is.
        let damping = 1e-6 * (h.trace() + 1e-12);
        let Some(inverse) = (h + Matrix3::identity() * damping).try_inverse() else { break };
        let delta = -(inverse * g);
        r = Rotation3::new(delta) * r;
        if delta.norm() < 1e-10 {
            break;
        }
    }
    r
}

/// The 24 rotations that map the set of signed axes onto itself.
pub fn manhattan_symmetries() -> Vec<Rotation3<f64>> {
    let mut out = Vec::with_capacity(24);
    let perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
    for p in perms {
        for signs in 0..8u8 {
            let mut m = Matrix3::<f64>::zeros();
            for (row, &col) in p.iter().enumerate() {
                m[(row, col)] = if signs & (1 << row) != 0 { -1.0 } else { 1.0 };
            }
            if m.determinant() > 0.0 {
                out.push(Rotation3::from_matrix_unchecked(m));
            }
        }
    }
    out
}

/// The member of `{Q · room_from_camera : Q a Manhattan symmetry}` that follows SPEC §1: +z the
/// room axis nearest the camera's +z, +y the remaining axis nearest the camera's forward +y,
/// +x = y × z.
///
/// ```
/// use avrecon::core::vision::align::canonical_room_from_camera;
/// use nalgebra::{Rotation3, Vector3};
/// // A room seen with the camera turned 100° about z: the canonical frame turns by 10°.
/// let r = Rotation3::from_axis_angle(&Vector3::z_axis(), 100f64.to_radians());
/// let c = canonical_room_from_camera(&r);
/// assert!((c.angle() - 10f64.to_radians()).abs() < 1e-9);
/// ```
pub fn canonical_room_from_camera(room_from_camera: &Rotation3<f64>) -> Rotation3<f64> {
    let m = room_from_camera.matrix();
    // Row i of room_from_camera is room axis i expressed in camera coordinates.
    let axes: Vec<Vector3<f64>> = (0..3).map(|i| m.row(i).transpose()).collect();
    let signed = |i: usize, s: f64| axes[i] * s;
    let mut up = (0, 1.0, f64::NEG_INFINITY);
    for i in 0..3 {
        for s in [1.0, -1.0] {
            let z = signed(i, s).z;
            if z > up.2 {
                up = (i, s, z);
            }
        }
    }
    let mut forward = ((up.0 + 1) % 3, 1.0, f64::NEG_INFINITY);
    for i in (0..3).filter(|&i| i != up.0) {
        for s in [1.0, -1.0] {
            let y = signed(i, s).y;
            if y > forward.2 {
                forward = (i, s, y);
            }
        }
    }
    let z = signed(up.0, up.1);
    let y = signed(forward.0, forward.1);
    let x = y.cross(&z);
    Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        x.transpose(),
        y.transpose(),
        z.transpose(),
    ]))
}

/// The smallest angle between `a` and `Q · b` over the 24 Manhattan symmetries `Q`, radians.
pub fn angle_up_to_symmetry(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    manhattan_symmetries()
        .iter()
        .map(|q| (a.inverse() * q * b).angle())
        .fold(f64::INFINITY, f64::min)
}

/// Aligns segments already detected: the search of the module docs, canonicalised.
///
/// # Errors
/// [`AlignError::TooFewLines`] when fewer than `params.min_inliers` segments agree with the
/// rotation found.
pub fn align_segments(
    segments: Vec<SphereSegment>,
    params: &AlignParams,
) -> Result<Alignment, AlignError> {
    let normals: Vec<(Vector3<f64>, f64)> =
        segments.iter().map(|s| (s.normal, s.length_rad)).collect();
    let quarter = std::f64::consts::FRAC_PI_4;
    let coarse_step = params.coarse_step_rad.clamp(0.1f64.to_radians(), 10f64.to_radians());
    let tilt = params.max_tilt_rad.clamp(0.0, 45f64.to_radians());
    let coarse = grid_search(
        &normals,
        (0.0, 0.0, 0.0),
        (tilt, tilt, quarter),
        coarse_step,
        params.coarse_kernel_rad,
    );
    let fine_step = params.fine_step_rad.clamp(0.01f64.to_radians(), coarse_step);
    let fine = grid_search(
        &normals,
        coarse,
        (coarse_step, coarse_step, coarse_step),
        fine_step,
        params.fine_kernel_rad,
    );
    let start = rotation_xyz(fine.0, fine.1, fine.2);
    // Refine with a widening-then-narrowing inlier band: first pull in segments the grid left
    // just outside, then settle on the paper's tolerance.
    let wide = refine(&normals, start, 2.0 * params.inlier_rad, params.refine_iterations);
    let refined = refine(&normals, wide, params.inlier_rad, params.refine_iterations);
    classified(segments, canonical_room_from_camera(&refined), params)
}

/// The alignment `room_from_camera` gives `segments`: each segment's axis within
/// [`AlignParams::inlier_rad`], eq. 2's score and the inliers' RMS angle.
///
/// # Errors
/// [`AlignError::TooFewLines`] when fewer than `params.min_inliers` segments are classified.
fn classified(
    segments: Vec<SphereSegment>,
    room_from_camera: Rotation3<f64>,
    params: &AlignParams,
) -> Result<Alignment, AlignError> {
    let limit = params.inlier_rad.sin();
    let mut classes = Vec::with_capacity(segments.len());
    let (mut inlier_weight, mut total_weight, mut sq, mut count) = (0.0, 0.0, 0.0, 0usize);
    for s in &segments {
        let (axis, value) = nearest_axis(&(room_from_camera * s.normal));
        total_weight += s.length_rad;
        if value <= limit {
            classes.push(Some(axis));
            inlier_weight += s.length_rad;
            sq += value.asin().powi(2);
            count += 1;
        } else {
            classes.push(None);
        }
    }
    if count < params.min_inliers.max(3) {
        return Err(AlignError::TooFewLines { found: count, needed: params.min_inliers.max(3) });
    }
    Ok(Alignment {
        room_from_camera,
        segments,
        classes,
        score: if total_weight > 0.0 { inlier_weight / total_weight } else { 0.0 },
        rms_rad: (sq / count as f64).sqrt(),
    })
}

/// One rotation for both cameras of a pair: eq. 2 over the union of both images' segments,
/// refined from each image's own alignment (the bottom's already turned to agree with the
/// top's), the better of the two kept, as the member of its 24 symmetric twins nearest the
/// top's own frame. Each image sees some axes better than the other (a wall the other camera
/// sees at a grazing angle, a floor edge hidden by furniture), so the union constrains all three.
fn refine_shared(top: &Alignment, bottom: &Alignment, params: &AlignParams) -> Rotation3<f64> {
    let normals: Vec<(Vector3<f64>, f64)> =
        top.segments.iter().chain(&bottom.segments).map(|s| (s.normal, s.length_rad)).collect();
    let refined = |start: Rotation3<f64>| {
        let wide = refine(&normals, start, 2.0 * params.inlier_rad, params.refine_iterations);
        refine(&normals, wide, params.inlier_rad, params.refine_iterations)
    };
    let fit = |r: &Rotation3<f64>| score(&normals, r.matrix(), params.inlier_rad);
    let from_top = refined(top.room_from_camera);
    let from_bottom = refined(bottom.room_from_camera);
    let best = if fit(&from_bottom) > fit(&from_top) { from_bottom } else { from_top };
    manhattan_symmetries()
        .iter()
        .map(|q| q * best)
        .min_by(|a, b| {
            let angle = |r: &Rotation3<f64>| (r * top.room_from_camera.inverse()).angle();
            angle(a).total_cmp(&angle(b))
        })
        .unwrap_or(best)
}

/// Manhattan alignment of one equirectangular image given as interleaved `f32` in [0, 1].
///
/// # Errors
/// A malformed image ([`AlignError::ImageSize`], [`AlignError::BufferSize`]) or too few lines
/// ([`AlignError::TooFewLines`]).
pub fn align_pixels(
    image: Equirect,
    pixels: &[f32],
    channels: usize,
    params: &AlignParams,
) -> Result<Alignment, AlignError> {
    let segments = detect_segments(image, pixels, channels, &params.lines)?;
    align_segments(segments, params)
}

/// Manhattan alignment of one equirectangular RGB image.
///
/// # Errors
/// As [`align_pixels`].
pub fn align(image: &RgbImage, params: &AlignParams) -> Result<Alignment, AlignError> {
    let size = Equirect::new(image.width() as usize, image.height() as usize);
    align_pixels(size, &rgb_to_f32(image), 3, params)
}

/// The image resampled into the room frame: its centre column looks along the room's +y.
pub fn aligned_image(image: &RgbImage, room_from_camera: &Rotation3<f64>) -> RgbImage {
    let size = Equirect::new(image.width() as usize, image.height() as usize);
    let rotated = equirect::rotate(size, &rgb_to_f32(image), 3, &room_from_camera.inverse());
    f32_to_rgb(size.width, size.height, &rotated)
}

/// Colour of a vanishing direction in the artifacts: x red, y green, z blue, unclassified yellow.
pub fn axis_colour(axis: Option<Axis>) -> Rgb<u8> {
    match axis {
        Some(Axis::X) => Rgb([230, 40, 40]),
        Some(Axis::Y) => Rgb([40, 210, 40]),
        Some(Axis::Z) => Rgb([50, 90, 255]),
        None => Rgb([240, 220, 40]),
    }
}

/// The room-aligned cube map of `image` as a horizontal cross (4·size × 3·size: Left, Front,
/// Right, Back across the middle, Up above Front, Down below it) with the alignment's segments
/// drawn along their great circles, coloured by [`axis_colour`].
pub fn cube_faces_image(image: &RgbImage, alignment: &Alignment, face_size: usize) -> RgbImage {
    let size = face_size.clamp(16, 4096);
    let eq = Equirect::new(image.width() as usize, image.height() as usize);
    let pixels = rgb_to_f32(image);
    let camera_from_room = alignment.room_from_camera.inverse();
    let mut out = RgbImage::new(4 * size as u32, 3 * size as u32);
    let origin = |face: CubeFace| -> (usize, usize) {
        match face {
            CubeFace::Left => (size, 0),
            CubeFace::Front => (size, size),
            CubeFace::Right => (size, 2 * size),
            CubeFace::Back => (size, 3 * size),
            CubeFace::Up => (0, size),
            CubeFace::Down => (2 * size, size),
        }
    };
    for face in CubeFace::ALL {
        let values = cube_face(eq, &pixels, 3, face, size, &camera_from_room);
        let (r0, c0) = origin(face);
        for row in 0..size {
            for col in 0..size {
                let at = (row * size + col) * 3;
                let px = [0, 1, 2].map(|c| (values[at + c].clamp(0.0, 1.0) * 255.0) as u8);
                out.put_pixel((c0 + col) as u32, (r0 + row) as u32, Rgb(px));
            }
        }
    }
    for (segment, class) in alignment.segments.iter().zip(&alignment.classes) {
        let colour = axis_colour(*class);
        let a = alignment.room_from_camera * segment.start;
        let b = alignment.room_from_camera * segment.end;
        let angle = segment.length_rad.max(1e-6);
        let steps = (angle * size as f64 * 1.5).ceil() as usize + 1;
        for k in 0..=steps {
            // Slerp along the great arc.
            let t = k as f64 / steps as f64;
            let d = (a * ((1.0 - t) * angle).sin() + b * (t * angle).sin()) / angle.sin();
            let Some((face, row, col)) = CubeFace::project(&d, size) else { continue };
            let (r0, c0) = origin(face);
            let (row, col) = (row.round() as i64, col.round() as i64);
            for (dr, dc) in [(0, 0), (0, 1), (1, 0)] {
                let (rr, cc) = (row + dr, col + dc);
                if rr >= 0 && cc >= 0 && (rr as usize) < size && (cc as usize) < size {
                    out.put_pixel((c0 + cc as usize) as u32, (r0 + rr as usize) as u32, colour);
                }
            }
        }
    }
    out
}

/// A vertical stereo pair aligned to one room frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PairAlignment {
    pub top: Alignment,
    /// The bottom image's own alignment, its room frame turned by `quarter_turns` about z to
    /// agree with the top's.
    pub bottom: Alignment,
    /// Quarter turns about the room's z applied to the bottom's canonical frame (0–3).
    pub quarter_turns: u8,
    /// Normalised cross-correlation of the aligned pair for each quarter turn 0–3.
    pub turn_scores: [f64; 4],
    /// `p_in_top = top_from_bottom · p_in_bottom` (rotation only; the baseline is along room z),
    /// as the two images' own alignments measure it.
    pub top_from_bottom: Rotation3<f64>,
    /// `top` and `bottom` carry one rotation fitted to both images' segments together;
    /// otherwise each keeps its own alignment.
    pub shared: bool,
}

/// Tunables of [`align_pair`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PairParams {
    /// Alignment of each image.
    pub align: AlignParams,
    /// Width of the grey thumbnails compared to resolve the quarter turns, pixels.
    pub compare_width_px: usize,
    /// Rows within this angle of the poles are left out of the comparison, radians.
    pub compare_pole_margin_rad: f64,
    /// One rotation is shared by both cameras when, on each image, it scores at least this
    /// share of eq. 2's score of that image's own alignment (default 0.9). Two independent
    /// estimates differ by their noise (a few tenths of a degree, which at a 0.2 m baseline
    /// biases the range by several per cent; an image with few lines along one axis can be
    /// much worse); a rotation that fits one image far worse means the cameras are not parallel.
    pub shared_min_fit: f64,
}

impl Default for PairParams {
    fn default() -> Self {
        Self {
            align: AlignParams::default(),
            compare_width_px: 256,
            compare_pole_margin_rad: 30f64.to_radians(),
            shared_min_fit: 0.9,
        }
    }
}

/// Aligns both images of a vertical stereo pair, then the pair to each other: each image is
/// aligned on its own, and the quarter turn about z that makes the bottom's aligned image best
/// match the top's (normalised cross-correlation of blurred grey thumbnails, away from the
/// poles) is applied to the bottom's room frame. Then one rotation is fitted to both images'
/// segments together and shared when it fits each nearly as well as its own
/// ([`PairParams::shared_min_fit`]) and needs no quarter turn between the pictures.
///
/// # Errors
/// [`AlignError::PairSize`] for images of different sizes, else as [`align`] for either image.
pub fn align_pair(
    top: &RgbImage,
    bottom: &RgbImage,
    params: &PairParams,
) -> Result<PairAlignment, AlignError> {
    if top.dimensions() != bottom.dimensions() {
        let (t, b) = (top.dimensions(), bottom.dimensions());
        return Err(AlignError::PairSize {
            top: (t.0 as usize, t.1 as usize),
            bottom: (b.0 as usize, b.1 as usize),
        });
    }
    let top_alignment = align(top, &params.align)?;
    let mut bottom_alignment = align(bottom, &params.align)?;
    let size = Equirect::new(top.width() as usize, top.height() as usize);
    let width = params.compare_width_px.clamp(32, size.width.max(32));
    let thumb = Equirect::new(width, width / 2);
    let (top_pixels, bottom_pixels) = (rgb_to_f32(top), rgb_to_f32(bottom));
    let margin = params.compare_pole_margin_rad;
    // How well the bottom image, aligned by `room_from_bottom` and turned by each quarter turn,
    // matches the top's aligned by `room_from_top`.
    let turn_scores_of = |room_from_top: &Rotation3<f64>, room_from_bottom: &Rotation3<f64>| {
        let top_thumb = thumbnail(size, &top_pixels, thumb, &room_from_top.inverse());
        let mut scores = [f64::NEG_INFINITY; 4];
        for (q, slot) in scores.iter_mut().enumerate() {
            let camera_from_room = (quarter_turn(q as u8) * room_from_bottom).inverse();
            let bottom_thumb = thumbnail(size, &bottom_pixels, thumb, &camera_from_room);
            *slot = ncc(thumb, &top_thumb, &bottom_thumb, margin);
        }
        scores
    };
    let best_turn = |scores: &[f64; 4]| {
        (1..4u8)
            .fold(0u8, |best, q| if scores[q as usize] > scores[best as usize] { q } else { best })
    };
    let turn_scores =
        turn_scores_of(&top_alignment.room_from_camera, &bottom_alignment.room_from_camera);
    let quarter_turns = best_turn(&turn_scores);
    let turn = quarter_turn(quarter_turns);
    bottom_alignment.room_from_camera = turn * bottom_alignment.room_from_camera;
    for class in bottom_alignment.classes.iter_mut() {
        // A quarter turn swaps x and y.
        if quarter_turns % 2 == 1 {
            *class = class.map(|a| match a {
                Axis::X => Axis::Y,
                Axis::Y => Axis::X,
                Axis::Z => Axis::Z,
            });
        }
    }
    let mut pair = PairAlignment {
        top_from_bottom: top_alignment.room_from_camera.inverse()
            * bottom_alignment.room_from_camera,
        top: top_alignment,
        bottom: bottom_alignment,
        quarter_turns,
        turn_scores,
        shared: false,
    };
    // The rig mounts its cameras parallel: one rotation for both when it explains each image's
    // lines nearly as well as that image's own alignment and still matches the pictures unturned.
    let both = refine_shared(&pair.top, &pair.bottom, &params.align);
    let top_shared = classified(pair.top.segments.clone(), both, &params.align);
    let bottom_shared = classified(pair.bottom.segments.clone(), both, &params.align);
    if let (Ok(top_shared), Ok(bottom_shared)) = (top_shared, bottom_shared)
        && top_shared.score >= params.shared_min_fit * pair.top.score
        && bottom_shared.score >= params.shared_min_fit * pair.bottom.score
        && best_turn(&turn_scores_of(&both, &both)) == 0
    {
        pair.top = top_shared;
        pair.bottom = bottom_shared;
        pair.shared = true;
    }
    Ok(pair)
}

/// Rotation by `q` quarter turns about +z.
fn quarter_turn(q: u8) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), f64::from(q % 4) * std::f64::consts::FRAC_PI_2)
}

/// A grey thumbnail of the image in another frame, each pixel averaging a 3×3 patch of rays.
fn thumbnail(
    image: Equirect,
    pixels: &[f32],
    thumb: Equirect,
    src_from_dst: &Rotation3<f64>,
) -> Vec<f32> {
    let grey = luminance(pixels, 3);
    let factor = (image.width / thumb.width).max(1);
    let (small, grey) = box_downscale(image, &grey, factor);
    let mut out = vec![0.0f32; thumb.width * thumb.height];
    for v in 0..thumb.height {
        for u in 0..thumb.width {
            let mut sum = 0.0;
            for (du, dv) in [(-0.33, -0.33), (0.33, -0.33), (-0.33, 0.33), (0.33, 0.33)] {
                let d = src_from_dst * thumb.ray(u as f64 + du, v as f64 + dv);
                let mut value = [0.0f32];
                if let Some((su, sv)) = small.pixel(&d) {
                    equirect::sample_bilinear(small, &grey, 1, su, sv, &mut value);
                }
                sum += value[0];
            }
            out[v * thumb.width + u] = sum / 4.0;
        }
    }
    out
}

/// Normalised cross-correlation of two thumbnails, rows near the poles left out.
fn ncc(image: Equirect, a: &[f32], b: &[f32], pole_margin_rad: f64) -> f64 {
    let rows: Vec<usize> = (0..image.height)
        .filter(|&v| {
            let polar = image.polar(v as f64);
            polar > pole_margin_rad && polar < std::f64::consts::PI - pole_margin_rad
        })
        .collect();
    let values = || {
        rows.iter().flat_map(|&v| {
            (0..image.width).map(move |u| {
                (f64::from(a[v * image.width + u]), f64::from(b[v * image.width + u]))
            })
        })
    };
    let n = values().count().max(1) as f64;
    let (ma, mb) = values().fold((0.0, 0.0), |(x, y), (p, q)| (x + p / n, y + q / n));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (p, q) in values() {
        sab += (p - ma) * (q - mb);
        saa += (p - ma) * (p - ma);
        sbb += (q - mb) * (q - mb);
    }
    if saa > 0.0 && sbb > 0.0 { sab / (saa * sbb).sqrt() } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The real pairs (never copied into the project): `AVRECON_STEREO360_DIR`, else
    /// `../shared/data/stereo360` beside the crate, else the shared workspace copy.
    fn data_dir() -> std::path::PathBuf {
        let candidates = [
            std::env::var_os("AVRECON_STEREO360_DIR").map(std::path::PathBuf::from),
            Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/stereo360")),
            Some(std::path::PathBuf::from("/work/shared/data/stereo360")),
        ];
        let first = candidates.iter().flatten().find(|p| p.is_dir()).cloned();
        first.unwrap_or_else(|| std::path::PathBuf::from("../shared/data/stereo360"))
    }

    fn load(name: &str) -> Option<RgbImage> {
        let path = data_dir().join(name);
        let path = path.display();
        match image::open(path.to_string()) {
            Ok(img) => Some(img.to_rgb8()),
            Err(e) => {
                eprintln!("SKIPPED: cannot read {path} ({e}); real-image test not run");
                None
            }
        }
    }

    fn ypr(yaw_deg: f64, pitch_deg: f64, roll_deg: f64) -> Rotation3<f64> {
        // SPEC §1: R = Rz(yaw) · Rx(pitch) · Ry(roll).
        Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), pitch_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::y_axis(), roll_deg.to_radians())
    }

    /// `image` seen by a camera turned by `c0_from_c1` (the output pixel with ray d takes the
    /// input along `c0_from_c1 · d`), so `room_from_c1 = room_from_c0 · c0_from_c1`.
    fn turn_image(image: &RgbImage, c0_from_c1: &Rotation3<f64>) -> RgbImage {
        let size = Equirect::new(image.width() as usize, image.height() as usize);
        let rotated = equirect::rotate(size, &rgb_to_f32(image), 3, c0_from_c1);
        f32_to_rgb(size.width, size.height, &rotated)
    }

    fn deg(rad: f64) -> f64 {
        rad.to_degrees()
    }

    /// Renders the inside of an axis-aligned box room with a grid of dark lines on every face,
    /// seen from `camera_in_room` with orientation `room_from_camera` (2×2 supersampled).
    fn render_box_room(
        width: usize,
        room_min: Vector3<f64>,
        room_max: Vector3<f64>,
        camera_in_room: Vector3<f64>,
        room_from_camera: &Rotation3<f64>,
    ) -> RgbImage {
        let eq = Equirect::new(width, width / 2);
        let mut out = RgbImage::new(width as u32, (width / 2) as u32);
        for v in 0..eq.height {
            for u in 0..eq.width {
                let mut acc = [0.0f64; 3];
                for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                    let d = room_from_camera * eq.ray(u as f64 + du, v as f64 + dv);
                    let (mut t_hit, mut axis) = (f64::INFINITY, 0);
                    for i in 0..3 {
                        if d[i].abs() > 1e-12 {
                            let bound = if d[i] > 0.0 { room_max[i] } else { room_min[i] };
                            let t = (bound - camera_in_room[i]) / d[i];
                            if t < t_hit {
                                t_hit = t;
                                axis = i;
                            }
                        }
                    }
                    let q = camera_in_room + d * t_hit;
                    let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
                    let line = |x: f64, period: f64| (x / period).rem_euclid(1.0) < 0.06;
                    let dark = line(q[a], 0.45) || line(q[b], 0.35);
                    let tint = [0.9 - 0.2 * axis as f64, 0.7, 0.5 + 0.2 * axis as f64];
                    for c in 0..3 {
                        acc[c] += if dark { 0.1 } else { tint[c] } / 4.0;
                    }
                }
                out.put_pixel(u as u32, v as u32, Rgb(acc.map(|x| (x * 255.0) as u8)));
            }
        }
        out
    }

    #[test]
    fn cube_face_projection_round_trips() {
        for face in CubeFace::ALL {
            let d = face.ray(100, 12.25, 80.5);
            let (f, row, col) = CubeFace::project(&d, 100).expect("non-zero");
            assert_eq!(f, face);
            assert!((row - 12.25).abs() < 1e-9 && (col - 80.5).abs() < 1e-9);
        }
        // Neighbouring faces share their edges.
        let edge = CubeFace::Front.ray(64, -0.5, 10.0);
        let up = CubeFace::Up.ray(64, 63.5, 10.0);
        assert!((edge - up).norm() < 1e-12);
    }

    #[test]
    fn symmetries_are_24_distinct_rotations() {
        let s = manhattan_symmetries();
        assert_eq!(s.len(), 24);
        for (i, a) in s.iter().enumerate() {
            for b in &s[i + 1..] {
                assert!((a.inverse() * b).angle() > 1.0);
            }
        }
    }

    #[test]
    fn canonical_frame_follows_the_spec() {
        let r = ypr(37.0, 4.0, -3.0);
        for q in manhattan_symmetries() {
            let c = canonical_room_from_camera(&(q * r));
            assert!((c.matrix() - r.matrix()).norm() < 1e-12, "symmetry not undone");
        }
        // Yaw past 45°: +y becomes the next wall axis.
        let c = canonical_room_from_camera(&ypr(50.0, 0.0, 0.0));
        assert!((deg(c.angle()) - 40.0).abs() < 1e-9);
    }

    /// Great circles of seeded lines seen from a camera at `room_from_camera`: `counts[i]`
    /// lines along room axis `i`, each turned by `errors_rad[i]` about room z (a fragment of
    /// texture that is nearly straight), then `outliers` random circles. No image involved.
    fn great_circles(
        room_from_camera: &Rotation3<f64>,
        counts: [usize; 3],
        errors_rad: [f64; 3],
        outliers: usize,
        seed: u64,
    ) -> Vec<SphereSegment> {
        let mut x = seed | 1;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let camera_from_room = room_from_camera.inverse();
        let dummy =
            Segment { start: PixelPoint::new(0.0, 0.0), end: PixelPoint::new(0.0, 1.0), pixels: 2 };
        let mut normals = Vec::new();
        for (i, &count) in counts.iter().enumerate() {
            let along =
                Rotation3::from_axis_angle(&Vector3::z_axis(), errors_rad[i]) * Axis::ALL[i].unit();
            for _ in 0..count {
                let p = Vector3::new(next(), next(), next()) * 3.0;
                normals.push(p.cross(&along));
            }
        }
        for _ in 0..outliers {
            normals.push(Vector3::new(next(), next(), next()));
        }
        normals
            .into_iter()
            .map(|n_in_room| {
                let normal = (camera_from_room * n_in_room).normalize();
                let start = normal.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize();
                let end =
                    Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(normal), 0.2) * start;
                SphereSegment {
                    face: CubeFace::Front,
                    segment: dummy,
                    start,
                    end,
                    normal,
                    length_rad: 0.2,
                }
            })
            .collect()
    }

    #[test]
    fn search_recovers_the_rotation_of_ideal_great_circles_among_outliers() {
        let room_from_camera = ypr(-33.0, 3.5, -4.0);
        let segments =
            great_circles(&room_from_camera, [100, 100, 0], [0.0; 3], 100, 0x9e37_79b9_7f4a_7c15);
        let found = align_segments(segments, &AlignParams::default()).expect("aligned");
        let error = deg((found.room_from_camera.inverse() * room_from_camera).angle());
        assert!(error < 0.01, "error {error}°");
        assert!(found.inliers() >= 200);
    }

    #[test]
    fn the_shared_rotation_takes_each_axis_from_the_image_that_sees_it() {
        // Both cameras parallel. The top sees the vertical edges and a few texture fragments
        // 0.6° off the x axis (its yaw is theirs); the bottom sees the vertical edges and many
        // clean lines along y.
        let params = AlignParams::default();
        let room_from_camera = ypr(21.0, 1.5, -2.0);
        let fragment = 0.6f64.to_radians();
        let top = great_circles(&room_from_camera, [25, 0, 120], [fragment, 0.0, 0.0], 60, 7);
        let bottom = great_circles(&room_from_camera, [0, 120, 120], [0.0; 3], 60, 11);
        let top = align_segments(top, &params).expect("top aligned");
        let bottom = align_segments(bottom, &params).expect("bottom aligned");
        let error = |r: &Rotation3<f64>| deg(angle_up_to_symmetry(r, &room_from_camera));
        let shared = refine_shared(&top, &bottom, &params);
        eprintln!(
            "top's own {:.3}°, bottom's own {:.3}°, shared {:.3}°",
            error(&top.room_from_camera),
            error(&bottom.room_from_camera),
            error(&shared)
        );
        assert!(error(&top.room_from_camera) > 0.4, "the top alone follows its fragments");
        assert!(error(&shared) < 0.15, "shared {:.3}°", error(&shared));
        // Named in the top's canonical frame.
        assert!(deg((shared * top.room_from_camera.inverse()).angle()) < 1.0);
    }

    #[test]
    fn synthetic_box_room_rotation_is_recovered() {
        let params = AlignParams::default();
        let (lo, hi) = (Vector3::new(-2.1, -1.7, -1.4), Vector3::new(2.6, 3.1, 1.2));
        let camera = Vector3::new(0.2, -0.1, 0.0);
        for (yaw, pitch, roll) in [(30.0, 4.0, -3.0), (-44.0, -5.0, 5.0), (7.0, 1.5, 2.5)] {
            let room_from_camera = ypr(yaw, pitch, roll);
            let image = render_box_room(512, lo, hi, camera, &room_from_camera);
            let found = align(&image, &params).expect("aligned");
            let want = canonical_room_from_camera(&room_from_camera);
            let error = deg((found.room_from_camera.inverse() * want).angle());
            eprintln!(
                "synthetic ypr ({yaw}, {pitch}, {roll}): error {error:.3}°, {} of {} segments, \
                 score {:.2}, rms {:.3}°",
                found.inliers(),
                found.segments.len(),
                found.score,
                deg(found.rms_rad)
            );
            assert!(error < 0.5, "error {error}°");
        }
    }

    #[test]
    fn real_images_rotated_by_a_known_rotation_are_recovered() {
        let params = AlignParams::default();
        for name in ["room_top.png", "hall_top.png"] {
            let Some(image) = load(name) else { return };
            let r0 = align(&image, &params).expect("aligned").room_from_camera;
            for (yaw, pitch, roll) in [(30.0, 4.0, -3.0), (-40.0, -5.0, 5.0), (45.0, 2.5, -4.5)] {
                let c0_from_c1 = ypr(yaw, pitch, roll);
                let turned = turn_image(&image, &c0_from_c1);
                let found = align(&turned, &params).expect("aligned");
                let want = r0 * c0_from_c1;
                let error = deg(angle_up_to_symmetry(&found.room_from_camera, &want));
                let canonical = canonical_room_from_camera(&found.room_from_camera);
                eprintln!(
                    "{name} ypr ({yaw}, {pitch}, {roll}): error {error:.3}°, {} of {} segments",
                    found.inliers(),
                    found.segments.len()
                );
                assert!((canonical.matrix() - found.room_from_camera.matrix()).norm() < 1e-12);
                assert!(error < 0.5, "{name}: error {error}°");
            }
        }
    }

    #[test]
    fn pair_alignment_recovers_a_turned_bottom_camera() {
        let params = PairParams::default();
        let (Some(top), Some(bottom)) = (load("room_top.png"), load("room_bottom.png")) else {
            return;
        };
        let pair = align_pair(&top, &bottom, &params).expect("aligned pair");
        assert!(pair.shared, "the real rig's cameras are parallel");
        let best = pair.turn_scores[pair.quarter_turns as usize];
        eprintln!(
            "room pair: top_from_bottom {:.3}°, turns {}, scores {:?}",
            deg(pair.top_from_bottom.angle()),
            pair.quarter_turns,
            pair.turn_scores
        );
        for (q, s) in pair.turn_scores.iter().enumerate() {
            if q != pair.quarter_turns as usize {
                assert!(best > s + 0.1, "quarter turn not clear: {:?}", pair.turn_scores);
            }
        }
        // Turn the bottom camera by 130° yaw (so the quarter turn must be resolved) and tilt it.
        let b0_from_b1 = ypr(130.0, 3.0, -2.0);
        let turned = turn_image(&bottom, &b0_from_b1);
        let again = align_pair(&top, &turned, &params).expect("aligned pair");
        let want = pair.top_from_bottom * b0_from_b1;
        let error = deg((again.top_from_bottom.inverse() * want).angle());
        eprintln!("turned bottom: error {error:.3}°, turns {}", again.quarter_turns);
        assert!(error < 0.5, "error {error}°");
        assert!(!again.shared, "a camera turned 40° and tilted 3.6° is not parallel");
    }

    #[test]
    fn too_few_lines_is_an_error() {
        let blank = RgbImage::from_pixel(128, 64, Rgb([128, 128, 128]));
        assert!(matches!(
            align(&blank, &AlignParams::default()),
            Err(AlignError::TooFewLines { .. })
        ));
        let odd = RgbImage::new(100, 64);
        assert!(matches!(align(&odd, &AlignParams::default()), Err(AlignError::ImageSize { .. })));
    }
}
