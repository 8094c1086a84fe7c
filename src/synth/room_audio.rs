//! The audio half of `avrecon synth room` (SPEC §5, issue 4 point 8): seeded multichannel room
//! impulse responses of a shoebox room with boxes in it, rendered by the image-source method,
//! together with the list of image sources that produced them (the truth reflector localisation
//! is tested against), and the swept-sine recording a lab would make of the same room.
//! Writing WAV files, manifests and `truth.json` is the CLI's business; nothing here does I/O.
//!
//! # Model
//! - **Room** (Allen & Berkley 1979): every image source of the box `[min_m, max_m]` up to
//!   `render.max_order` reflections, each wall with its own frequency-independent pressure
//!   reflection coefficient (`reflection`, in `[0, 1]`; absorption `α = 1 − β²`). The image's
//!   weight is the product of the coefficients of the walls it bounced off.
//! - **Boxes**: each face is a finite rectangle with the box's coefficient. Paths of up to
//!   `render.box_order` (0, 1 or 2) reflections that include at least one box face (box face,
//!   box face then wall, wall then box face, face then face) are found by mirroring the source
//!   in the faces and back-tracing from each microphone (Borish 1984): an image counts for a
//!   microphone only if every specular point lies on its rectangle (edges included) and on the
//!   reflecting side of it. Higher orders via boxes are not rendered, and boxes get no images of
//!   their own in the room's walls beyond those second-order paths.
//! - **Occlusion**: every straight leg of every path (the direct sound, room images — whose
//!   reflection points are found by folding the unfolded path back into the room — and box
//!   paths) is tested against every box, so a box shadows the direct sound, wall reflections
//!   and other boxes. There is no diffraction and no transmission: a shadowed path is simply
//!   absent at that microphone.
//! - **Propagation**: arrival `d / c` after emission (sample 0 is the emission time), pressure
//!   `weight / d` (1/r spreading, unit amplitude at 1 m), no air absorption.
//! - **Fractional delays**: each arrival is a Hann-windowed sinc of `render.sinc_taps` taps and
//!   cutoff `render.sinc_cutoff` × Nyquist, centred on the exact arrival time (so it starts
//!   `taps/2` samples early) with unit gain at DC; its peak height is `cutoff × amplitude`.
//! - **Diffuse tail** (`noise.tail`): `plane_waves` independent Gaussian noises from directions
//!   drawn uniformly on the sphere, each with the envelope `10^(−3 (t − t0) / RT60)` from
//!   `t0` = the direct sound's arrival at the array centre plus `onset_s` (with a short raised
//!   cosine fade-in), low-passed like the pulses (raised-cosine roll-off from 0.8 to 1.0 × the
//!   pulse cutoff) and delayed to each microphone exactly in the frequency domain — so the tail is
//!   spatially diffuse (its inter-microphone coherence tends to `sinc(k d)`) rather than
//!   independent per channel. Its energy at the array centre is the direct sound's energy there
//!   divided by `10^(drr_db / 10)`.
//! - **Sensor noise** (`noise.snr_db`): independent white Gaussian noise per channel with power
//!   = mean power of the noise-free responses (all channels, whole length) / `10^(snr_db / 10)`.
//! - Randomness: xoshiro256++ seeded through SplitMix64 with one stream per purpose and index
//!   (tail plane wave `k`, sensor noise of channel `m`, recording noise of channel `m`), so the
//!   same scene and seed give the same samples on any number of threads.
//!
//! # Scene (JSON, unknown fields refused)
//! ```json
//! {
//!   "name": "UR2",
//!   "room": { "min_m": [-2.61, -2.07, -1.49], "max_m": [2.83, 3.5, 1.42],
//!             "reflection": { "-x": 0.9, "+x": 0.95, "-y": 0.9, "+y": 0.9, "-z": 0.8, "+z": 0.9 } },
//!   "boxes": [ { "min_m": [-2.61, -1.0, -1.49], "max_m": [-1.45, 1.0, -1.01], "reflection": 0.6 } ],
//!   "array": { "centre_m": [0.1, 0.98, -0.42], "rotation": { "ypr_deg": [0, 0, 0] },
//!              "mics_m": [[0.085, 0.0, 0.0], …] },
//!   "source_m": [0.07, -1.29, -0.42],
//!   "sample_rate_hz": 48000, "length_s": 0.5, "speed_of_sound_mps": 343.0,
//!   "noise": { "seed": 1, "snr_db": 30.0,
//!              "tail": { "rt60_s": 0.4, "drr_db": 6.0, "onset_s": 0.005, "fade_s": 0.002, "plane_waves": 64 } },
//!   "render": { "max_order": 3, "box_order": 1, "sinc_taps": 64, "sinc_cutoff": 0.9 }
//! }
//! ```
//! Positions are in the room frame (SPEC §1, z up); `mics_m` are in the array's own frame and
//! placed by `p_in_room = centre_m + R · p_in_array`. `name`, `boxes`, `rotation`,
//! `sample_rate_hz` (48 000), `length_s` (0.5), `speed_of_sound_mps` (343), `noise` (none) and
//! `render` (see [`RenderParams`]) may be left out.

use nalgebra::Vector3;
use rayon::prelude::*;
use rustfft::{FftPlanner, num_complex::Complex};
use serde::{Deserialize, Serialize};

use crate::core::audio::deconvolve::{self, DeconvolveError, SweepParams};
use crate::core::geometry::PoseError;
pub use crate::spec::RotationSpec;
use crate::synth::rng::Rng;
pub use crate::synth::room_vision::{ARRAY_PLATE_M, LOUDSPEAKER_M, StereoRig};
use crate::synth::room_vision::{Material, SideMaterials, VisionBox, VisionRoom, VisionScene};

const PI: f64 = std::f64::consts::PI;

/// Most samples a channel may have (a 60 s response at 48 kHz is 2.9 M).
pub const MAX_SAMPLES_PER_CHANNEL: usize = 4_000_000;

// ---------------------------------------------------------------------------------------------
// Scene

/// A room, its boxes, the array and the loudspeaker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomAudioScene {
    #[serde(default)]
    pub name: Option<String>,
    pub room: RoomSpec,
    #[serde(default)]
    pub boxes: Vec<BoxSpec>,
    pub array: ArrayPlacement,
    /// Loudspeaker (point source) in the room frame.
    pub source_m: [f64; 3],
    #[serde(default = "default_sample_rate_hz")]
    pub sample_rate_hz: u32,
    /// Length of each response (s).
    #[serde(default = "default_length_s")]
    pub length_s: f64,
    #[serde(default = "default_speed_of_sound_mps")]
    pub speed_of_sound_mps: f64,
    #[serde(default)]
    pub noise: NoiseParams,
    #[serde(default)]
    pub render: RenderParams,
    /// The stereo cameras; present, `synth room` renders `top.png` and `bottom.png` too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision: Option<StereoRig>,
}

impl RoomAudioScene {
    /// The scene as the stereo renderer takes it, when it has a `vision` block: room sides and
    /// boxes `textured` unless they say otherwise.
    pub fn vision_scene(&self) -> Option<VisionScene> {
        let vision = self.vision.as_ref()?;
        let materials = self.room.materials.unwrap_or(SideMaterials::uniform(Material::Textured));
        let mut boxes: Vec<VisionBox> = self
            .boxes
            .iter()
            .map(|b| VisionBox {
                min_m: b.min_m,
                max_m: b.max_m,
                material: b.material.unwrap_or(Material::Textured),
                label: b.label.clone(),
            })
            .collect();
        if vision.draw_sensors {
            let around = |c: [f64; 3], half: [f64; 3], label: &str| VisionBox {
                min_m: [0, 1, 2].map(|a| c[a] - half[a]),
                max_m: [0, 1, 2].map(|a| c[a] + half[a]),
                material: Material::Textured,
                label: Some(label.to_owned()),
            };
            let plate = 0.5 * ARRAY_PLATE_M;
            boxes.push(around(self.array.centre_m, [plate, plate, 0.01], "array"));
            boxes.push(around(self.source_m, [0.5 * LOUDSPEAKER_M; 3], "loudspeaker"));
        }
        Some(VisionScene {
            name: self.name.clone(),
            room: VisionRoom { min_m: self.room.min_m, max_m: self.room.max_m, materials },
            boxes,
            rig: vision.clone(),
        })
    }
}

fn default_sample_rate_hz() -> u32 {
    48_000
}
fn default_length_s() -> f64 {
    0.5
}
fn default_speed_of_sound_mps() -> f64 {
    343.0
}

/// The shoebox: its corners and one reflection coefficient per wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomSpec {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
    pub reflection: FaceReflections,
    /// What each side looks like to the cameras (vision scenes only; all `textured` when left
    /// out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub materials: Option<SideMaterials>,
}

