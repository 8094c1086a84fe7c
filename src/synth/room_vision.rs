//! The vision half of `avrecon synth room` (SPEC §5): a small ray tracer that renders the
//! vertical stereo pair of equirectangular images of a shoebox room with axis-aligned boxes,
//! together with the per-pixel truth the stereo stages are scored against.
//!
//! What lives here: the scene types (serde, unknown fields refused), the materials of SPEC §5
//! with their procedural textures, point lights with 1/r² fall-off and shadows, sensor noise, and
//! [`render_stereo_pair`]. What does not: image files (the caller encodes the returned
//! [`image::RgbImage`]s), the audio half (`room_audio`), or any reconstruction.
//!
//! Frames (SPEC §1): the scene is given in the room frame (z up). The top camera sits at
//! `camera.position_m` with rotation `room_from_camera` (`camera.ypr_deg`, `R = Rz·Rx·Ry`);
//! the bottom camera has the same rotation and sits `baseline_m` below the top one along the
//! rig's own −z axis, so the pair is aligned to each other (same columns = same azimuth) but not
//! necessarily to the room. Each image follows `core::vision::equirect`'s conventions in its own
//! camera frame.
//!
//! Materials:
//! - `textured`: multi-octave value noise in two colours (wood planks with grain on a floor),
//!   a function of the 3D surface position so both cameras see the same texture;
//! - `featureless`: one uniform colour, only shading varies;
//! - `glass`: transmits most light straight through (thin-pane model, no refraction), with a
//!   faint tint and reflection — a matcher sees what lies behind it (through a glass *room
//!   side*, the outdoors: a textured shell [`OUTSIDE_M`] beyond the room on every side);
//! - `mirror`: reflects (recursive ray, `render.max_bounces` deep) with a faint grey diffuse part;
//! - `absorbent`: a dull, dark woven fabric with low-contrast mottling.
//!
//! Textures are filtered by the ray's footprint (octaves finer than two footprints fade out) and
//! every pixel is supersampled on an `n × n` grid, so the two views see the same band-limited
//! signal rather than aliasing differently.
//!
//! Scene JSON (every field documented on its type; `name`, `boxes`, `camera.ypr_deg`, and the
//! rig's `noise`, `lighting` and `render` may be left out). The `rig` is the `vision` block of a
//! room scene ([`StereoRig`]):
//! ```json
//! { "room": { "min_m": [-2, -2.5, -1.4], "max_m": [2, 2.5, 1.4],
//!             "materials": { "-x": "textured", "+x": "featureless", "-y": "textured",
//!                            "+y": "glass", "-z": "textured", "+z": "absorbent" } },
//!   "boxes": [ { "min_m": [0.5, 1, -1.4], "max_m": [1.5, 2, -0.7], "material": "textured",
//!                "label": "table" } ],
//!   "rig": { "camera": { "position_m": [0.3, -0.4, 0.1], "ypr_deg": [20, 2, -1],
//!                        "baseline_m": 0.2, "width": 512, "height": 256 },
//!            "noise": { "seed": 7, "sigma_dn": 1.0 } } }
//! ```

use image::RgbImage;
use nalgebra::{Rotation3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::core::geometry::Side;
use crate::core::geometry::pose::rotation_from_ypr_deg;
use crate::core::vision::equirect::Equirect;
use crate::synth::rng::Rng;

/// Largest image width accepted (the product's images go up to 3000×1500).
pub const MAX_WIDTH: usize = 8192;

// ---------------------------------------------------------------------------------------------
// Scene

/// A room with boxes seen by a vertical stereo pair of 360° cameras.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionScene {
    #[serde(default)]
    pub name: Option<String>,
    pub room: VisionRoom,
    /// Axis-aligned boxes inside the room (furniture, glass cabinets, mirrors).
    #[serde(default)]
    pub boxes: Vec<VisionBox>,
    /// The cameras and how the renderer sees through them.
    pub rig: StereoRig,
}

/// The stereo rig of a scene (top camera position and rotation in the room frame, baseline,
/// image size), sensor noise, lights and the ray tracer's tunables: the `vision` block of a
/// room scene (SPEC §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoRig {
    pub camera: StereoCamera,
    #[serde(default)]
    pub noise: SensorNoise,
    #[serde(default)]
    pub lighting: Lighting,
    #[serde(default)]
    pub render: VisionRenderParams,
    /// Draw the sensors for the cameras (sound passes them): the array as a textured plate
    /// [`ARRAY_PLATE_M`] across and 2 cm thick, the loudspeaker as a [`LOUDSPEAKER_M`] cube,
    /// each centred on its position — so that `array_pixel` and `source_pixel` can be tried.
    /// The room scene adds them to the boxes; the renderer itself draws only boxes.
    #[serde(default)]
    pub draw_sensors: bool,
}

/// Side of the plate that stands for the array when the sensors are drawn (m).
pub const ARRAY_PLATE_M: f64 = 0.22;
/// Side of the cube that stands for the loudspeaker when the sensors are drawn (m).
pub const LOUDSPEAKER_M: f64 = 0.15;

/// The shoebox in the room frame and the material of each of its six sides.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionRoom {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
    pub materials: SideMaterials,
}

/// One material per side of the room, keyed `-x`, `+x`, `-y`, `+y`, `-z` (floor), `+z` (ceiling).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SideMaterials {
    #[serde(rename = "-x")]
    pub neg_x: Material,
    #[serde(rename = "+x")]
    pub pos_x: Material,
    #[serde(rename = "-y")]
    pub neg_y: Material,
    #[serde(rename = "+y")]
    pub pos_y: Material,
    #[serde(rename = "-z")]
    pub neg_z: Material,
    #[serde(rename = "+z")]
    pub pos_z: Material,
}