/// Pressure reflection coefficients of the six walls, in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceReflections {
    #[serde(rename = "-x")]
    pub neg_x: f64,
    #[serde(rename = "+x")]
    pub pos_x: f64,
    #[serde(rename = "-y")]
    pub neg_y: f64,
    #[serde(rename = "+y")]
    pub pos_y: f64,
    #[serde(rename = "-z")]
    pub neg_z: f64,
    #[serde(rename = "+z")]
    pub pos_z: f64,
}

impl FaceReflections {
    /// The same coefficient on every wall.
    pub fn uniform(beta: f64) -> Self {
        Self { neg_x: beta, pos_x: beta, neg_y: beta, pos_y: beta, neg_z: beta, pos_z: beta }
    }

    pub fn get(&self, face: Face) -> f64 {
        match face {
            Face::NegX => self.neg_x,
            Face::PosX => self.pos_x,
            Face::NegY => self.neg_y,
            Face::PosY => self.pos_y,
            Face::NegZ => self.neg_z,
            Face::PosZ => self.pos_z,
        }
    }
}

/// An axis-aligned box inside the room with one reflection coefficient for its faces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
    pub reflection: f64,
    /// What the box looks like to the cameras (vision scenes only; `textured` when left out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<Material>,
    /// What the box is (`table`, `cabinet`, …), carried into the truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
}

/// Where the array is and where its microphones are in its own frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrayPlacement {
    pub centre_m: [f64; 3],
    /// `room_from_array`; identity when left out.
    #[serde(default)]
    pub rotation: RotationSpec,
    /// Microphone positions in the array frame, in channel order.
    pub mics_m: Vec<[f64; 3]>,
}

/// Randomness, sensor noise and the diffuse tail.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseParams {
    pub seed: u64,
    /// Signal-to-noise ratio of the sensor noise (dB); `None` = no sensor noise.
    pub snr_db: Option<f64>,
    /// The diffuse reverberant tail; `None` = none.
    pub tail: Option<TailParams>,
}

impl Default for NoiseParams {
    fn default() -> Self {
        Self { seed: 1, snr_db: None, tail: None }
    }
}

/// The diffuse, exponentially decaying tail.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TailParams {
    /// Time for the tail's energy to fall by 60 dB (s).
    pub rt60_s: f64,
    /// Direct-to-reverberant energy ratio at the array centre (dB).
    pub drr_db: f64,
    /// Start of the tail after the direct sound reaches the array centre (s).
    pub onset_s: f64,
    /// Raised-cosine fade-in of the tail (s).
    pub fade_s: f64,
    /// Plane waves summed to make the field diffuse (≥ 1).
    pub plane_waves: usize,
}

impl Default for TailParams {
    fn default() -> Self {
        Self { rt60_s: 0.4, drr_db: 6.0, onset_s: 0.005, fade_s: 0.002, plane_waves: 64 }
    }
}

/// Tunables of the image-source renderer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderParams {
    /// Highest number of wall reflections of the room's image sources (0..=30).
    pub max_order: usize,
    /// Highest order of paths that touch a box face: 0 (boxes only shadow), 1 or 2.
    pub box_order: usize,
    /// Length of the windowed-sinc fractional-delay pulse (even, 8..=1024 samples).
    pub sinc_taps: usize,
    /// Cutoff of the pulse as a fraction of the Nyquist frequency, in (0, 1].
    pub sinc_cutoff: f64,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self { max_order: 3, box_order: 1, sinc_taps: 64, sinc_cutoff: 0.9 }
    }
}

// ---------------------------------------------------------------------------------------------
// Output

/// A wall of the room or a face of a box, named by its outward axis direction.
pub use crate::core::geometry::Side as Face;

/// The surface a reflection happened on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// A wall of the room.
    Room(Face),
    /// A face of `boxes[index]`.
    Box { index: usize, face: Face },
}

/// One image source (order 0 = the loudspeaker itself) that reaches at least one microphone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageSourceInfo {
    pub position_m: [f64; 3],
    /// Number of reflections.
    pub order: usize,
    /// Surfaces in the order the sound meets them on its way to the array centre.
    pub surfaces: Vec<Surface>,
    /// Arrival time at the array centre after emission (s).
    pub delay_s: f64,
    /// Pressure at the array centre: product of reflection coefficients / distance (1 at 1 m).
    pub amplitude: f64,
    /// Microphones whose path from this image is valid and unobstructed.
    pub mics_heard: usize,
}

/// Rendered responses with their truth.
#[derive(Debug, Clone, PartialEq)]
pub struct RoomAudio {
    pub sample_rate_hz: u32,
    /// `channels[mic][sample]`; sample 0 is the emission time.
    pub channels: Vec<Vec<f64>>,
    /// Microphone positions in the room frame, in channel order.
    pub mics_m: Vec<[f64; 3]>,
    /// Image sources sorted by delay.
    pub image_sources: Vec<ImageSourceInfo>,
}

/// Why a scene cannot be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoomAudioError {
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    #[error("array.rotation: {0}")]
    Rotation(#[from] PoseError),
    #[error("sweep: {0}")]
    Sweep(#[from] DeconvolveError),
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> RoomAudioError {
    RoomAudioError::Invalid { field: field.into(), message: message.into() }
}

// ---------------------------------------------------------------------------------------------
// Geometry

type V3 = Vector3<f64>;

#[derive(Debug, Clone, Copy)]
struct Aabb {
    min: V3,
    max: V3,
}

impl Aabb {
    fn contains_closed(&self, p: &V3) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }

    /// Whether the open segment `p0 → p1` passes through the box's interior.
    fn blocks(&self, p0: &V3, p1: &V3) -> bool {
        const EPS: f64 = 1e-9;
        let d = p1 - p0;
        let (mut t_in, mut t_out) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            if d[a].abs() < 1e-15 {
                if p0[a] <= self.min[a] || p0[a] >= self.max[a] {
                    return false;
                }
            } else {
                let t1 = (self.min[a] - p0[a]) / d[a];
                let t2 = (self.max[a] - p0[a]) / d[a];
                t_in = t_in.max(t1.min(t2));
                t_out = t_out.min(t1.max(t2));
            }
        }
        t_out - t_in > EPS && t_out > EPS && t_in < 1.0 - EPS
    }
}

/// A reflecting axis-aligned rectangle.
#[derive(Debug, Clone, Copy)]
struct Plate {
    surface: Surface,
    axis: usize,
    offset: f64,
    /// +1 if the reflecting side is at larger coordinates, −1 otherwise.
    side: f64,
    /// Bounds of the rectangle on the three axes (the entry of `axis` is unused).
    min: V3,
    max: V3,
    beta: f64,
}

impl Plate {
    fn in_front(&self, p: &V3) -> bool {
        self.side * (p[self.axis] - self.offset) > 1e-12
    }

    fn mirror(&self, p: &V3) -> V3 {
        let mut q = *p;
        q[self.axis] = 2.0 * self.offset - p[self.axis];
        q
    }

    fn on_rectangle(&self, p: &V3) -> bool {
        const EPS: f64 = 1e-12;
        (0..3)
            .filter(|&a| a != self.axis)
            .all(|a| p[a] >= self.min[a] - EPS && p[a] <= self.max[a] + EPS)
    }
}

/// Validated scene in the room frame.
struct World {
    room: Aabb,
    room_beta: [f64; 6],
    boxes: Vec<Aabb>,
    plates: Vec<Plate>,
    source: V3,
    centre: V3,
    mics: Vec<V3>,
    fs: f64,
    len: usize,
    c: f64,
}

impl World {
    fn unobstructed(&self, points: &[V3]) -> bool {
        points.windows(2).all(|leg| self.boxes.iter().all(|b| !b.blocks(&leg[0], &leg[1])))
    }
}

/// A room image: lattice indices per axis.
#[derive(Debug, Clone, Copy)]
struct LatticeImage {
    position: V3,
    order: usize,
    weight: f64,
}

/// Image positions of the empty shoebox up to `max_order` (Allen & Berkley: per axis
/// `x = (1 − 2q)(s − a) + 2nL + a` with `|n − q|` reflections off the low wall and `|n|` off the
/// high one).
fn lattice_images(w: &World, max_order: usize) -> Vec<LatticeImage> {
    let r = max_order as i64;
    let mut per_axis: [Vec<(f64, usize, f64)>; 3] = Default::default();
    for (a, list) in per_axis.iter_mut().enumerate() {
        let (lo, hi) = (w.room.min[a], w.room.max[a]);
        let l = hi - lo;
        let u = w.source[a] - lo;
        let (beta_lo, beta_hi) = (w.room_beta[2 * a], w.room_beta[2 * a + 1]);
        for n in -r..=r {
            for q in 0..=1_i64 {
                let n_lo = (n - q).unsigned_abs() as usize;
                let n_hi = n.unsigned_abs() as usize;
                if n_lo + n_hi > max_order {
                    continue;
                }
                let x = lo + (1 - 2 * q) as f64 * u + 2.0 * n as f64 * l;
                let weight = beta_lo.powi(n_lo as i32) * beta_hi.powi(n_hi as i32);
                list.push((x, n_lo + n_hi, weight));
            }
        }
    }
    let mut out = Vec::new();
    for &(x, ox, wx) in &per_axis[0] {
        for &(y, oy, wy) in &per_axis[1] {
            for &(z, oz, wz) in &per_axis[2] {
                let order = ox + oy + oz;
                let weight = wx * wy * wz;
                if order <= max_order && weight > 0.0 {
                    out.push(LatticeImage { position: V3::new(x, y, z), order, weight });
                }
            }
        }
    }
    out
}

/// Walls crossed by the unfolded path from `image` to `receiver`, in order from the image, and
/// the reflection points folded back into the room.
fn unfold(w: &World, image: &V3, receiver: &V3) -> (Vec<Surface>, Vec<V3>) {
    let mut crossings: Vec<(f64, Face)> = Vec::new();
    for a in 0..3 {
        let (lo, l) = (w.room.min[a], w.room.max[a] - w.room.min[a]);
        let (ci, cr) = (image[a], receiver[a]);
        if (ci - cr).abs() < 1e-15 {
            continue;
        }
        // Lattice planes lo + k·l strictly between the receiver's cell (k = 0, 1) and the image.
        let k_image = ((ci - lo) / l).floor() as i64;
        let ks: Vec<i64> =
            if k_image >= 1 { (1..=k_image).collect() } else { (k_image + 1..=0).collect() };
        for k in ks {
            let plane = lo + k as f64 * l;
            let t = (plane - ci) / (cr - ci);
            crossings.push((t, Face::of(a, k.rem_euclid(2) == 1)));
        }
    }
    crossings.sort_by(|x, y| x.0.total_cmp(&y.0));
    let fold = |p: V3| {
        V3::from_fn(|a, _| {
            let (lo, l) = (w.room.min[a], w.room.max[a] - w.room.min[a]);
            let y = (p[a] - lo).rem_euclid(2.0 * l);
            lo + if y > l { 2.0 * l - y } else { y }
        })
    };
    let mut points = vec![w.source];
    points.extend(crossings.iter().map(|&(t, _)| fold(image + t * (receiver - image))));
    points.push(*receiver);
    (crossings.into_iter().map(|(_, f)| Surface::Room(f)).collect(), points)
}

/// Image of `source` in `plates` (in order) and, if it is valid for `receiver`, the path points
/// `source, P1, …, Pk, receiver` (Borish's back-tracing).
fn trace(source: &V3, plates: &[&Plate], receiver: &V3) -> Option<(V3, Vec<V3>)> {
    let mut images = vec![*source];
    for p in plates {
        let prev = images.last()?;
        if !p.in_front(prev) {
            return None;
        }
        images.push(p.mirror(prev));
    }
    let mut points = vec![*receiver];
    let mut from = *receiver;
    for (j, p) in plates.iter().enumerate().rev() {
        let image = images[j + 1];
        if !p.in_front(&from) {
            return None;
        }
        let denom = image[p.axis] - from[p.axis];
        let t = (p.offset - from[p.axis]) / denom;
        if !(t > 0.0 && t < 1.0) {
            return None;
        }
        let hit = from + t * (image - from);
        if !p.on_rectangle(&hit) {
            return None;
        }
        points.push(hit);
        from = hit;
    }
    points.push(*source);
    points.reverse();
    images.pop().map(|i| (i, points))
}

// ---------------------------------------------------------------------------------------------
// Rendering

/// Renders the responses of `scene` and lists their image sources.
///
/// # Errors
/// [`RoomAudioError::Invalid`] naming the scene field at fault (non-finite numbers, an empty or
/// inverted room or box, a box outside the room, a source or microphone outside the room or
/// inside a box, coefficients outside `[0, 1]`, bad rates, lengths or render parameters),
/// [`RoomAudioError::Rotation`] for a bad array rotation.
///
/// # Example
/// ```
/// use avrecon::synth::room_audio::*;
/// let scene = RoomAudioScene {
///     name: None,
///     room: RoomSpec { min_m: [-2.0, -2.5, -1.2], max_m: [3.0, 2.5, 1.6],
///                      reflection: FaceReflections::uniform(0.8), materials: None },
///     boxes: vec![],
///     array: ArrayPlacement { centre_m: [0.0; 3], rotation: RotationSpec::default(),
///                             mics_m: vec![[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]] },
///     source_m: [0.0, -1.5, 0.0],
///     sample_rate_hz: 16_000, length_s: 0.1, speed_of_sound_mps: 343.0,
///     noise: NoiseParams::default(), render: RenderParams::default(), vision: None,
/// };
/// let audio = render_room_audio(&scene)?;
/// assert_eq!(audio.channels.len(), 2);
/// assert_eq!(audio.image_sources.len(), 1 + 6 + 18 + 38); // orders 0..=3 of a shoebox
/// assert!((audio.image_sources[0].delay_s - 1.5 / 343.0).abs() < 1e-12);
/// # Ok::<(), RoomAudioError>(())
/// ```
pub fn render_room_audio(scene: &RoomAudioScene) -> Result<RoomAudio, RoomAudioError> {
    let w = validate(scene)?;
    let render = &scene.render;

    // Every (image, path) per microphone, and the truth list at the array centre.
    struct Candidate {
        position: V3,
        order: usize,
        weight: f64,
        plates: Option<Vec<usize>>,
    }
    let mut candidates: Vec<Candidate> = lattice_images(&w, render.max_order)
        .into_iter()
        .map(|l| Candidate { position: l.position, order: l.order, weight: l.weight, plates: None })
        .collect();
    let n_walls = 6;
    let box_plates: Vec<usize> = (n_walls..w.plates.len()).collect();
    let mut sequences: Vec<Vec<usize>> = Vec::new();
    if render.box_order >= 1 {
        sequences.extend(box_plates.iter().map(|&p| vec![p]));
    }
    if render.box_order >= 2 {
        for i in 0..w.plates.len() {
            for j in 0..w.plates.len() {
                if i != j && (i >= n_walls || j >= n_walls) {
                    sequences.push(vec![i, j]);
                }
            }
        }
    }
    for seq in sequences {
        let plates: Vec<&Plate> = seq.iter().map(|&i| &w.plates[i]).collect();
        // The image does not depend on the receiver; validity does, checked per microphone.
        let mut image = w.source;
        let mut ok = true;
        for p in &plates {
            ok &= p.in_front(&image);
            image = p.mirror(&image);
        }
        if ok {
            let weight = plates.iter().map(|p| p.beta).product::<f64>();
            if weight > 0.0 {
                candidates.push(Candidate {
                    position: image,
                    order: seq.len(),
                    weight,
                    plates: Some(seq),
                });
            }
        }
    }
    let max_delay_s = w.len as f64 / w.fs + render.sinc_taps as f64 / w.fs;
    candidates.retain(|c| {
        let nearest = w.mics.iter().map(|m| (c.position - m).norm()).fold(f64::INFINITY, f64::min);
        nearest / w.c <= max_delay_s
    });

    // Per microphone: the arrivals (delay samples, amplitude) that are valid and unobstructed.
    let path_ok = |cand: &Candidate, mic: &V3| -> bool {
        match &cand.plates {
            None => w.unobstructed(&unfold(&w, &cand.position, mic).1),
            Some(seq) => {
                let plates: Vec<&Plate> = seq.iter().map(|&i| &w.plates[i]).collect();
                trace(&w.source, &plates, mic).is_some_and(|(_, pts)| w.unobstructed(&pts))
            }
        }
    };
    let heard: Vec<Vec<bool>> =
        w.mics.par_iter().map(|mic| candidates.iter().map(|c| path_ok(c, mic)).collect()).collect();
    let pulse = Pulse::new(render.sinc_taps, render.sinc_cutoff);
    let mut channels: Vec<Vec<f64>> = w
        .mics
        .par_iter()
        .zip(&heard)
        .map(|(mic, heard)| {
            let mut h = vec![0.0; w.len];
            for (c, _) in candidates.iter().zip(heard).filter(|(_, ok)| **ok) {
                let d = (c.position - mic).norm();
                pulse.add(&mut h, d / w.c * w.fs, c.weight / d);
            }
            h
        })
        .collect();

    let mut image_sources: Vec<ImageSourceInfo> = candidates
        .iter()
        .enumerate()
        .filter_map(|(k, c)| {
            let mics_heard = heard.iter().filter(|h| h[k]).count();
            if mics_heard == 0 {
                return None;
            }
            let d = (c.position - w.centre).norm();
            let surfaces = match &c.plates {
                None => unfold(&w, &c.position, &w.centre).0,
                Some(seq) => seq.iter().map(|&i| w.plates[i].surface).collect(),
            };
            Some(ImageSourceInfo {
                position_m: c.position.into(),
                order: c.order,
                surfaces,
                delay_s: d / w.c,
                amplitude: c.weight / d,
                mics_heard,
            })
        })
        .collect();
    image_sources.sort_by(|a, b| a.delay_s.total_cmp(&b.delay_s));

    if let Some(tail) = &scene.noise.tail {
        add_tail(&w, tail, &pulse, scene.noise.seed, &mut channels);
    }
    if let Some(snr_db) = scene.noise.snr_db {
        add_sensor_noise(&mut channels, snr_db, scene.noise.seed, STREAM_SENSOR);
    }
    Ok(RoomAudio {
        sample_rate_hz: scene.sample_rate_hz,
        channels,
        mics_m: w.mics.iter().map(|m| (*m).into()).collect(),
        image_sources,
    })
}