impl SideMaterials {
    /// The same material on every side.
    pub fn uniform(material: Material) -> Self {
        Self {
            neg_x: material,
            pos_x: material,
            neg_y: material,
            pos_y: material,
            neg_z: material,
            pos_z: material,
        }
    }

    pub fn get(&self, side: Side) -> Material {
        match side {
            Side::NegX => self.neg_x,
            Side::PosX => self.pos_x,
            Side::NegY => self.neg_y,
            Side::PosY => self.pos_y,
            Side::NegZ => self.neg_z,
            Side::PosZ => self.pos_z,
        }
    }
}

/// The surface materials of SPEC §5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Material {
    Textured,
    Featureless,
    Glass,
    Mirror,
    Absorbent,
}

/// An axis-aligned box in the room frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionBox {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
    pub material: Material,
    /// Object label kept in the truth (`table`, `sofa`, …); free text.
    #[serde(default)]
    pub label: Option<String>,
}

/// The stereo rig and its images.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoCamera {
    /// Top camera's optical centre in the room frame (m).
    pub position_m: [f64; 3],
    /// `room_from_camera` as `[yaw, pitch, roll]` in degrees, `R = Rz(yaw)·Rx(pitch)·Ry(roll)`;
    /// zero when left out. Both cameras share it.
    #[serde(default)]
    pub ypr_deg: [f64; 3],
    /// Distance from the top to the bottom camera along the rig's −z axis (m), > 0.
    pub baseline_m: f64,
    /// Image width in pixels; must be `2 × height`, even, at most [`MAX_WIDTH`].
    pub width: usize,
    /// Image height in pixels, ≥ 8.
    pub height: usize,
}

impl StereoCamera {
    /// `room_from_camera`.
    pub fn rotation(&self) -> Rotation3<f64> {
        rotation_from_ypr_deg(self.ypr_deg)
    }

    /// Bottom camera's optical centre in the room frame.
    pub fn bottom_position_m(&self) -> Vector3<f64> {
        Vector3::from(self.position_m) - self.rotation() * Vector3::new(0.0, 0.0, self.baseline_m)
    }
}

/// Additive Gaussian sensor noise on the 8-bit values, independent per camera, pixel and channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    pub seed: u64,
    /// Standard deviation in 8-bit digital numbers (0 = noiseless), `0..=64`.
    pub sigma_dn: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self { seed: 1, sigma_dn: 0.0 }
    }
}

/// Ambient light plus point lights with 1/r² fall-off and hard shadows from the boxes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// Ambient irradiance (linear units; 1 lights a white surface fully), ≥ 0.
    pub ambient: f64,
    /// Point lights; `None` puts one light of intensity 3 above the room's centre, 0.8 m below
    /// the ceiling (at most half the room's height).
    pub lights: Option<Vec<PointLight>>,
    /// Linear exposure multiplier before the sRGB-like 1/2.2 gamma, > 0.
    pub exposure: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Self { ambient: 0.2, lights: None, exposure: 1.0 }
    }
}

/// An isotropic point light: irradiance `intensity · cos(incidence) / r²` (r in metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointLight {
    pub position_m: [f64; 3],
    pub intensity: f64,
}

/// Tunables of the ray tracer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionRenderParams {
    /// Supersampling grid per pixel side (1..=4): `n²` rays per pixel.
    pub samples_per_axis: usize,
    /// Longest chain of glass transmissions and mirror reflections (0..=8).
    pub max_bounces: usize,
    /// Seed of the procedural textures (separate from the noise seed, so noise can change while
    /// the scene stays the same).
    pub texture_seed: u64,
}

impl Default for VisionRenderParams {
    fn default() -> Self {
        Self { samples_per_axis: 2, max_bounces: 4, texture_seed: 1 }
    }
}

// ---------------------------------------------------------------------------------------------
// Output

/// The surface a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HitSurface {
    /// A side of the room.
    Room(Side),
    /// A face of `boxes[index]`.
    Box { index: usize, face: Side },
    /// The outdoors' shell, seen only through a glass room side (never a camera's first hit).
    Outside(Side),
}

/// How far beyond each side of the room the outdoors' textured shell stands, metres.
pub const OUTSIDE_M: f64 = 3.0;

/// Per-pixel truth of the top image (row-major, `width × height`), all at pixel centres.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionTruth {
    pub width: usize,
    pub height: usize,
    /// Range from the top camera to the first surface hit (m), including glass and mirror
    /// surfaces themselves.
    pub range_m: Vec<f32>,
    /// Range a perfect stereo matcher would report: through glass to the first opaque surface,
    /// and for mirrors the unfolded path length to what the mirror shows (m); NaN when the chain
    /// exceeds `max_bounces`.
    pub apparent_range_m: Vec<f32>,
    /// Material of the first surface hit.
    pub material: Vec<Material>,
    /// The first surface hit.
    pub surface: Vec<HitSurface>,
    /// Whether the first hit point is visible from the bottom camera too, directly or through
    /// glass (false = occluded in the bottom view, the pixels a bidirectional check should
    /// reject).
    pub visible_from_bottom: Vec<bool>,
    /// `room_from_camera` of both cameras.
    pub room_from_camera: Rotation3<f64>,
    pub top_camera_m: Vector3<f64>,
    pub bottom_camera_m: Vector3<f64>,
}

/// The rendered pair and its truth.
#[derive(Debug, Clone)]
pub struct StereoRender {
    pub top: RgbImage,
    pub bottom: RgbImage,
    pub truth: VisionTruth,
}

/// Why a scene cannot be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoomVisionError {
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> RoomVisionError {
    RoomVisionError::Invalid { field: field.into(), message: message.into() }
}

// ---------------------------------------------------------------------------------------------
// Validation