/// Hann-windowed sinc fractional-delay pulse with unit DC gain.
struct Pulse {
    half_width: f64,
    cutoff: f64,
}

impl Pulse {
    fn new(taps: usize, cutoff: f64) -> Self {
        Self { half_width: taps as f64 / 2.0, cutoff }
    }

    fn value(&self, x: f64) -> f64 {
        if x.abs() >= self.half_width {
            return 0.0;
        }
        let arg = PI * self.cutoff * x;
        let sinc = if arg.abs() < 1e-12 { 1.0 } else { arg.sin() / arg };
        self.cutoff * sinc * 0.5 * (1.0 + (PI * x / self.half_width).cos())
    }

    /// Adds `amplitude × pulse(n − at)` to `h`.
    fn add(&self, h: &mut [f64], at: f64, amplitude: f64) {
        let first = (at - self.half_width).ceil().max(0.0) as usize;
        let last = ((at + self.half_width).floor().max(-1.0) + 1.0) as usize;
        for (n, v) in h.iter_mut().enumerate().take(last).skip(first) {
            *v += amplitude * self.value(n as f64 - at);
        }
    }
}

const STREAM_TAIL: u64 = 1;
/// Frequency bins per block of the tail's delay phasors.
const PHASOR_BLOCK: usize = 64;
const STREAM_SENSOR: u64 = 2;
const STREAM_RECORDING: u64 = 3;

/// Adds the diffuse tail (see the module docs) to every channel.
fn add_tail(w: &World, tail: &TailParams, pulse: &Pulse, seed: u64, channels: &mut [Vec<f64>]) {
    let direct_d = (w.source - w.centre).norm();
    let t0_s = direct_d / w.c + tail.onset_s;
    let envelope: Vec<f64> = (0..w.len)
        .map(|n| {
            let t = n as f64 / w.fs - t0_s;
            if t < 0.0 {
                return 0.0;
            }
            let fade =
                if t < tail.fade_s { 0.5 * (1.0 - (PI * t / tail.fade_s).cos()) } else { 1.0 };
            fade * 10f64.powf(-3.0 * t / tail.rt60_s)
        })
        .collect();
    let envelope_energy: f64 = envelope.iter().map(|e| e * e).sum();
    if envelope_energy <= 0.0 {
        return;
    }
    // Energy of the direct sound at the array centre, as rendered.
    let mut direct = vec![0.0; w.len];
    pulse.add(&mut direct, direct_d / w.c * w.fs, 1.0 / direct_d);
    let direct_energy: f64 = direct.iter().map(|v| v * v).sum();
    let k_waves = tail.plane_waves;

    let offsets: Vec<V3> = w.mics.iter().map(|m| m - w.centre).collect();
    let max_shift = offsets.iter().map(V3::norm).fold(0.0, f64::max) / w.c * w.fs;
    let fft_len = (w.len + 2 * max_shift.ceil() as usize + 2).next_power_of_two();
    let half = fft_len / 2 + 1;
    // Low-pass like the pulses (raised-cosine roll-off from 0.8 to 1.0 × their cutoff): a
    // fractional delay of noise that reaches Nyquist would smear sinc side lobes over the
    // whole response, a floor about 55 dB down that hides the decay.
    let taper: Vec<f64> = (0..half)
        .map(|k| {
            let f = 2.0 * k as f64 / fft_len as f64 / pulse.cutoff; // 1 = the pulses' cutoff
            if f <= 0.8 {
                1.0
            } else if f >= 1.0 {
                0.0
            } else {
                0.5 * (1.0 + (PI * (f - 0.8) / 0.2).cos())
            }
        })
        .collect();
    // Fraction of white-noise power the taper keeps (bins 1..N/2 count twice).
    let kept =
        (taper[0].powi(2) + 2.0 * taper[1..].iter().map(|t| t * t).sum::<f64>()) / fft_len as f64;
    let sigma = (direct_energy
        / 10f64.powf(tail.drr_db / 10.0)
        / envelope_energy
        / k_waves as f64
        / kept.max(1e-12))
    .sqrt();

    let mut planner = FftPlanner::new();
    let forward = planner.plan_fft_forward(fft_len);
    let inverse = planner.plan_fft_inverse(fft_len);
    // One noise per plane wave, its spectrum (bins 0..=N/2) and its direction of travel.
    let waves: Vec<(V3, Vec<Complex<f64>>)> = (0..k_waves)
        .into_par_iter()
        .map(|k| {
            let mut rng = Rng::stream(seed, &[STREAM_TAIL, k as u64]);
            let dir = loop {
                let v = V3::new(rng.normal(), rng.normal(), rng.normal());
                if v.norm() > 1e-9 {
                    break v.normalize();
                }
            };
            let mut buf: Vec<Complex<f64>> =
                envelope.iter().map(|e| Complex::new(sigma * e * rng.normal(), 0.0)).collect();
            buf.resize(fft_len, Complex::new(0.0, 0.0));
            forward.process(&mut buf);
            buf.truncate(half);
            buf.iter_mut().zip(&taper).for_each(|(b, t)| *b *= t);
            (dir, buf)
        })
        .collect();
    let mic_spectrum = |offset: &V3| -> Vec<Complex<f64>> {
        let mut acc = vec![Complex::new(0.0, 0.0); half];
        for (dir, spec) in &waves {
            // A wave travelling along `dir` reaches `offset` later by dir·offset / c.
            let delay_samples = dir.dot(offset) / w.c * w.fs;
            let step = Complex::from_polar(1.0, -2.0 * PI * delay_samples / fft_len as f64);
            // Phasors step^b as step^(block start) · step^j, so the inner loop has no chain.
            let mut table = [Complex::new(1.0, 0.0); PHASOR_BLOCK];
            for j in 1..PHASOR_BLOCK {
                table[j] = table[j - 1] * step;
            }
            let block_step = table[PHASOR_BLOCK - 1] * step;
            let mut base = Complex::new(1.0, 0.0);
            for (acc_block, spec_block) in
                acc.chunks_mut(PHASOR_BLOCK).zip(spec.chunks(PHASOR_BLOCK))
            {
                for ((a, s), t) in acc_block.iter_mut().zip(spec_block).zip(&table) {
                    *a += s * (base * t);
                }
                base *= block_step;
            }
        }
        acc
    };
    let scale = 1.0 / fft_len as f64;
    channels.par_chunks_mut(2).zip(offsets.par_chunks(2)).for_each(|(chans, offs)| {
        let a = mic_spectrum(&offs[0]);
        let b = offs.get(1).map(mic_spectrum);
        // Two real signals per inverse transform: z = A + jB with Hermitian A, B.
        let mut buf = vec![Complex::new(0.0, 0.0); fft_len];
        for (k, z) in buf.iter_mut().enumerate() {
            let (i, conj) = if k < half { (k, false) } else { (fft_len - k, true) };
            let get = |s: &Vec<Complex<f64>>| if conj { s[i].conj() } else { s[i] };
            let zb = b.as_ref().map_or(Complex::new(0.0, 0.0), get);
            *z = get(&a) + Complex::new(-zb.im, zb.re);
        }
        inverse.process(&mut buf);
        for (c, ch) in chans.iter_mut().enumerate() {
            for (v, z) in ch.iter_mut().zip(&buf) {
                *v += scale * if c == 0 { z.re } else { z.im };
            }
        }
    });
}

/// Adds white Gaussian noise at `snr_db` below the mean power of `channels`.
fn add_sensor_noise(channels: &mut [Vec<f64>], snr_db: f64, seed: u64, stream: u64) {
    let samples: usize = channels.iter().map(Vec::len).sum();
    if samples == 0 {
        return;
    }
    let power = channels.iter().flatten().map(|v| v * v).sum::<f64>() / samples as f64;
    let sigma = (power / 10f64.powf(snr_db / 10.0)).sqrt();
    channels.par_iter_mut().enumerate().for_each(|(m, ch)| {
        let mut rng = Rng::stream(seed, &[stream, m as u64]);
        ch.iter_mut().for_each(|v| *v += sigma * rng.normal());
    });
}