fn check_box(field: &str, min: [f64; 3], max: [f64; 3]) -> Result<(), RoomVisionError> {
    if min.iter().chain(max.iter()).any(|v| !v.is_finite()) {
        return Err(invalid(field, "corners must be finite numbers"));
    }
    if (0..3).any(|a| min[a] >= max[a]) {
        return Err(invalid(field, "min_m must be smaller than max_m on every axis"));
    }
    Ok(())
}

fn inside(p: &Vector3<f64>, min: [f64; 3], max: [f64; 3], margin: f64) -> bool {
    (0..3).all(|a| p[a] > min[a] + margin && p[a] < max[a] - margin)
}

fn validate(scene: &VisionScene) -> Result<(), RoomVisionError> {
    let room = &scene.room;
    check_box("room", room.min_m, room.max_m)?;
    for (i, b) in scene.boxes.iter().enumerate() {
        check_box(&format!("boxes[{i}]"), b.min_m, b.max_m)?;
    }
    let cam = &scene.rig.camera;
    if cam.position_m.iter().chain(cam.ypr_deg.iter()).any(|v| !v.is_finite()) {
        return Err(invalid("camera", "position and angles must be finite numbers"));
    }
    if !(cam.baseline_m > 0.0 && cam.baseline_m.is_finite()) {
        return Err(invalid("camera.baseline_m", "must be a positive number"));
    }
    if cam.height < 8 || cam.width != 2 * cam.height || cam.width > MAX_WIDTH {
        return Err(invalid(
            "camera.width",
            format!("need width = 2 × height, height ≥ 8, width ≤ {MAX_WIDTH}"),
        ));
    }
    let top = Vector3::from(cam.position_m);
    let bottom = cam.bottom_position_m();
    for (name, p) in [("top", top), ("bottom", bottom)] {
        if !inside(&p, room.min_m, room.max_m, 1e-3) {
            return Err(invalid("camera", format!("the {name} camera is outside the room")));
        }
        if let Some(i) = scene.boxes.iter().position(|b| inside(&p, b.min_m, b.max_m, -1e-3)) {
            return Err(invalid("camera", format!("the {name} camera is inside boxes[{i}]")));
        }
    }
    let noise = &scene.rig.noise;
    if !(0.0..=64.0).contains(&noise.sigma_dn) {
        return Err(invalid("noise.sigma_dn", "must be within 0..=64"));
    }
    let light = &scene.rig.lighting;
    if !(light.ambient >= 0.0 && light.ambient.is_finite()) {
        return Err(invalid("lighting.ambient", "must be a non-negative number"));
    }
    if !(light.exposure > 0.0 && light.exposure.is_finite()) {
        return Err(invalid("lighting.exposure", "must be a positive number"));
    }
    for (i, l) in light.lights.iter().flatten().enumerate() {
        let p = Vector3::from(l.position_m);
        if !(l.intensity >= 0.0 && l.intensity.is_finite()) {
            return Err(invalid(format!("lighting.lights[{i}].intensity"), "must be ≥ 0"));
        }
        if !inside(&p, room.min_m, room.max_m, 1e-3) {
            return Err(invalid(format!("lighting.lights[{i}]"), "must be inside the room"));
        }
    }
    let r = &scene.rig.render;
    if !(1..=4).contains(&r.samples_per_axis) {
        return Err(invalid("render.samples_per_axis", "must be within 1..=4"));
    }
    if r.max_bounces > 8 {
        return Err(invalid("render.max_bounces", "must be within 0..=8"));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Ray tracing

/// Offset of secondary rays off a surface (m).
const EPS_M: f64 = 1e-6;
/// Transmission and reflection of a glass face; tint multiplies the transmitted light.
const GLASS_TRANSMIT: f64 = 0.86;
const GLASS_REFLECT: f64 = 0.07;
const GLASS_TINT: [f64; 3] = [0.92, 0.98, 0.96];
/// Mirror reflectance and the albedo of its faint diffuse part.
const MIRROR_REFLECT: f64 = 0.88;
const MIRROR_DIFFUSE: f64 = 0.06;

#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f64,
    /// Unit normal facing the incoming ray.
    normal: Vector3<f64>,
    axis: usize,
    surface: HitSurface,
    material: Material,
    /// Index into the surface textures: room sides 0..6, box i → 6 + i.
    texture: usize,
}

/// Colours and seeds of one surface's texture.
#[derive(Debug, Clone, Copy)]
struct SurfaceLook {
    seed: u64,
    base: [f64; 3],
    second: [f64; 3],
    /// Planks with grain instead of mottled noise (textured floors).
    planks: bool,
}

struct Tracer<'a> {
    scene: &'a VisionScene,
    lights: Vec<PointLight>,
    looks: Vec<SurfaceLook>,
}

/// Slab intersection of a ray with a box: `(t_near, axis_near, t_far, axis_far)`.
/// Where `o + t d` leaves the box `min…max` seen from inside: `(t, axis, side)`, `t > EPS_M`.
fn exit(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    min: [f64; 3],
    max: [f64; 3],
) -> Option<(f64, usize, Side)> {
    let [_, _, t1, a1] = slab(o, d, min, max)?;
    let axis = a1 as usize;
    (t1 > EPS_M).then(|| (t1, axis, Side::of(axis, d[axis] > 0.0)))
}