fn validate(scene: &RoomAudioScene) -> Result<World, RoomAudioError> {
    let finite3 = |field: &str, v: &[f64; 3]| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(V3::from(*v))
        } else {
            Err(invalid(field, "every coordinate must be a finite number"))
        }
    };
    let unit = |field: String, beta: f64| {
        if (0.0..=1.0).contains(&beta) {
            Ok(beta)
        } else {
            Err(invalid(field, format!("reflection coefficient {beta} must lie in [0, 1]")))
        }
    };
    let room = Aabb {
        min: finite3("/room/min_m", &scene.room.min_m)?,
        max: finite3("/room/max_m", &scene.room.max_m)?,
    };
    if (0..3).any(|a| room.max[a] - room.min[a] < 1e-3) {
        return Err(invalid(
            "/room/max_m",
            "the room must be at least 1 mm larger than min_m on every axis",
        ));
    }
    let mut room_beta = [0.0; 6];
    for (i, f) in Face::ALL.iter().enumerate() {
        let name = serde_json::to_value(f).ok().and_then(|v| v.as_str().map(str::to_owned));
        let name = name.unwrap_or_default();
        room_beta[i] = unit(format!("/room/reflection/{name}"), scene.room.reflection.get(*f))?;
    }
    let mut boxes = Vec::with_capacity(scene.boxes.len());
    for (i, b) in scene.boxes.iter().enumerate() {
        let bb = Aabb {
            min: finite3(&format!("/boxes/{i}/min_m"), &b.min_m)?,
            max: finite3(&format!("/boxes/{i}/max_m"), &b.max_m)?,
        };
        if (0..3).any(|a| bb.max[a] <= bb.min[a]) {
            return Err(invalid(
                format!("/boxes/{i}/max_m"),
                "must be larger than min_m on every axis",
            ));
        }
        if (0..3).any(|a| bb.min[a] < room.min[a] || bb.max[a] > room.max[a]) {
            return Err(invalid(format!("/boxes/{i}"), "the box must lie inside the room"));
        }
        unit(format!("/boxes/{i}/reflection"), b.reflection)?;
        boxes.push(bb);
    }
    let inside_air = |field: &str, p: &V3| {
        if (0..3).any(|a| p[a] <= room.min[a] || p[a] >= room.max[a]) {
            return Err(invalid(field, "must lie strictly inside the room"));
        }
        if let Some(i) = boxes.iter().position(|b| b.contains_closed(p)) {
            return Err(invalid(field, format!("lies inside or on box {i}")));
        }
        Ok(())
    };
    let source = finite3("/source_m", &scene.source_m)?;
    inside_air("/source_m", &source)?;
    let centre = finite3("/array/centre_m", &scene.array.centre_m)?;
    let rotation = scene.array.rotation.rotation()?;
    if scene.array.mics_m.is_empty() {
        return Err(invalid("/array/mics_m", "an array needs at least one microphone"));
    }
    let mut mics = Vec::with_capacity(scene.array.mics_m.len());
    for (i, m) in scene.array.mics_m.iter().enumerate() {
        let field = format!("/array/mics_m/{i}");
        let p = centre + rotation * finite3(&field, m)?;
        inside_air(&field, &p)?;
        if (p - source).norm() < 1e-3 {
            return Err(invalid(field, "is within 1 mm of the source"));
        }
        mics.push(p);
    }
    if scene.sample_rate_hz < 1_000 {
        return Err(invalid("/sample_rate_hz", "must be at least 1000 Hz"));
    }
    let fs = f64::from(scene.sample_rate_hz);
    let len_f = scene.length_s * fs;
    if !(len_f >= 1.0 && len_f <= MAX_SAMPLES_PER_CHANNEL as f64) {
        return Err(invalid(
            "/length_s",
            format!("must give between 1 and {MAX_SAMPLES_PER_CHANNEL} samples"),
        ));
    }
    let c = scene.speed_of_sound_mps;
    if !(c.is_finite() && (100.0..=2000.0).contains(&c)) {
        return Err(invalid("/speed_of_sound_mps", "must lie between 100 and 2000 m/s"));
    }
    let r = &scene.render;
    if r.max_order > 30 {
        return Err(invalid("/render/max_order", "must be at most 30"));
    }
    if r.box_order > 2 {
        return Err(invalid("/render/box_order", "must be 0, 1 or 2"));
    }
    if !r.sinc_taps.is_multiple_of(2) || !(8..=1024).contains(&r.sinc_taps) {
        return Err(invalid("/render/sinc_taps", "must be even, between 8 and 1024"));
    }
    if !(r.sinc_cutoff > 0.0 && r.sinc_cutoff <= 1.0) {
        return Err(invalid("/render/sinc_cutoff", "must lie in (0, 1]"));
    }
    if let Some(snr) = scene.noise.snr_db
        && !snr.is_finite()
    {
        return Err(invalid("/noise/snr_db", "must be a finite number"));
    }
    if let Some(t) = &scene.noise.tail {
        let checks = [
            ("rt60_s", t.rt60_s.is_finite() && t.rt60_s > 0.0),
            ("drr_db", t.drr_db.is_finite()),
            ("onset_s", t.onset_s.is_finite() && t.onset_s >= 0.0),
            ("fade_s", t.fade_s.is_finite() && t.fade_s >= 0.0),
            ("plane_waves", (1..=4096).contains(&t.plane_waves)),
        ];
        if let Some((name, _)) = checks.iter().find(|(_, ok)| !ok) {
            return Err(invalid(format!("/noise/tail/{name}"), "out of range"));
        }
    }

    let mut plates = Vec::new();
    for face in Face::ALL {
        let a = face.axis();
        plates.push(Plate {
            surface: Surface::Room(face),
            axis: a,
            offset: if face.is_max() { room.max[a] } else { room.min[a] },
            side: if face.is_max() { -1.0 } else { 1.0 },
            min: room.min,
            max: room.max,
            beta: room_beta[2 * a + usize::from(face.is_max())],
        });
    }
    for (index, (b, spec)) in boxes.iter().zip(&scene.boxes).enumerate() {
        for face in Face::ALL {
            let a = face.axis();
            plates.push(Plate {
                surface: Surface::Box { index, face },
                axis: a,
                offset: if face.is_max() { b.max[a] } else { b.min[a] },
                side: if face.is_max() { 1.0 } else { -1.0 },
                min: b.min,
                max: b.max,
                beta: spec.reflection,
            });
        }
    }
    Ok(World { room, room_beta, boxes, plates, source, centre, mics, fs, len: len_f as usize, c })
}

// ---------------------------------------------------------------------------------------------
// Swept-sine recording

/// Tunables of [`render_sweep_recording`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepRecordingParams {
    pub sweep: SweepParams,
    /// SNR of the noise added to the recording (dB, relative to its mean power); `None` = none.
    pub snr_db: Option<f64>,
    pub seed: u64,
}

impl Default for SweepRecordingParams {
    fn default() -> Self {
        Self { sweep: SweepParams::default(), snr_db: None, seed: 1 }
    }
}

/// The excitation and what each microphone recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRecording {
    pub sample_rate_hz: u32,
    pub sweep: Vec<f64>,
    /// `sweep ⊛ rir` per channel (`sweep.len() + rir.len() − 1` samples), plus noise.
    pub recording: Vec<Vec<f64>>,
}

/// Renders the exponential sweep and its recording through `channels` (impulse responses at
/// `sample_rate_hz`, best rendered without sensor noise: the noise of a swept-sine measurement
/// belongs to the recording, which `params.snr_db` adds).
///
/// # Errors
/// [`RoomAudioError::Sweep`] for bad sweep parameters, [`RoomAudioError::Invalid`] for no or
/// ragged channels or a non-finite SNR.
pub fn render_sweep_recording(
    channels: &[Vec<f64>],
    sample_rate_hz: u32,
    params: &SweepRecordingParams,
) -> Result<SweepRecording, RoomAudioError> {
    crate::core::audio::rir::check_channels(channels).map_err(|e| invalid("rir", e.to_string()))?;
    if params.snr_db.is_some_and(|s| !s.is_finite()) {
        return Err(invalid("snr_db", "must be a finite number"));
    }
    let sweep = deconvolve::exponential_sweep(&params.sweep, sample_rate_hz)?;
    let mut recording = deconvolve::fft_convolve(channels, &sweep);
    if let Some(snr_db) = params.snr_db {
        add_sensor_noise(&mut recording, snr_db, params.seed, STREAM_RECORDING);
    }
    Ok(SweepRecording { sample_rate_hz, sweep, recording })
}

// ---------------------------------------------------------------------------------------------
// The paper's rooms

/// The four rooms of the audio-visual paper's Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperRoom {
    /// Usability room 2: a living room with sofas and a table (Fig. 7, Table 3).
    Ur2,
    /// Listening room: nearly empty.
    Lr,
    /// Meeting room 2: cluttered; one cabinet is modelled.
    Mr2,
    /// Studio 1: a large hall.
    S1,
}

impl PaperRoom {
    pub const ALL: [PaperRoom; 4] = [PaperRoom::Ur2, PaperRoom::Lr, PaperRoom::Mr2, PaperRoom::S1];

    pub fn name(self) -> &'static str {
        match self {
            PaperRoom::Ur2 => "UR2",
            PaperRoom::Lr => "LR",
            PaperRoom::Mr2 => "MR2",
            PaperRoom::S1 => "S1",
        }
    }
}

/// A scene for one of the paper's rooms with the given microphones (array frame, e.g. the
/// `dual-circle-48` preset), order 3, 30 dB SNR and a diffuse tail.
///
/// Room sizes and the array and loudspeaker positions are Table 1's (room frame with its origin
/// at the top camera). Only UR2's walls are placed by the paper (Table 3's ground truth); for
/// the others the placement is ours: LR and S1 centred on the camera horizontally, MR2 shifted
/// so the array (at x = 2.09 m) is 1 m from the +x wall, and every floor 1.49 m below the
/// camera as in UR2. Boxes and reflection coefficients are plausible guesses, not measurements.
pub fn paper_scene(room: PaperRoom, mics_in_array_m: Vec<[f64; 3]>) -> RoomAudioScene {
    let b = |min_m: [f64; 3], max_m: [f64; 3], reflection: f64| BoxSpec {
        min_m,
        max_m,
        reflection,
        material: None,
        label: None,
    };
    let (min_m, max_m, reflection, boxes, centre_m, source_m, rt60_s) = match room {
        PaperRoom::Ur2 => (
            [-2.61, -2.07, -1.49],
            [2.83, 3.50, 1.42],
            // One whole side is glass (+x here), the floor is carpeted.
            FaceReflections {
                neg_x: 0.9,
                pos_x: 0.95,
                neg_y: 0.85,
                pos_y: 0.9,
                neg_z: 0.7,
                pos_z: 0.9,
            },
            vec![
                b([-2.61, -1.0, -1.49], [-1.45, 1.2, -1.01], 0.6), // left sofa
                b([1.79, -1.0, -1.49], [2.83, 1.2, -1.01], 0.6),   // right sofa
                b([-0.4, -0.5, -1.49], [0.6, 0.3, -0.95], 0.9),    // shiny centre table
            ],
            [0.1, 0.98, -0.42],
            [0.07, -1.29, -0.42],
            0.45,
        ),
        PaperRoom::Lr => (
            [-2.80, -2.50, -1.49],
            [2.80, 2.50, 1.41],
            FaceReflections::uniform(0.85),
            vec![],
            [-0.05, -0.01, -0.62],
            [-0.05, -1.95, -0.62],
            0.3,
        ),
        PaperRoom::Mr2 => (
            [-1.19, -2.50, -1.49],
            [3.09, 3.07, 0.83],
            FaceReflections { neg_z: 0.7, ..FaceReflections::uniform(0.9) },
            vec![b([-1.19, 1.8, -1.49], [-0.7, 3.07, -0.6], 0.85)], // cabinet
            [2.09, 1.11, -0.46],
            [2.21, -0.75, -0.46],
            0.5,
        ),
        PaperRoom::S1 => (
            [-7.275, -8.54, -1.49],
            [7.275, 8.54, 5.01],
            FaceReflections::uniform(0.9),
            vec![],
            [-2.65, 0.25, -0.41],
            [-2.65, 2.25, -0.41],
            1.2,
        ),
    };
    RoomAudioScene {
        name: Some(room.name().to_owned()),
        room: RoomSpec { min_m, max_m, reflection, materials: None },
        boxes,
        array: ArrayPlacement {
            centre_m,
            rotation: RotationSpec::default(),
            mics_m: mics_in_array_m,
        },
        source_m,
        sample_rate_hz: 48_000,
        length_s: 0.5,
        speed_of_sound_mps: 343.0,
        noise: NoiseParams {
            seed: 1,
            snr_db: Some(30.0),
            tail: Some(TailParams { rt60_s, ..TailParams::default() }),
        },
        render: RenderParams::default(),
        vision: None,
    }
}

// ---------------------------------------------------------------------------------------------
// Random numbers