fn slab(o: &Vector3<f64>, d: &Vector3<f64>, min: [f64; 3], max: [f64; 3]) -> Option<[f64; 4]> {
    let (mut t0, mut a0, mut t1, mut a1) = (f64::NEG_INFINITY, 0usize, f64::INFINITY, 0usize);
    for a in 0..3 {
        if d[a].abs() < 1e-15 {
            if o[a] < min[a] || o[a] > max[a] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[a];
        let (mut ta, mut tb) = ((min[a] - o[a]) * inv, (max[a] - o[a]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        if ta > t0 {
            t0 = ta;
            a0 = a;
        }
        if tb < t1 {
            t1 = tb;
            a1 = a;
        }
    }
    (t0 <= t1).then_some([t0, a0 as f64, t1, a1 as f64])
}

fn facing_normal(axis: usize, d: &Vector3<f64>) -> Vector3<f64> {
    let mut n = Vector3::zeros();
    n[axis] = if d[axis] > 0.0 { -1.0 } else { 1.0 };
    n
}

fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn hash2(seed: u64, i: i64, j: i64) -> f64 {
    let mut h = seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h ^= (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h = (h ^ (h >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 29)).wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^= h >> 32;
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `⌊x⌋` as an integer without a libm call (`f64::floor` is one on baseline x86-64); exact for
/// the texture coordinates here (|x| < 2⁶³).
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// Smooth value noise in `[0, 1)` on a unit lattice.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (i, j) = (floor_i64(x), floor_i64(y));
    let (xf, yf) = (i as f64, j as f64);
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (sx, sy) = (fade(x - xf), fade(y - yf));
    let a = hash2(seed, i, j) + (hash2(seed, i + 1, j) - hash2(seed, i, j)) * sx;
    let b = hash2(seed, i, j + 1) + (hash2(seed, i + 1, j + 1) - hash2(seed, i, j + 1)) * sx;
    a + (b - a) * sy
}

/// Fractal value noise with octaves from `coarse_m` down, each octave faded out as its
/// wavelength approaches the footprint (anti-aliasing). Result roughly in `[0, 1]`.
fn fbm(seed: u64, s: f64, t: f64, coarse_m: f64, octaves: usize, gain: f64, footprint: f64) -> f64 {
    let (mut sum, mut norm, mut amp, mut wavelength) = (0.0, 0.0, 1.0, coarse_m);
    for o in 0..octaves {
        // Full weight above 2 footprints, none below one.
        let w = ((wavelength / footprint.max(1e-9)) - 1.0).clamp(0.0, 1.0);
        // Octaves below the footprint contribute their mean only (and cost nothing).
        let n = if w > 0.0 {
            value_noise(seed.wrapping_add(o as u64 * 7919), s / wavelength, t / wavelength)
        } else {
            0.5
        };
        sum += amp * (w * n + (1.0 - w) * 0.5);
        norm += amp;
        amp *= gain;
        wavelength *= 0.5;
    }
    sum / norm
}

impl<'a> Tracer<'a> {
    fn new(scene: &'a VisionScene) -> Self {
        let room = &scene.room;
        let lights = scene.rig.lighting.lights.clone().unwrap_or_else(|| {
            let c = [
                0.5 * (room.min_m[0] + room.max_m[0]),
                0.5 * (room.min_m[1] + room.max_m[1]),
                room.max_m[2] - 0.8f64.min(0.5 * (room.max_m[2] - room.min_m[2])),
            ];
            vec![PointLight { position_m: c, intensity: 3.0 }]
        });
        let palette: [[f64; 3]; 8] = [
            [0.80, 0.72, 0.60],
            [0.62, 0.70, 0.78],
            [0.75, 0.62, 0.55],
            [0.66, 0.76, 0.62],
            [0.82, 0.80, 0.74],
            [0.70, 0.60, 0.72],
            [0.55, 0.42, 0.30],
            [0.78, 0.68, 0.50],
        ];
        let seed = scene.rig.render.texture_seed;
        // Six sides, the boxes, and the outdoors.
        let looks = (0..7 + scene.boxes.len())
            .map(|k| {
                let mut rng = Rng::stream(seed, &[0x7E47, k as u64]);
                let base = palette[(rng.next_u64() % 8) as usize];
                let second = palette[(rng.next_u64() % 8) as usize];
                let second = mix(second, [0.15, 0.12, 0.1], 0.5);
                SurfaceLook { seed: rng.next_u64(), base, second, planks: k == 4 }
            })
            .collect();
        Self { scene, lights, looks }
    }

    /// Nearest surface along `o + t d` (`d` unit) with `t > EPS_M`: the room, a box, or — for a
    /// ray that left the room through glass — the outdoors' shell; `None` only beyond that.
    fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        let room = &self.scene.room;
        let hit = |t, axis, surface, material, texture| Hit {
            t,
            normal: facing_normal(axis, d),
            axis,
            surface,
            material,
            texture,
        };
        let inside = (0..3).all(|a| o[a] >= room.min_m[a] && o[a] <= room.max_m[a]);
        let mut best: Option<Hit> = if inside {
            // The room seen from inside: the exit of its slab.
            exit(o, d, room.min_m, room.max_m).map(|(t, axis, side)| {
                hit(t, axis, HitSurface::Room(side), room.materials.get(side), side as usize)
            })
        } else {
            let lo = room.min_m.map(|v| v - OUTSIDE_M);
            let hi = room.max_m.map(|v| v + OUTSIDE_M);
            let outdoors = 6 + self.scene.boxes.len();
            exit(o, d, lo, hi).map(|(t, axis, side)| {
                hit(t, axis, HitSurface::Outside(side), Material::Textured, outdoors)
            })
        };
        for (index, b) in self.scene.boxes.iter().enumerate() {
            let Some([t0, a0, t1, a1]) = slab(o, d, b.min_m, b.max_m) else { continue };
            let (t, axis, entering) = if t0 > EPS_M {
                (t0, a0 as usize, true)
            } else if t1 > EPS_M {
                (t1, a1 as usize, false)
            } else {
                continue;
            };
            if best.is_some_and(|h| h.t <= t) {
                continue;
            }
            // The face's outward direction: against the ray when entering, along it on exit.
            let face = Side::of(axis, (d[axis] > 0.0) != entering);
            best = Some(Hit {
                t,
                normal: facing_normal(axis, d),
                axis,
                surface: HitSurface::Box { index, face },
                material: b.material,
                texture: 6 + index,
            });
        }
        best
    }

    /// Whether anything opaque blocks the segment from `p` to `light` (glass lets light pass).
    fn shadowed(&self, p: &Vector3<f64>, light: &Vector3<f64>) -> bool {
        let to = light - p;
        let dist = to.norm();
        let d = to / dist;
        self.scene.boxes.iter().any(|b| {
            b.material != Material::Glass
                && slab(p, &d, b.min_m, b.max_m)
                    .is_some_and(|[t0, _, t1, _]| t1 > EPS_M && t0 < dist - EPS_M && t1 > t0)
        })
    }

    /// Whether the surface point `p` is seen from `eye`: nothing but glass lies in between.
    fn sees(&self, eye: &Vector3<f64>, p: &Vector3<f64>) -> bool {
        let to = p - eye;
        let dist = to.norm();
        let d = to / dist;
        let (mut o, mut travelled) = (*eye, 0.0);
        let tolerance = 1e-4 + 1e-5 * dist;
        for _ in 0..=2 * self.scene.boxes.len() + 1 {
            let Some(hit) = self.intersect(&o, &d) else { return false };
            if travelled + hit.t >= dist - tolerance {
                return true;
            }
            if hit.material != Material::Glass {
                return false;
            }
            travelled += hit.t;
            o += d * hit.t;
        }
        false
    }

    /// Irradiance at `p` with normal `n`: ambient plus the visible point lights.
    fn irradiance(&self, p: &Vector3<f64>, n: &Vector3<f64>) -> f64 {
        let mut e = self.scene.rig.lighting.ambient;
        for l in &self.lights {
            let lp = Vector3::from(l.position_m);
            let to = lp - p;
            let r2 = to.norm_squared();
            let cos = n.dot(&to) / r2.sqrt();
            if cos > 0.0 && !self.shadowed(&(p + n * 1e-5), &lp) {
                e += l.intensity * cos / r2;
            }
        }
        e
    }

    /// Albedo of the surface at `p`; `footprint_m` is the ray's width there.
    fn albedo(&self, hit: &Hit, p: &Vector3<f64>, footprint_m: f64) -> [f64; 3] {
        let look = &self.looks[hit.texture];
        let (ia, ib) = match hit.axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let (s, t) = (p[ia], p[ib]);
        match hit.material {
            Material::Featureless => look.base,
            Material::Textured if look.planks => {
                // Planks 0.18 m wide along s, with a per-plank tint and stretched grain.
                let plank = (t / 0.18).floor();
                let tint = hash2(look.seed, plank as i64, 17);
                let grain = 0.6 * fbm(look.seed, s * 0.2, t, 0.3, 8, 0.8, footprint_m)
                    + 0.4 * fbm(look.seed ^ 0xF1, s, t, 0.2, 7, 0.8, footprint_m);
                let seam = ((t / 0.18).rem_euclid(1.0) - 0.5).abs() * 2.0;
                let seam_w = (0.9 + 0.1 * (footprint_m / 0.01).min(1.0)).min(0.98);
                let seam_dark = if seam > seam_w { 0.55 } else { 1.0 };
                let c =
                    mix(look.base, look.second, (0.25 + 0.5 * tint + grain - 0.5).clamp(0., 1.));
                c.map(|v| v * seam_dark * (0.2 + 1.6 * grain))
            }
            Material::Textured => {
                let n1 = fbm(look.seed, s, t, 0.8, 10, 0.8, footprint_m);
                let n2 = fbm(look.seed ^ 0x55, s + 11.3, t - 4.1, 0.5, 6, 0.6, footprint_m);
                let c = mix(look.base, look.second, ((n2 - 0.5) * 2.5 + 0.5).clamp(0.0, 1.0));
                c.map(|v| v * (0.75 + 2.0 * (n1 - 0.5)).clamp(0.1, 1.5))
            }
            Material::Absorbent => {
                let weave_m = 0.008;
                let w = ((weave_m / footprint_m.max(1e-9)) - 1.0).clamp(0.0, 1.0);
                let tau = std::f64::consts::TAU;
                let weave = (tau * s / weave_m).sin() * (tau * t / weave_m).sin();
                let mottle = fbm(look.seed, s, t, 0.3, 6, 0.6, footprint_m);
                let v = 0.85 + 0.12 * w * weave + 0.4 * (mottle - 0.5);
                mix(look.base, [0.2, 0.2, 0.25], 0.6).map(|c| c * v)
            }
            Material::Glass | Material::Mirror => [MIRROR_DIFFUSE; 3],
        }
    }

    /// Linear radiance along a ray; `path_m` is the length travelled so far and `pixel_rad`
    /// the ray's angular width (for the texture footprint).
    fn radiance(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        path_m: f64,
        bounces: usize,
        pixel_rad: f64,
    ) -> [f64; 3] {
        let Some(hit) = self.intersect(o, d) else { return [0.0; 3] };
        let p = o + d * hit.t;
        let path = path_m + hit.t;
        let reflect = d - hit.normal * (2.0 * d.dot(&hit.normal));
        match hit.material {
            Material::Glass => {
                let e = self.irradiance(&p, &hit.normal);
                let own = e * 0.02;
                if bounces == 0 {
                    return [own + 0.1; 3];
                }
                let through = self.radiance(&(p + d * EPS_M), d, path, bounces - 1, pixel_rad);
                let back = if bounces >= 2 {
                    self.radiance(&(p + hit.normal * EPS_M), &reflect, path, bounces - 2, pixel_rad)
                } else {
                    [0.0; 3]
                };
                std::array::from_fn(|c| {
                    GLASS_TRANSMIT * GLASS_TINT[c] * through[c] + GLASS_REFLECT * back[c] + own
                })
            }
            Material::Mirror => {
                let e = self.irradiance(&p, &hit.normal);
                let own = e * MIRROR_DIFFUSE;
                if bounces == 0 {
                    return [own; 3];
                }
                let seen = self.radiance(
                    &(p + hit.normal * EPS_M),
                    &reflect,
                    path,
                    bounces - 1,
                    pixel_rad,
                );
                seen.map(|c| MIRROR_REFLECT * c + own)
            }
            _ => {
                let cos = (-d.dot(&hit.normal)).max(0.05);
                let footprint = path * pixel_rad / cos.max(0.25);
                let a = self.albedo(&hit, &p, footprint);
                let e = self.irradiance(&p, &hit.normal);
                a.map(|c| c * e)
            }
        }
    }

    /// Range along the unfolded ray to the first opaque surface (through glass, via mirrors).
    fn apparent_range(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let (mut o, mut d, mut path) = (*o, *d, 0.0);
        for _ in 0..=self.scene.rig.render.max_bounces {
            let Some(hit) = self.intersect(&o, &d) else { return f64::NAN };
            path += hit.t;
            let p = o + d * hit.t;
            match hit.material {
                Material::Glass => o = p + d * EPS_M,
                Material::Mirror => {
                    d -= hit.normal * (2.0 * d.dot(&hit.normal));
                    o = p + hit.normal * EPS_M;
                }
                _ => return path,
            }
        }
        f64::NAN
    }
}

/// Tone curve: a soft shoulder `1 − exp(−1.4 x)` (no hard clipping of bright walls) then the
/// 1/2.2 gamma, to 8-bit.
fn encode(linear: f64, exposure: f64) -> f64 {
    let x = (linear * exposure).max(0.0);
    255.0 * (1.0 - (-1.4 * x).exp()).powf(1.0 / 2.2)
}

/// Render one camera's image (rows in parallel).
fn render_view(tracer: &Tracer, origin: &Vector3<f64>, camera_index: u64) -> RgbImage {
    let scene = tracer.scene;
    let (w, h) = (scene.rig.camera.width, scene.rig.camera.height);
    let image = Equirect::new(w, h);
    let room_from_camera = scene.rig.camera.rotation();
    let n = scene.rig.render.samples_per_axis;
    let pixel_rad = std::f64::consts::PI / h as f64 / n as f64;
    let (sigma, seed) = (scene.rig.noise.sigma_dn, scene.rig.noise.seed);
    let exposure = scene.rig.lighting.exposure;
    let bounces = scene.rig.render.max_bounces;
    let mut data = vec![0u8; w * h * 3];
    data.par_chunks_mut(w * 3).enumerate().for_each(|(v, row)| {
        let mut rng = Rng::stream(seed, &[0x5E45, camera_index, v as u64]);
        for u in 0..w {
            let mut sum = [0.0f64; 3];
            for sy in 0..n {
                for sx in 0..n {
                    let fu = u as f64 + (sx as f64 + 0.5) / n as f64 - 0.5;
                    let fv = v as f64 + (sy as f64 + 0.5) / n as f64 - 0.5;
                    let d = room_from_camera * image.ray(fu, fv);
                    let c = tracer.radiance(origin, &d, 0.0, bounces, pixel_rad);
                    (0..3).for_each(|k| sum[k] += c[k]);
                }
            }
            for k in 0..3 {
                let mut value = encode(sum[k] / (n * n) as f64, exposure);
                if sigma > 0.0 {
                    value += sigma * rng.normal();
                }
                row[u * 3 + k] = value.round().clamp(0.0, 255.0) as u8;
            }
        }
    });
    // The buffer has exactly w·h·3 bytes, so this cannot fail.
    RgbImage::from_raw(w as u32, h as u32, data).unwrap_or_default()
}

/// Render the stereo pair and the top camera's truth.
///
/// ```
/// use avrecon::synth::room_vision::*;
/// let scene = VisionScene {
///     name: None,
///     room: VisionRoom {
///         min_m: [-2.0, -2.5, -1.4],
///         max_m: [2.0, 2.5, 1.4],
///         materials: SideMaterials::uniform(Material::Textured),
///     },
///     boxes: vec![],
///     rig: StereoRig {
///         camera: StereoCamera {
///             position_m: [0.2, -0.3, 0.1],
///             ypr_deg: [0.0; 3],
///             baseline_m: 0.2,
///             width: 32,
///             height: 16,
///         },
///         noise: SensorNoise::default(),
///         lighting: Lighting::default(),
///         render: VisionRenderParams::default(),
///         draw_sensors: false,
///     },
/// };
/// let pair = render_stereo_pair(&scene).unwrap();
/// assert_eq!(pair.top.dimensions(), (32, 16));
/// // Row 15 of 16 looks almost straight down at the floor 1.5 m below.
/// let r = pair.truth.range_m[15 * 32];
/// assert!((r - 1.5).abs() < 0.05, "{r}");
/// ```
///
/// # Errors
/// [`RoomVisionError::Invalid`] naming the field when the scene is not renderable (degenerate
/// boxes, a camera outside the room or inside a box, a bad size, out-of-range parameters).
pub fn render_stereo_pair(scene: &VisionScene) -> Result<StereoRender, RoomVisionError> {
    validate(scene)?;
    let tracer = Tracer::new(scene);
    let cam = &scene.rig.camera;
    let top_m = Vector3::from(cam.position_m);
    let bottom_m = cam.bottom_position_m();
    let top = render_view(&tracer, &top_m, 0);
    let bottom = render_view(&tracer, &bottom_m, 1);
    let truth = render_truth(&tracer, &top_m, &bottom_m);
    Ok(StereoRender { top, bottom, truth })
}

/// Truth range of every pixel of a `camera.width × camera.height` equirectangular image seen
/// from the top camera whose pixel ray `d` is the scene direction `scene_from_image · d`, e.g.
/// the top image resampled into an estimated room frame (then `scene_from_image` is
/// `camera.rotation() · room_from_camera_estimateᵀ`). The range is the apparent one of
/// [`VisionTruth::apparent_range_m`] (what a perfect stereo matcher reports), NaN where none.
/// With `scene_from_image = camera.rotation()` it is that field exactly.
///
/// # Errors
/// As [`render_stereo_pair`].
pub fn apparent_range_image(
    scene: &VisionScene,
    scene_from_image: &Rotation3<f64>,
) -> Result<Vec<f32>, RoomVisionError> {
    validate(scene)?;
    let tracer = Tracer::new(scene);
    let cam = &scene.rig.camera;
    let (w, h) = (cam.width, cam.height);
    let image = Equirect::new(w, h);
    let top_m = Vector3::from(cam.position_m);
    Ok((0..w * h)
        .into_par_iter()
        .map(|i| {
            let d = scene_from_image * image.ray((i % w) as f64, (i / w) as f64);
            tracer.apparent_range(&top_m, &d) as f32
        })
        .collect())
}

type TruthPixel = (f32, f32, Material, HitSurface, bool);

fn render_truth(tracer: &Tracer, top_m: &Vector3<f64>, bottom_m: &Vector3<f64>) -> VisionTruth {
    let cam = &tracer.scene.rig.camera;
    let (w, h) = (cam.width, cam.height);
    let image = Equirect::new(w, h);
    let room_from_camera = cam.rotation();
    let pixels: Vec<TruthPixel> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let d = room_from_camera * image.ray((i % w) as f64, (i / w) as f64);
            let Some(hit) = tracer.intersect(top_m, &d) else {
                return (
                    f32::NAN,
                    f32::NAN,
                    Material::Featureless,
                    HitSurface::Room(Side::PosZ),
                    false,
                );
            };
            let p = top_m + d * hit.t;
            let visible = tracer.sees(bottom_m, &p);
            let apparent = tracer.apparent_range(top_m, &d);
            (hit.t as f32, apparent as f32, hit.material, hit.surface, visible)
        })
        .collect();
    VisionTruth {
        width: w,
        height: h,
        range_m: pixels.iter().map(|p| p.0).collect(),
        apparent_range_m: pixels.iter().map(|p| p.1).collect(),
        material: pixels.iter().map(|p| p.2).collect(),
        surface: pixels.iter().map(|p| p.3).collect(),
        visible_from_bottom: pixels.iter().map(|p| p.4).collect(),
        room_from_camera,
        top_camera_m: *top_m,
        bottom_camera_m: *bottom_m,
    }
}

/// The room the accuracy tests and benchmarks render: 4 × 5 × 2.8 m, textured walls except a
/// featureless +x wall, a textured cabinet 1.15 m tall, a glass cabinet in front of the −x wall, a mirror
/// panel on the +y wall, two lights, sensor noise σ = 1 DN; the camera 0.3 m off-centre,
/// 1.55 m above the floor, not rotated.
pub fn demo_scene(width: usize, baseline_m: f64) -> VisionScene {
    let mut materials = SideMaterials::uniform(Material::Textured);
    materials.pos_x = Material::Featureless;
    VisionScene {
        name: Some("test room".into()),
        room: VisionRoom { min_m: [-1.7, -2.2, -1.5], max_m: [2.3, 2.8, 1.3], materials },
        boxes: vec![
            VisionBox {
                min_m: [-0.9, 0.6, -1.5],
                max_m: [0.1, 1.2, -0.35],
                material: Material::Textured,
                label: Some("cabinet".into()),
            },
            VisionBox {
                min_m: [-1.7, -1.6, -1.5],
                max_m: [-1.2, -0.4, 0.3],
                material: Material::Glass,
                label: Some("glass cabinet".into()),
            },
            VisionBox {
                min_m: [0.6, 2.76, -0.6],
                max_m: [1.6, 2.8, 0.8],
                material: Material::Mirror,
                label: Some("mirror".into()),
            },
        ],
        rig: StereoRig {
            camera: StereoCamera {
                position_m: [0.3, -0.2, 0.05],
                ypr_deg: [0.0; 3],
                baseline_m,
                width,
                height: width / 2,
            },
            noise: SensorNoise { seed: 3, sigma_dn: 1.0 },
            lighting: Lighting {
                ambient: 0.25,
                lights: Some(vec![
                    PointLight { position_m: [0.5, 0.3, 0.4], intensity: 1.8 },
                    PointLight { position_m: [-1.0, -1.5, 0.3], intensity: 1.0 },
                ]),
                exposure: 1.0,
            },
            render: VisionRenderParams::default(),
            draw_sensors: false,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_json_round_trips_and_refuses_typos() {
        let scene = demo_scene(64, 0.2);
        let json = serde_json::to_string(&scene).expect("json");
        let back: VisionScene = serde_json::from_str(&json).expect("parses");
        assert_eq!(back, scene);
        let typo = json.replacen("baseline_m", "baseline", 1);
        assert!(serde_json::from_str::<VisionScene>(&typo).is_err());
        let minimal = r#"{"room": {"min_m": [-2,-2,-1], "max_m": [2,2,1.5],
            "materials": {"-x": "textured", "+x": "glass", "-y": "mirror", "+y": "absorbent",
                          "-z": "featureless", "+z": "textured"}},
            "rig": {"camera": {"position_m": [0,0,0], "baseline_m": 0.2, "width": 16, "height": 8}}}"#;
        let s: VisionScene = serde_json::from_str(minimal).expect("minimal scene");
        assert!(render_stereo_pair(&s).is_ok());
    }

    #[test]
    fn bad_scenes_name_the_field() {
        let mut s = demo_scene(64, 0.2);
        s.rig.camera.position_m = [0.3, -0.2, -1.4];
        let err = render_stereo_pair(&s).expect_err("bottom camera below the floor");
        assert!(err.to_string().contains("bottom camera"), "{err}");
        let mut s = demo_scene(64, 0.2);
        s.rig.camera.height = 31;
        assert!(render_stereo_pair(&s).is_err());
        let mut s = demo_scene(64, 0.2);
        s.boxes[0].max_m[2] = s.boxes[0].min_m[2];
        assert!(render_stereo_pair(&s).expect_err("flat box").to_string().contains("boxes[0]"));
    }

    #[test]
    fn truth_ranges_match_the_geometry() {
        let s = demo_scene(128, 0.2);
        let pair = render_stereo_pair(&s).expect("renders");
        let t = &pair.truth;
        let image = Equirect::new(128, 64);
        let cam = Vector3::from(s.rig.camera.position_m);
        let mut checked = 0;
        for v in (2..62).step_by(5) {
            for u in (0..128).step_by(7) {
                let i = v * 128 + u;
                let HitSurface::Room(side) = t.surface[i] else { continue };
                // Distance to that wall plane along the ray.
                let d = image.ray(u as f64, v as f64);
                let a = side.axis();
                let plane = if side.is_max() { s.room.max_m[a] } else { s.room.min_m[a] };
                let want = (plane - cam[a]) / d[a];
                assert!((t.range_m[i] as f64 - want).abs() < 1e-4, "pixel ({u},{v})");
                checked += 1;
            }
        }
        assert!(checked > 50);
        // Glass pixels: the apparent range is beyond the glass; the range is the glass itself.
        let glass: Vec<usize> =
            (0..t.material.len()).filter(|&i| t.material[i] == Material::Glass).collect();
        assert!(!glass.is_empty());
        assert!(glass.iter().all(|&i| t.apparent_range_m[i] > t.range_m[i]));
        // The renders are deterministic and the two views differ.
        let again = render_stereo_pair(&s).expect("renders");
        assert_eq!(again.top, pair.top);
        assert_ne!(pair.top, pair.bottom);
    }

    #[test]
    fn rotated_rig_sees_the_same_room() {
        // Yaw 45°, pitch 5°, roll −4°: every truth range puts its point on the surface it
        // names, and the bottom camera sits along the rotated rig axis.
        let mut s = demo_scene(96, 0.2);
        s.rig.camera.ypr_deg = [45.0, 5.0, -4.0];
        let pair = render_stereo_pair(&s).expect("renders");
        let t = &pair.truth;
        let axis = t.room_from_camera * Vector3::z();
        assert!(((t.top_camera_m - t.bottom_camera_m) - axis * 0.2).norm() < 1e-12);
        assert!(axis.z < 0.999, "the rig is tilted");
        let image = Equirect::new(96, 48);
        let mut on_walls = 0;
        for i in (0..96 * 48).step_by(13) {
            let d = t.room_from_camera * image.ray((i % 96) as f64, (i / 96) as f64);
            let p = t.top_camera_m + d * t.range_m[i] as f64;
            let (plane, a) = match t.surface[i] {
                HitSurface::Room(side) => {
                    let a = side.axis();
                    (if side.is_max() { s.room.max_m[a] } else { s.room.min_m[a] }, a)
                }
                HitSurface::Box { index, face } => {
                    let (b, a) = (&s.boxes[index], face.axis());
                    (if face.is_max() { b.max_m[a] } else { b.min_m[a] }, a)
                }
                HitSurface::Outside(side) => panic!("a first hit outside the room: {side:?}"),
            };
            assert!((p[a] - plane).abs() < 1e-4, "pixel {i}: {p} vs plane {plane} on axis {a}");
            on_walls += usize::from(matches!(t.surface[i], HitSurface::Room(_)));
        }
        assert!(on_walls > 200);
    }

    #[test]
    fn apparent_range_image_follows_the_given_rotation() {
        let mut s = demo_scene(96, 0.2);
        s.rig.camera.ypr_deg = [30.0, 3.0, -2.0];
        let t = render_stereo_pair(&s).expect("renders").truth;
        let same = apparent_range_image(&s, &t.room_from_camera).expect("ray-casts");
        let equal = |a: f32, b: f32| a == b || (a.is_nan() && b.is_nan());
        assert!(same.iter().zip(&t.apparent_range_m).all(|(&a, &b)| equal(a, b)));
        // The image of the unrotated frame: each pixel's range reaches the surface along the
        // unrotated ray (room walls give the plane distance).
        let level = apparent_range_image(&s, &Rotation3::identity()).expect("ray-casts");
        assert!(!level.iter().zip(&same).all(|(&a, &b)| equal(a, b)));
        let image = Equirect::new(96, 48);
        let cam = Vector3::from(s.rig.camera.position_m);
        // Straight down (bottom row, any column) and straight up meet floor and ceiling.
        let down = level[47 * 96 + 5] as f64 * image.ray(5.0, 47.0);
        assert!((cam.z + down.z - s.room.min_m[2]).abs() < 1e-3, "{down}");
        let up = level[5] as f64 * image.ray(5.0, 0.0);
        assert!((cam.z + up.z - s.room.max_m[2]).abs() < 1e-3, "{up}");
    }

    #[test]
    fn mirror_shows_the_room_behind_the_camera() {
        // A mirror covering the +y wall: the pixel looking straight at it sees the −y wall,
        // whose apparent range is the unfolded path.
        let mut s = demo_scene(64, 0.2);
        s.boxes.clear();
        s.room.materials.pos_y = Material::Mirror;
        let pair = render_stereo_pair(&s).expect("renders");
        let i = 15 * 64 + 32; // horizon, +y
        let t = &pair.truth;
        assert_eq!(t.material[i], Material::Mirror);
        let dy = 2.8 - (-0.2);
        let want = dy + (2.8 - (-2.2));
        let d = Equirect::new(64, 32).ray(32.0, 15.0);
        assert!((t.apparent_range_m[i] as f64 - want / d.y).abs() < 1e-3);
        assert!((t.range_m[i] as f64 - dy / d.y).abs() < 1e-4);
    }
}