// The generator is the simulators' shared one: `crate::synth::rng::Rng`.

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::audio::deconvolve::{DeconvolutionMethod, DeconvolveParams};

    const FS: u32 = 48_000;
    const C: f64 = 343.0;

    fn scene(
        reflection: FaceReflections,
        mics_m: Vec<[f64; 3]>,
        source_m: [f64; 3],
    ) -> RoomAudioScene {
        RoomAudioScene {
            name: None,
            room: RoomSpec {
                min_m: [-2.0, -2.5, -1.2],
                max_m: [3.0, 3.1, 1.6],
                reflection,
                materials: None,
            },
            boxes: vec![],
            array: ArrayPlacement { centre_m: [0.0; 3], rotation: RotationSpec::default(), mics_m },
            source_m,
            sample_rate_hz: FS,
            length_s: 0.1,
            speed_of_sound_mps: C,
            noise: NoiseParams::default(),
            render: RenderParams::default(),
            vision: None,
        }
    }

    fn only(face: Face, beta: f64) -> FaceReflections {
        let mut r = FaceReflections::uniform(0.0);
        match face {
            Face::NegX => r.neg_x = beta,
            Face::PosX => r.pos_x = beta,
            Face::NegY => r.neg_y = beta,
            Face::PosY => r.pos_y = beta,
            Face::NegZ => r.neg_z = beta,
            Face::PosZ => r.pos_z = beta,
        }
        r
    }

    /// Peak of the band-limited (sinc-interpolated) signal within a sample of `near`.
    fn interpolated_peak(h: &[f64], near: f64) -> (f64, f64) {
        let value = |t: f64| {
            let lo = (t - 64.0).floor().max(0.0) as usize;
            let hi = ((t + 64.0).ceil() as usize).min(h.len());
            (lo..hi)
                .map(|n| {
                    let x = PI * (t - n as f64);
                    h[n] * if x.abs() < 1e-12 { 1.0 } else { x.sin() / x }
                })
                .sum::<f64>()
        };
        (0..=2000)
            .map(|i| near - 1.0 + i as f64 * 1e-3)
            .map(|t| (t, value(t)))
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .unwrap_or((near, 0.0))
    }

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        (V3::from(a) - V3::from(b)).norm()
    }

    #[test]
    fn direct_sound_lands_at_its_fractional_delay_with_one_over_r() {
        let mics = vec![[0.085, 0.0, 0.0], [-0.03, 0.101, 0.02], [0.0, -0.106, -0.01]];
        let source = [0.37, -1.613, 0.21];
        let audio = render_room_audio(&scene(FaceReflections::uniform(0.0), mics, source))
            .expect("valid scene");
        assert_eq!(audio.image_sources.len(), 1);
        for (h, mic) in audio.channels.iter().zip(&audio.mics_m) {
            let d = dist(*mic, source);
            let predicted = d / C * f64::from(FS);
            let (at, height) = interpolated_peak(h, predicted.round());
            assert!((at - predicted).abs() < 0.05, "peak at {at}, predicted {predicted}");
            let amplitude = height / RenderParams::default().sinc_cutoff;
            assert!((amplitude * d - 1.0).abs() < 0.01, "amplitude {amplitude} at {d} m");
        }
    }

    #[test]
    fn a_single_wall_gives_one_reflection_scaled_by_its_coefficient() {
        let mic = [0.05, 0.02, 0.0];
        let source = [0.3, -1.4, 0.1];
        let audio = render_room_audio(&scene(only(Face::NegZ, 0.7), vec![mic], source))
            .expect("valid scene");
        let [direct, floor] = audio.image_sources.as_slice() else {
            panic!("expected direct + floor, got {:?}", audio.image_sources);
        };
        assert_eq!(floor.surfaces, vec![Surface::Room(Face::NegZ)]);
        let image = [source[0], source[1], 2.0 * -1.2 - source[2]];
        assert!(dist(floor.position_m, image) < 1e-12);
        let (d0, d1) = (dist(mic, source), dist(mic, image));
        let h = &audio.channels[0];
        let (at0, a0) = interpolated_peak(h, (d0 / C * f64::from(FS)).round());
        let (at1, a1) = interpolated_peak(h, (d1 / C * f64::from(FS)).round());
        assert!((at1 - d1 / C * f64::from(FS)).abs() < 0.05 && (at0 - d0 / C * 48e3).abs() < 0.05);
        let ratio = (a1 / a0) / (0.7 * d0 / d1);
        assert!((ratio - 1.0).abs() < 0.01, "reflection/direct off by {ratio}");
        assert!((direct.amplitude - 1.0 / dist([0.0; 3], source)).abs() < 1e-12);
    }

    #[test]
    fn shoebox_images_match_a_brute_force_back_tracing_reference() {
        let beta = FaceReflections {
            neg_x: 0.9,
            pos_x: 0.8,
            neg_y: 0.7,
            pos_y: 0.6,
            neg_z: 0.5,
            pos_z: 0.95,
        };
        let mut sc = scene(beta, vec![[0.0; 3]], [0.4, -1.1, 0.3]);
        sc.length_s = 0.5;
        let audio = render_room_audio(&sc).expect("valid scene");
        assert_eq!(audio.image_sources.len(), 63);
        // Reference: every sequence of ≤ 3 walls, mirrored and back-traced to the centre.
        let w = validate(&sc).expect("valid");
        let mut reference = vec![(w.source, vec![], 1.0)];
        let mut frontier: Vec<Vec<usize>> = vec![vec![]];
        for _ in 0..3 {
            let mut next = Vec::new();
            for seq in &frontier {
                for p in 0..6 {
                    if seq.last() == Some(&p) {
                        continue;
                    }
                    let mut s = seq.clone();
                    s.push(p);
                    let plates: Vec<&Plate> = s.iter().map(|&i| &w.plates[i]).collect();
                    if let Some((image, _)) = trace(&w.source, &plates, &w.centre) {
                        let surfaces: Vec<Surface> = plates.iter().map(|p| p.surface).collect();
                        let weight: f64 = plates.iter().map(|p| p.beta).product();
                        reference.push((image, surfaces, weight));
                    }
                    next.push(s);
                }
            }
            frontier = next;
        }
        assert_eq!(reference.len(), 63);
        for (image, surfaces, weight) in &reference {
            let found = audio
                .image_sources
                .iter()
                .find(|i| (V3::from(i.position_m) - image).norm() < 1e-9)
                .unwrap_or_else(|| panic!("image {image:?} missing"));
            assert_eq!(&found.surfaces, surfaces);
            let d = image.norm();
            assert!((found.amplitude - weight / d).abs() < 1e-12);
            assert!((found.delay_s - d / C).abs() < 1e-12);
        }
    }

    fn table_scene(box_y: [f64; 2]) -> RoomAudioScene {
        let mut sc = scene(FaceReflections::uniform(0.0), vec![[0.0; 3]], [0.0, -1.0, 0.0]);
        sc.array.centre_m = [0.0, 1.0, 0.0];
        sc.room.reflection.neg_z = 0.9;
        sc.boxes = vec![BoxSpec {
            min_m: [-0.5, box_y[0], -1.2],
            max_m: [0.5, box_y[1], -0.5],
            reflection: 0.8,
            material: None,
            label: None,
        }];
        sc
    }

    fn has(audio: &RoomAudio, surfaces: &[Surface]) -> bool {
        audio.image_sources.iter().any(|i| i.surfaces == surfaces)
    }

    /// Energy of `h` within ±2 samples of a delay.
    fn energy_near(h: &[f64], delay_s: f64) -> f64 {
        let n = (delay_s * f64::from(FS)).round() as usize;
        h[n - 2..=n + 2].iter().map(|v| v * v).sum()
    }

    #[test]
    fn a_box_face_reflects_only_where_its_specular_point_lies_on_it() {
        let top = [Surface::Box { index: 0, face: Face::PosZ }];
        let floor = [Surface::Room(Face::NegZ)];
        let top_delay = 5f64.sqrt() / C; // image at z = −1.0, 2 m away horizontally
        // Under the specular point (0, 0, −0.5): the top reflects, and shadows the floor.
        let under = render_room_audio(&table_scene([-0.3, 0.3])).expect("valid");
        assert!(has(&under, &top) && !has(&under, &floor), "{:?}", under.image_sources);
        let reflected = under.image_sources.iter().find(|i| i.surfaces == top).map(|i| i.delay_s);
        assert!(reflected.is_some_and(|d| (d - top_delay).abs() < 1e-12));
        assert!(energy_near(&under.channels[0], top_delay) > 0.1 * 0.8f64.powi(2) / 5.0);
        // Moved so the specular point misses it: no top reflection, and no energy there.
        let aside = render_room_audio(&table_scene([0.2, 0.8])).expect("valid");
        assert!(!has(&aside, &top), "{:?}", aside.image_sources);
        assert!(energy_near(&aside.channels[0], top_delay) < 1e-6);
        // That box still shadows the floor path (it crosses the box near the microphone);
        // one further away does not.
        assert!(!has(&aside, &floor));
        let far = render_room_audio(&table_scene([1.5, 2.0])).expect("valid");
        assert!(has(&far, &floor) && !has(&far, &top));
    }

    #[test]
    fn boxes_block_the_direct_sound_and_give_second_order_paths() {
        let mut sc = table_scene([-0.2, 0.2]);
        sc.boxes[0].max_m[2] = 0.3;
        let blocked = render_room_audio(&sc).expect("valid");
        assert!(blocked.image_sources.iter().all(|i| i.order > 0));
        assert!(energy_near(&blocked.channels[0], 2.0 / C) < 1e-8);

        // A cabinet face at x = 1 (y ∈ [−1, 1]) with the −x wall at x = −2 behind the array:
        // face then wall and wall then face both reach the microphone.
        let mut sc = table_scene([-0.3, 0.3]);
        sc.room.reflection = FaceReflections::uniform(0.9);
        sc.boxes = vec![BoxSpec {
            min_m: [1.0, -1.0, -1.2],
            max_m: [1.5, 1.0, 1.0],
            reflection: 0.8,
            material: None,
            label: None,
        }];
        sc.render.box_order = 2;
        let audio = render_room_audio(&sc).expect("valid");
        let face = Surface::Box { index: 0, face: Face::NegX };
        let wall = Surface::Room(Face::NegX);
        for (surfaces, image) in [
            (vec![face], [2.0, -1.0, 0.0]),
            (vec![face, wall], [-6.0, -1.0, 0.0]),
            (vec![wall, face], [6.0, -1.0, 0.0]),
        ] {
            let found = audio.image_sources.iter().find(|i| i.surfaces == surfaces);
            let Some(found) = found else { panic!("no path {surfaces:?}") };
            assert!(dist(found.position_m, image) < 1e-12, "{surfaces:?}: {found:?}");
            let d = dist(image, [0.0, 1.0, 0.0]);
            let beta = 0.8 * if surfaces.len() == 2 { 0.9 } else { 1.0 };
            assert!(
                (found.delay_s - d / C).abs() < 1e-12 && (found.amplitude - beta / d).abs() < 1e-12
            );
        }
        // The +x wall lies behind the cabinet: a path face then +x wall cannot exist, and the
        // cabinet shadows the +x wall's own first-order reflection.
        assert!(!has(&audio, &[face, Surface::Room(Face::PosX)]));
        assert!(!has(&audio, &[Surface::Room(Face::PosX)]));
        let without = render_room_audio(&RoomAudioScene { boxes: vec![], ..sc }).expect("valid");
        assert!(has(&without, &[Surface::Room(Face::PosX)]));
    }

    fn noisy_scene(seed: u64, snr_db: Option<f64>) -> RoomAudioScene {
        let mics = vec![[0.0; 3], [0.005, 0.0, 0.0], [0.08, 0.03, 0.0], [-1.0, 0.0, 0.0]];
        let mut sc = scene(FaceReflections::uniform(0.8), mics, [0.3, -1.4, 0.1]);
        sc.length_s = 0.3;
        sc.noise = NoiseParams { seed, snr_db, tail: Some(TailParams::default()) };
        sc
    }

    #[test]
    fn same_seed_same_samples_and_the_noise_has_the_set_snr() {
        let a = render_room_audio(&noisy_scene(7, Some(20.0))).expect("valid");
        let b = render_room_audio(&noisy_scene(7, Some(20.0))).expect("valid");
        let other = render_room_audio(&noisy_scene(8, Some(20.0))).expect("valid");
        assert_eq!(a, b);
        assert_ne!(a.channels, other.channels);
        let clean = render_room_audio(&noisy_scene(7, None)).expect("valid");
        let signal: f64 = clean.channels.iter().flatten().map(|v| v * v).sum();
        let noise: f64 = a
            .channels
            .iter()
            .flatten()
            .zip(clean.channels.iter().flatten())
            .map(|(x, y)| (x - y).powi(2))
            .sum();
        let snr = 10.0 * (signal / noise).log10();
        assert!((snr - 20.0).abs() < 1.0, "SNR {snr:.2} dB");
    }

    #[test]
    fn the_tail_has_the_set_drr_and_rt60_and_is_spatially_diffuse() {
        let mics = vec![[0.0; 3], [0.005, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let mut sc = scene(FaceReflections::uniform(0.0), mics, [0.3, -1.4, 0.1]);
        sc.length_s = 0.6;
        let tail = TailParams { rt60_s: 0.3, drr_db: 3.0, ..TailParams::default() };
        sc.noise = NoiseParams { seed: 3, snr_db: None, tail: Some(tail) };
        let audio = render_room_audio(&sc).expect("valid");
        let h = &audio.channels[0];
        let direct_n = (audio.image_sources[0].delay_s * f64::from(FS)).round() as usize;
        let onset_n = direct_n + (tail.onset_s * f64::from(FS)) as usize;
        let e = |r: std::ops::Range<usize>| h[r].iter().map(|v| v * v).sum::<f64>();
        let drr = 10.0 * (e(direct_n - 40..direct_n + 40) / e(onset_n - 20..h.len())).log10();
        assert!((drr - 3.0).abs() < 1.0, "DRR {drr:.2} dB");
        // Energy decay over 50 ms windows: 60 dB per RT60.
        let w = 2400;
        let levels: Vec<(f64, f64)> = (0..8)
            .map(|i| {
                let start = onset_n + 480 + i * w;
                ((start + w / 2) as f64 / f64::from(FS), 10.0 * e(start..start + w).log10())
            })
            .collect();
        let n = levels.len() as f64;
        let (mt, ml) = levels.iter().fold((0.0, 0.0), |(a, b), (t, l)| (a + t / n, b + l / n));
        let slope = levels.iter().map(|(t, l)| (t - mt) * (l - ml)).sum::<f64>()
            / levels.iter().map(|(t, _)| (t - mt).powi(2)).sum::<f64>();
        let rt60 = -60.0 / slope;
        assert!((rt60 - 0.3).abs() < 0.03, "RT60 {rt60:.3} s");
        // Correlation of the tails: near 1 − small for 5 mm, near 0 for 1 m (not independent
        // noise per channel, which would give 0 for both).
        let corr = |a: &[f64], b: &[f64]| {
            let r = onset_n + 480..h.len();
            let ab: f64 = r.clone().map(|i| a[i] * b[i]).sum();
            let aa: f64 = r.clone().map(|i| a[i] * a[i]).sum();
            let bb: f64 = r.map(|i| b[i] * b[i]).sum();
            ab / (aa * bb).sqrt()
        };
        let near = corr(&audio.channels[0], &audio.channels[1]);
        let far = corr(&audio.channels[0], &audio.channels[2]);
        assert!(near > 0.5 && far.abs() < 0.15, "near {near:.2}, far {far:.2}");
    }

    #[test]
    fn sweep_recording_deconvolves_back_to_the_rendered_responses() {
        let mut sc = scene(
            FaceReflections::uniform(0.8),
            vec![[0.0; 3], [0.08, 0.0, 0.0]],
            [0.3, -1.4, 0.1],
        );
        sc.boxes = vec![BoxSpec {
            min_m: [-1.0, 0.5, -1.2],
            max_m: [-0.3, 1.5, -0.6],
            reflection: 0.7,
            material: None,
            label: None,
        }];
        sc.length_s = 0.1;
        let audio = render_room_audio(&sc).expect("valid");
        let sweep = SweepParams { duration_s: 1.0, ..SweepParams::default() };
        let params = SweepRecordingParams { sweep, ..SweepRecordingParams::default() };
        let rec = render_sweep_recording(&audio.channels, FS, &params).expect("valid");
        assert_eq!(rec.recording[0].len(), rec.sweep.len() + audio.channels[0].len() - 1);
        let method = DeconvolutionMethod::Farina { start_hz: sweep.start_hz, end_hz: sweep.end_hz };
        let rir = deconvolve::deconvolve(
            &rec.recording,
            &rec.sweep,
            FS,
            &DeconvolveParams { method, output_len: None },
        )
        .expect("deconvolve");
        assert_eq!(rir.len(), audio.channels[0].len());
        for (est, truth) in rir.channels.iter().zip(&audio.channels) {
            // Every clear peak of the truth is a peak of the estimate on the same sample, and the
            // estimate has no clear peak the truth lacks.
            let (est_any, truth_any) = (peaks(est, 0.1), peaks(truth, 0.1));
            assert!(peaks(truth, 0.2).iter().all(|p| est_any.contains(p)));
            assert!(peaks(est, 0.2).iter().all(|p| truth_any.contains(p)));
            assert!(peaks(truth, 0.2).len() >= 5);
            let err = band_error(est, truth, 4.0 * sweep.start_hz, sweep.end_hz / 1.26);
            assert!(err < 0.03, "in-band error {err:.3}");
        }
    }

    fn peaks(h: &[f64], fraction: f64) -> Vec<usize> {
        let top = h.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        (1..h.len() - 1)
            .filter(|&i| {
                h[i].abs() >= fraction * top
                    && h[i].abs() > h[i - 1].abs()
                    && h[i].abs() >= h[i + 1].abs()
            })
            .collect()
    }

    fn band_error(estimate: &[f64], truth: &[f64], lo_hz: f64, hi_hz: f64) -> f64 {
        let n = (estimate.len().max(truth.len()) * 2).next_power_of_two();
        let fft = FftPlanner::new().plan_fft_forward(n);
        let spec = |x: &[f64]| {
            let mut b: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
            b.resize(n, Complex::new(0.0, 0.0));
            fft.process(&mut b);
            b
        };
        let (e, t) = (spec(estimate), spec(truth));
        let band = (0..n / 2)
            .filter(|&k| (lo_hz..=hi_hz).contains(&(k as f64 * f64::from(FS) / n as f64)));
        let (err, norm) =
            band.fold((0.0, 0.0), |(a, b), k| (a + (e[k] - t[k]).norm_sqr(), b + t[k].norm_sqr()));
        (err / norm).sqrt()
    }

    #[test]
    fn scene_json_is_strict_and_errors_name_the_field() {
        let json = r#"{
            "room": { "min_m": [-2, -2, -1.2], "max_m": [2, 3, 1.5],
                      "reflection": { "-x": 0.9, "+x": 0.9, "-y": 0.9, "+y": 0.9, "-z": 0.7, "+z": 0.9 } },
            "boxes": [ { "min_m": [-1, 1, -1.2], "max_m": [0, 2, -0.5], "reflection": 0.6 } ],
            "array": { "centre_m": [0, 0, 0], "rotation": { "ypr_deg": [90, 0, 0] },
                       "mics_m": [[0.085, 0, 0], [0, 0.085, 0]] },
            "source_m": [0.1, -1.2, 0.0],
            "length_s": 0.05,
            "noise": { "seed": 4, "snr_db": 30, "tail": { "rt60_s": 0.3 } },
            "render": { "max_order": 2 }
        }"#;
        let sc: RoomAudioScene = serde_json::from_str(json).expect("parses");
        let audio = render_room_audio(&sc).expect("renders");
        // Yaw 90° turns the array's +x onto the room's +y.
        assert!(dist(audio.mics_m[0], [0.0, 0.085, 0.0]) < 1e-12);
        assert_eq!(audio.channels[0].len(), 2400);
        let typo = json.replace("\"length_s\"", "\"lenght_s\"");
        assert!(serde_json::from_str::<RoomAudioScene>(&typo).is_err());

        let field = |sc: &RoomAudioScene| match render_room_audio(sc) {
            Err(RoomAudioError::Invalid { field, .. }) => field,
            other => panic!("expected a field error, got {other:?}"),
        };
        let mut bad = sc.clone();
        bad.source_m = [-0.5, 1.5, -1.0];
        assert_eq!(field(&bad), "/source_m");
        let mut bad = sc.clone();
        bad.array.mics_m[1] = [0.0, 5.0, 0.0];
        assert_eq!(field(&bad), "/array/mics_m/1");
        let mut bad = sc.clone();
        bad.room.reflection.pos_y = 1.2;
        assert_eq!(field(&bad), "/room/reflection/+y");
        let mut bad = sc.clone();
        bad.boxes[0].max_m[2] = 2.0;
        assert_eq!(field(&bad), "/boxes/0");
        let mut bad = sc;
        bad.render.sinc_taps = 7;
        assert_eq!(field(&bad), "/render/sinc_taps");
    }

    #[test]
    fn the_paper_rooms_render_with_their_direct_sound_first() {
        let mics = vec![[0.085, 0.0, 0.0], [-0.085, 0.0, 0.0], [0.0, 0.106, 0.0]];
        for room in PaperRoom::ALL {
            let mut sc = paper_scene(room, mics.clone());
            sc.length_s = 0.1;
            let audio = render_room_audio(&sc).unwrap_or_else(|e| panic!("{}: {e}", room.name()));
            let first = &audio.image_sources[0];
            assert_eq!(first.order, 0, "{}", room.name());
            let d = dist(sc.source_m, sc.array.centre_m);
            assert!((first.delay_s - d / 343.0).abs() < 1e-12);
            assert!(audio.image_sources.windows(2).all(|p| p[0].delay_s <= p[1].delay_s));
        }
        let ur2 = render_room_audio(&paper_scene(PaperRoom::Ur2, mics)).expect("valid");
        assert!(ur2.image_sources.iter().any(|i| matches!(i.surfaces[..], [Surface::Box { .. }])));
    }
}
