//! The vision half of the `room` kind (SPEC §3 room job with `vision`, §4 room result; the
//! layout paper §3.2–3.5): a vertical stereo pair of 360° images → the aligned room frame →
//! disparity → depth → segmentation → Manhattan planes → room box and object cuboids → labels
//! and materials → result JSON and `model.glb`.
//!
//! Stages and artifacts: `decode` (the `top` and `bottom` parts), `align` (`aligned_top.png`,
//! `aligned_bottom.png`, `cube_faces_top.png` with the classified lines), `stereo`
//! (`disparity.png`), `depth` (`depth_mm.png`, 16-bit millimetres; `points.ply`), `segment`
//! (`segmentation.png`), `planes`, `cuboids`, `labels`; the caller runs `export` (the
//! [`super::result`] and the [`super::model`] of the [`VisionModel`] this returns).
//!
//! Frame (SPEC §1): the room frame has its origin at the top camera, z up, +y the wall axis
//! nearest the top camera's forward direction; `frame.room_from_camera_rotation` is the top
//! camera's alignment. The pair is matched in the **rig frame** — the room frame tilted so that
//! its z is the baseline (the top camera's own z), where image columns are the epipolar lines
//! even when the rig stands a few degrees off vertical — and the ranges are then read along the
//! aligned top image's rays (nearest rig pixel); segmentation and planes work on the aligned
//! image. (Matching the room-aligned pair with the baseline taken along the room's z, as before,
//! put floor and ceiling 6–10 cm off with a rig tilted 2°.)
//!
//! Confidence of a plane, boundary or cuboid is the fraction of the pixels whose ray meets its
//! rectangle that have a valid disparity, relative to [`VisionParams::full_confidence_fraction`],
//! scaled down where those pixels have little contrast (a featureless, glass or mirror face
//! matches poorly, or only on the light's fall-off, and is reported with low confidence and
//! `flat`, never dropped); a room side taken from the point cloud because no plane bounds it is
//! scaled by [`VisionParams::fallback_confidence`], one vision sees through a nearer wall
//! ([`SeenThrough`]) by [`VisionParams::see_through_confidence`].

use std::io::Cursor;

use image::RgbImage;
use nalgebra::{Rotation3, Vector3};
use rayon::prelude::*;
use serde_json::Value;

use crate::core::fusion::sides::{FusedSide, VisionSide, either_confidence};
use crate::core::vision::align::{
    PairAlignment, PairParams, align_pair, aligned_image, cube_faces_image, rgb_to_f32,
};
use crate::core::vision::cuboids::{BlockWorld, Cuboid, CuboidParams, block_world};
use crate::core::vision::depth::{DepthMap, encode_disparity_png, encode_ply, range_map};
use crate::core::vision::equirect::{Equirect, Rays};
use crate::core::vision::labels::{self, FaceEvidence, LabelParams};
use crate::core::vision::planes::{Plane, PlaneParams, PlaneRole, StereoNoise, fit_planes};
use crate::core::vision::segment::{
    SegmentParams, Segmentation, points_from_range, segment, segmentation_image,
};
use crate::core::vision::stereo::{DisparityMap, PixelStatus, StereoParams, match_vertical};
use crate::jobs::pipeline::{JobContext, JobInputs, PipelineError};
use crate::kinds::room::manifest::VisionSpec;

/// Tunables of the vision half, one struct per stage.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionParams {
    pub pair: PairParams,
    pub stereo: StereoParams,
    pub segment: SegmentParams,
    pub planes: PlaneParams,
    pub cuboids: CuboidParams,
    pub labels: LabelParams,
    /// Side of a face of the `cube_faces_top.png` artifact, pixels (default 256).
    pub cube_face_px: usize,
    /// Every n-th pixel (both directions) goes into `points.ply` and the occupancy cloud
    /// (default 2).
    pub cloud_stride: usize,
    /// Every n-th pixel (both directions) is looked at for a face's valid-disparity fraction
    /// (default 2).
    pub evidence_stride: usize,
    /// A face with at least this valid-disparity fraction has confidence 1 (default 0.6).
    pub full_confidence_fraction: f64,
    /// Factor on the confidence of a room side bounded by no plane (default 0.5).
    pub fallback_confidence: f64,
    /// A range is a measurement only when its noise (the matcher's disparity noise,
    /// [`PlaneParams::disparity_sigma_px`], over its disparity) is at most this fraction of it
    /// (default 0.1, i.e. a disparity of at least 2.5 rows): farther ranges are dropped
    /// ([`PixelStatus::TooFar`]), so no plane,
    /// side or cuboid lies beyond what the pair resolves (the result's
    /// `vision.reliable_range_m`).
    pub max_relative_range_noise: f64,
    /// A room side's plane is *seen through* a nearer parallel plane (a window or a mirror in a
    /// wall) when that plane lies at least this much nearer, metres (default 0.3)...
    pub see_through_gap_m: f64,
    /// ...and at least this share of the far plane's rectangle, projected from the camera onto
    /// the nearer plane, falls inside the nearer plane's rectangle (default 0.5).
    pub see_through_overlap: f64,
    /// Factor on the confidence of a side seen through a nearer plane (default 0.25).
    pub see_through_confidence: f64,
    /// Rectangles are grown by this margin when finding a face's pixels, metres (default 0.02).
    pub evidence_margin_m: f64,
    /// Size of the sensor markers in the model, metres (default 0.08).
    pub marker_m: f64,
}

impl Default for VisionParams {
    fn default() -> Self {
        Self {
            pair: PairParams::default(),
            stereo: StereoParams::default(),
            segment: SegmentParams::default(),
            planes: PlaneParams::default(),
            cuboids: CuboidParams::default(),
            labels: LabelParams::default(),
            cube_face_px: 256,
            cloud_stride: 2,
            evidence_stride: 2,
            full_confidence_fraction: 0.6,
            fallback_confidence: 0.5,
            max_relative_range_noise: 0.1,
            see_through_gap_m: 0.3,
            see_through_overlap: 0.5,
            see_through_confidence: 0.25,
            evidence_margin_m: 0.02,
            marker_m: 0.08,
        }
    }
}

impl VisionParams {
    /// The least disparity (rows) that is a measurement ([`Self::max_relative_range_noise`]).
    pub fn min_disparity_rows(&self) -> f64 {
        self.planes.disparity_sigma_px / self.max_relative_range_noise.max(1e-6)
    }

    /// The farthest range measured reliably, metres, for a ray at right angles to the
    /// baseline (nearer along rays toward the poles: the disparity falls with sin θ).
    pub fn reliable_range_m(&self, baseline_m: f64, image_height: usize) -> f64 {
        let rad = self.min_disparity_rows() * std::f64::consts::PI / image_height.max(1) as f64;
        baseline_m / rad.max(1e-12)
    }
}

/// The stages of the vision half with their relative weights, for [`JobContext::plan`].
pub const STAGES: [(&str, f64); 9] = [
    ("decode", 0.5),
    ("align", 4.0),
    ("stereo", 6.0),
    ("depth", 1.0),
    ("segment", 3.0),
    ("planes", 1.0),
    ("cuboids", 1.0),
    ("labels", 0.5),
    ("export", 1.0),
];

/// What is known about a plane, room side or cuboid besides its geometry.
#[derive(Debug, Clone)]
pub(super) struct Face {
    pub(super) label: &'static str,
    pub(super) materials: Vec<&'static str>,
    pub(super) confidence: f64,
    /// The sensors that found it: `audio`, `vision`.
    pub(super) sources: Vec<&'static str>,
    /// Indices of the reflectors (result `reflectors`) that measured it.
    pub(super) reflectors: Vec<usize>,
}

impl Face {
    pub(super) fn has_audio(&self) -> bool {
        self.sources.contains(&"audio")
    }

    /// Adds sensors to `sources`, each once, `audio` first.
    pub(super) fn add_sources<'s>(&mut self, sources: impl IntoIterator<Item = &'s &'static str>) {
        add_new(&mut self.sources, sources.into_iter().copied());
        self.sources.sort_by_key(|s| *s != "audio");
    }

    /// Folds `other` (the same surface, measured again) into this face.
    pub(super) fn absorb(&mut self, other: Face) {
        self.add_sources(&other.sources);
        add_new(&mut self.materials, other.materials);
        self.reflectors.extend(other.reflectors);
        self.confidence = either_confidence(self.confidence, other.confidence);
    }
}

/// Appends the names `items` has that `list` lacks, in order.
pub(super) fn add_new(list: &mut Vec<&'static str>, items: impl IntoIterator<Item = &'static str>) {
    for item in items {
        if !list.contains(&item) {
            list.push(item);
        }
    }
}

/// What fusion did: the fused sides, how many vision planes and cuboids it dropped as phantom
/// geometry behind a boundary, and what became of each reflection point.
pub(super) struct Fusion {
    pub(super) sides: [FusedSide; 6],
    pub(super) dropped: usize,
    pub(super) points: Vec<Value>,
    /// Sound could not tell up from down ([`super::audio::AudioHalf::up_down_known`]), so it
    /// measured neither floor nor ceiling.
    pub(super) up_down_unknown: bool,
}

/// What the vision half found, ready for export.
pub struct VisionModel {
    pub(super) pair: PairAlignment,
    pub(super) world: BlockWorld,
    pub(super) plane_faces: Vec<Face>,
    pub(super) side_faces: Vec<Face>,
    pub(super) cuboid_faces: Vec<Face>,
    pub(super) bottom_camera_m: Vector3<f64>,
    /// How the pair's range noise grows with distance and toward the baseline.
    pub(super) noise: StereoNoise,
    pub(super) valid_fraction: f64,
    /// [`VisionParams::reliable_range_m`] of this pair.
    pub(super) reliable_range_m: f64,
    /// Range of the aligned top image (its rays are room-frame directions).
    pub(super) depth: DepthMap,
    /// Per pixel of `depth`: matched, but at a disparity below its noise (farther than
    /// `reliable_range_m`, so no range).
    pub(super) too_far: Vec<bool>,
    /// The segmentation of the aligned top image (fusion projects reflection points onto it).
    pub(super) segmentation: Segmentation,
    /// The occupancy cloud the cuboids were extruded through (room frame).
    pub(super) occupancy: Vec<Vector3<f64>>,
    /// Local contrast of the aligned top image ([`labels::texture_map`]).
    pub(super) texture: Vec<f32>,
    /// Per room side, when vision's boundary there is seen through a nearer wall.
    pub(super) seen_through: Vec<Option<SeenThrough>>,
    /// Set once [`VisionModel::fuse`] ran.
    pub(super) fusion: Option<Fusion>,
}

fn png(image: &RgbImage, stage: &str) -> Result<Vec<u8>, PipelineError> {
    let mut out = Cursor::new(Vec::new());
    image
        .write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| PipelineError::failed(stage, format!("encoding PNG: {e}")))?;
    Ok(out.into_inner())
}

fn decode(inputs: &JobInputs, name: &str) -> Result<RgbImage, PipelineError> {
    let file = inputs
        .files_named(name)
        .next()
        .ok_or_else(|| PipelineError::failed("decode", format!("no {name} image was uploaded")))?;
    let image = image::load_from_memory(&file.data)
        .map_err(|e| PipelineError::failed("decode", format!("{name}: {e}")))?;
    Ok(image.to_rgb8())
}

/// Runs the vision stages `decode` … `labels` (the caller plans the stages and runs `export`).
///
/// # Errors
/// [`PipelineError::Failed`] naming the stage when the core cannot go on (too few lines to
/// align, no evidence for a room side), storage errors, cancellation.
pub fn run(
    vision: &VisionSpec,
    inputs: &JobInputs,
    ctx: &JobContext<'_>,
    params: &VisionParams,
) -> Result<VisionModel, PipelineError> {
    ctx.stage("decode")?;
    let top = decode(inputs, "top")?;
    let bottom = decode(inputs, "bottom")?;
    if top.dimensions() != bottom.dimensions() {
        return Err(PipelineError::failed("decode", "top and bottom differ in size"));
    }
    let image = Equirect::new(top.width() as usize, top.height() as usize);

    ctx.stage("align")?;
    let pair = align_pair(&top, &bottom, &params.pair)
        .map_err(|e| PipelineError::failed("align", e.to_string()))?;
    ctx.progress(0.7)?;
    let aligned_top = aligned_image(&top, &pair.top.room_from_camera);
    let room_from_bottom = pair.bottom.room_from_camera;
    let aligned_bottom = aligned_image(&bottom, &room_from_bottom);
    // The encoder runs on one core: the three pictures are encoded side by side.
    let ((top_png, bottom_png), cube_png) = rayon::join(
        || rayon::join(|| png(&aligned_top, "align"), || png(&aligned_bottom, "align")),
        || png(&cube_faces_image(&top, &pair.top, params.cube_face_px), "align"),
    );
    ctx.artifact("aligned_top.png", "image/png", top_png?)?;
    ctx.artifact("aligned_bottom.png", "image/png", bottom_png?)?;
    ctx.artifact("cube_faces_top.png", "image/png", cube_png?)?;
    let (original_top, original_bottom) = (top, bottom);

    ctx.stage("stereo")?;
    // Matched in the rig frame: the room frame tilted so that its z is the baseline (the top
    // camera's z), where image columns are the epipolar lines even when the rig stands a few
    // degrees off vertical; then resampled onto the aligned top image's rays.
    let baseline_in_room = pair.top.room_from_camera * Vector3::z();
    let room_from_rig = Rotation3::rotation_between(&Vector3::z(), &baseline_in_room)
        .unwrap_or_else(Rotation3::identity);
    let rig_from_room = room_from_rig.inverse();
    // Untilted, the rig frame is the room frame and the aligned pair is matched as it is.
    let tilted = (room_from_rig.angle() > 1e-9).then(|| {
        let camera = |room_from_camera: &Rotation3<f64>| rig_from_room * room_from_camera;
        let rig_top = aligned_image(&original_top, &camera(&pair.top.room_from_camera));
        (rig_top, aligned_image(&original_bottom, &camera(&room_from_bottom)))
    });
    drop((original_top, original_bottom));
    let (rig_top, rig_bottom) = match &tilted {
        Some((top, bottom)) => (top, bottom),
        None => (&aligned_top, &aligned_bottom),
    };
    let mut rig_disparity = match_vertical(rig_top, rig_bottom, vision.baseline_m, &params.stereo)
        .map_err(|e| PipelineError::failed("stereo", e.to_string()))?;
    rig_disparity.drop_below(params.min_disparity_rows() as f32);
    drop(tilted);
    // Ranges come from the rig rows; then both maps are read along the aligned rays.
    let rig_range = range_map(&rig_disparity, vision.baseline_m);
    let lookup = rig_lookup(image, &rig_from_room);
    let disparity = in_room(rig_disparity, lookup.as_deref());
    let disparity_png = encode_disparity_png(&disparity)
        .map_err(|e| PipelineError::failed("stereo", e.to_string()))?;
    ctx.artifact("disparity.png", "image/png", disparity_png)?;

    ctx.stage("depth")?;
    let depth = DepthMap {
        width: rig_range.width,
        height: rig_range.height,
        range_m: resample(&rig_range.range_m, lookup.as_deref()),
    };
    let (mm, (cloud, texture)) = rayon::join(
        || depth.encode_range_png_mm(),
        || {
            rayon::join(
                || depth.point_cloud(&aligned_top, params.cloud_stride),
                || labels::texture_map(&aligned_top),
            )
        },
    );
    let mm = mm.map_err(|e| PipelineError::failed("depth", e.to_string()))?;
    ctx.artifact("depth_mm.png", "image/png", mm)?;
    let cloud = cloud.map_err(|e| PipelineError::failed("depth", e.to_string()))?;
    ctx.artifact("points.ply", "application/x-ply", encode_ply(&cloud))?;

    ctx.stage("segment")?;
    let segmentation = segment(image, &rgb_to_f32(&aligned_top), &depth.range_m, &params.segment)
        .map_err(|e| PipelineError::failed("segment", e.to_string()))?;
    let seg_png = png(&segmentation_image(&segmentation), "segment")?;
    ctx.artifact("segmentation.png", "image/png", seg_png)?;

    ctx.stage("planes")?;
    let points = points_from_range(image, &depth.range_m);
    let noise = StereoNoise {
        baseline_m: vision.baseline_m,
        baseline_dir: baseline_in_room,
        rad_per_px: std::f64::consts::PI / image.height as f64,
    };
    let planes = fit_planes(&segmentation, &points, &noise, &params.planes);

    ctx.stage("cuboids")?;
    let occupancy: Vec<Vector3<f64>> = cloud
        .iter()
        .map(|p| Vector3::new(p.p_in_top_m[0], p.p_in_top_m[1], p.p_in_top_m[2]).cast::<f64>())
        .collect();
    let world = block_world(&planes, &occupancy, &params.cuboids)
        .map_err(|e| PipelineError::failed("cuboids", e.to_string()))?;

    ctx.stage("labels")?;
    let bottom_camera_m = pair.top.room_from_camera * Vector3::new(0.0, 0.0, -vision.baseline_m);
    let mut model = VisionModel {
        pair,
        world,
        plane_faces: Vec::new(),
        side_faces: Vec::new(),
        cuboid_faces: Vec::new(),
        bottom_camera_m,
        noise,
        valid_fraction: disparity.valid_fraction(),
        reliable_range_m: params.reliable_range_m(vision.baseline_m, image.height),
        too_far: disparity.status.iter().map(|s| *s == PixelStatus::TooFar).collect(),
        depth,
        segmentation,
        occupancy,
        texture,
        seen_through: Vec::new(),
        fusion: None,
    };
    model.label(params);
    Ok(model)
}

/// For each pixel of the aligned top image, the rig-frame pixel its ray falls on (nearest);
/// `None` when the two frames are the same.
fn rig_lookup(image: Equirect, rig_from_room: &Rotation3<f64>) -> Option<Vec<usize>> {
    if rig_from_room.angle() <= 1e-9 {
        return None;
    }
    let (w, rays) = (image.width, Rays::new(image));
    Some(
        (0..w * image.height)
            .into_par_iter()
            .map(|i| image.nearest_index(&(rig_from_room * rays.ray(i % w, i / w))).unwrap_or(i))
            .collect(),
    )
}

/// `values` read through `lookup` (unchanged without one).
fn resample<T: Copy>(values: &[T], lookup: Option<&[usize]>) -> Vec<T> {
    match lookup {
        Some(lookup) => lookup.iter().map(|&j| values[j]).collect(),
        None => values.to_vec(),
    }
}

/// A rig-frame disparity map read along the aligned top image's rays (its rows then no longer
/// give ranges by themselves: ranges are taken from the rig frame first).
fn in_room(rig: DisparityMap, lookup: Option<&[usize]>) -> DisparityMap {
    if lookup.is_none() {
        return rig;
    }
    DisparityMap {
        disparity_rows: resample(&rig.disparity_rows, lookup),
        status: resample(&rig.status, lookup),
        confidence: resample(&rig.confidence, lookup),
        score: resample(&rig.score, lookup),
        ..rig
    }
}

/// Orders each cuboid's corners per axis and clips it to the room box; cuboids left empty are
/// dropped and ids renumbered. (An extrusion from a plane beyond a room side can come out
/// inverted.)
pub(super) fn normalise_cuboids(world: &mut BlockWorld) {
    let (room_min, room_max) = (world.room.min_m, world.room.max_m);
    for c in world.cuboids.iter_mut() {
        let (lo, hi) = (c.min_m.inf(&c.max_m), c.min_m.sup(&c.max_m));
        c.min_m = lo.sup(&room_min);
        c.max_m = hi.inf(&room_max);
    }
    world.cuboids.retain(|c| (0..3).all(|a| c.max_m[a] > c.min_m[a]));
    for (id, c) in world.cuboids.iter_mut().enumerate() {
        c.id = id;
    }
}

/// Which pixels of the aligned top image see a rectangle, and how many of them have a range.
pub(super) struct Evidence<'a> {
    pub(super) image: Equirect,
    /// The rays of `image`'s pixels.
    pub(super) rays: Rays,
    pub(super) depth: &'a DepthMap,
    /// [`labels::texture_map`] of the aligned top image.
    pub(super) texture: &'a [f32],
    pub(super) params: &'a VisionParams,
}

impl Evidence<'_> {
    /// The valid-disparity fraction and median contrast of the pixels (outside the cropped
    /// poles) whose ray meets the rectangle `p[axis] = offset` within `min_m … max_m` on the
    /// other axes; zeros when none do.
    pub(super) fn measure(
        &self,
        axis: usize,
        offset: f64,
        min_m: &Vector3<f64>,
        max_m: &Vector3<f64>,
    ) -> FaceEvidence {
        let crop = self.params.stereo.pole_crop_deg.to_radians();
        let margin = self.params.evidence_margin_m;
        let stride = self.params.evidence_stride.max(1);
        let rows: Vec<usize> = (0..self.image.height)
            .step_by(stride)
            .filter(|&v| {
                let polar = self.image.polar(v as f64);
                polar >= crop && polar <= std::f64::consts::PI - crop
            })
            .collect();
        // Per pixel that sees the rectangle: whether it has a range, and its contrast.
        let seen_by_row = |v: usize| {
            (0..self.image.width).step_by(stride).filter_map(move |u| {
                let d = self.rays.ray(u, v);
                if d[axis].abs() < 1e-9 {
                    return None;
                }
                let t = offset / d[axis];
                if t <= 0.0 {
                    return None;
                }
                let p = d * t;
                let inside = (0..3)
                    .filter(|&a| a != axis)
                    .all(|a| p[a] >= min_m[a] - margin && p[a] <= max_m[a] + margin);
                let i = v * self.image.width + u;
                inside.then(|| {
                    (self.depth.range_m[i].is_finite(), self.texture.get(i).copied().unwrap_or(0.0))
                })
            })
        };
        let seen_pixels: Vec<(bool, f32)> =
            rows.into_par_iter().flat_map_iter(seen_by_row).collect();
        let valid = seen_pixels.iter().filter(|(ranged, _)| *ranged).count();
        let mut contrast: Vec<f32> = seen_pixels.into_iter().map(|(_, c)| c).collect();
        let seen = contrast.len();
        if seen == 0 {
            return FaceEvidence::default();
        }
        // The median: the face's edges and whatever stands in front of part of it do not count.
        let middle = contrast.len() / 2;
        let (_, median, _) = contrast.select_nth_unstable_by(middle, f32::total_cmp);
        FaceEvidence { valid_fraction: valid as f64 / seen as f64, texture: f64::from(*median) }
    }

    pub(super) fn plane(&self, p: &Plane) -> FaceEvidence {
        self.measure(p.axis.index(), p.offset_m, &p.bounds_min_m, &p.bounds_max_m)
    }

    /// The cuboid's best-seen face (of the six, the one with the most valid disparities).
    pub(super) fn cuboid(&self, c: &Cuboid) -> FaceEvidence {
        (0..6)
            .map(|k| {
                let a = k / 2;
                let offset = if k % 2 == 0 { c.min_m[a] } else { c.max_m[a] };
                self.measure(a, offset, &c.min_m, &c.max_m)
            })
            .fold(FaceEvidence::default(), |best, e| {
                if e.valid_fraction > best.valid_fraction { e } else { best }
            })
    }
}

/// A room side whose bounding plane vision sees through a nearer parallel plane — a window or a
/// mirror in a wall, the layout paper's failure modes: the side keeps the far plane (what vision
/// measured) with a low confidence and the material the geometry suggests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct SeenThrough {
    /// The nearer plane's offset (the wall with the hole).
    pub(super) through_m: f64,
    /// The far plane's offset (vision's side).
    pub(super) seen_m: f64,
    /// A mirror when the far plane lies where the opposite side's mirror image in the nearer
    /// plane would (`2 · through − opposite`, within 10 cm or 3 %), else glass.
    pub(super) mirror: bool,
}

impl SeenThrough {
    /// The far plane at `seen_m` seen through a surface at `through_m`, the opposite side at
    /// `opposite_m`: a mirror when the far plane is the opposite side's image in the surface.
    pub(super) fn new(through_m: f64, seen_m: f64, opposite_m: f64) -> Self {
        let image = 2.0 * through_m - opposite_m;
        let tolerance = 0.1f64.max(0.03 * image.abs());
        SeenThrough { through_m, seen_m, mirror: (seen_m - image).abs() <= tolerance }
    }

    pub(super) fn materials(&self) -> Vec<&'static str> {
        if self.mirror { vec!["glossy", "shiny"] } else { vec!["glass"] }
    }
}

/// Whether side `k`'s bounding plane is seen through a nearer surface ([`SeenThrough`]): a
/// nearer plane of the same side whose rectangle covers the far one as the camera sees it, or,
/// for a wall, an opening the floor and ceiling end at (both of their planes stop more than the
/// gap short of it: a glass wall from floor to ceiling). Of these the nearest is the surface seen
/// through: behind a mirror the camera sees a whole virtual room, whose own planes (a cabinet's
/// image) cover the far one too, while the floor ends at the mirror itself.
fn seen_through(world: &BlockWorld, k: usize, params: &VisionParams) -> Option<SeenThrough> {
    let side = world.room.sides.get(k)?;
    let far = side.plane.and_then(|id| world.planes.iter().find(|p| p.id == id))?;
    let (b, c) = far.in_plane_axes();
    let opposite = world.room.sides.get(k ^ 1)?.offset_m;
    let nearer = world
        .planes
        .iter()
        .filter(|q| q.axis == far.axis && q.side() == far.side())
        .filter(|q| q.offset_m.abs() <= far.offset_m.abs() - params.see_through_gap_m)
        .filter(|q| q.area_m2() >= params.cuboids.min_boundary_area_m2)
        .filter(|q| {
            // The far rectangle as the camera sees it on the nearer plane.
            let s = q.offset_m / far.offset_m;
            let span = |i: usize| {
                let (lo, hi) = (far.bounds_min_m[i] * s, far.bounds_max_m[i] * s);
                (lo.min(hi), lo.max(hi))
            };
            let ((b0, b1), (c0, c1)) = (span(b), span(c));
            let inside = |lo: f64, hi: f64, i: usize| {
                (hi.min(q.bounds_max_m[i]) - lo.max(q.bounds_min_m[i])).max(0.0)
            };
            let area = (b1 - b0) * (c1 - c0);
            area > 0.0 && inside(b0, b1, b) * inside(c0, c1, c) >= params.see_through_overlap * area
        })
        .map(|q| q.offset_m);
    // Floor and ceiling end short of this wall.
    let reach =
        side.reach_m.filter(|reach| far.side() * (far.offset_m - reach) > params.see_through_gap_m);
    nearer
        .chain(reach)
        .min_by(|a, b| a.abs().total_cmp(&b.abs()))
        .map(|through_m| SeenThrough::new(through_m, far.offset_m, opposite))
}

/// A face vision measured: its confidence is the share of its pixels matched (relative to
/// [`VisionParams::full_confidence_fraction`]) times `factor`, scaled down where it has little
/// contrast.
pub(super) fn vision_face(
    evidence: FaceEvidence,
    label: &'static str,
    factor: f64,
    params: &VisionParams,
) -> Face {
    let matched = (evidence.valid_fraction / params.full_confidence_fraction).min(1.0);
    let confidence = factor * matched * evidence.contrast_factor(&params.labels);
    Face {
        label,
        materials: labels::materials_from_evidence(&evidence, &params.labels),
        confidence: confidence.clamp(0.0, 1.0),
        sources: vec!["vision"],
        reflectors: Vec::new(),
    }
}

pub(super) fn plane_label(p: &Plane) -> &'static str {
    labels::label_plane(p.axis, p.side(), p.role == PlaneRole::Boundary)
}

pub(super) const AXES: [&str; 3] = ["x", "y", "z"];

pub(super) fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl VisionModel {
    /// The room-frame position seen at pixel `(u, v)` of the uploaded (unaligned) top image
    /// (SPEC §3 `array_pixel`, `source_pixel`): its ray turned into the room frame, at the median
    /// range around where that ray falls in the aligned image.
    ///
    /// # Errors
    /// The pixel is outside the image or no range is known around it.
    pub fn pixel_in_room(&self, u: f64, v: f64) -> Result<Vector3<f64>, String> {
        let image = Equirect::new(self.depth.width, self.depth.height);
        let inside = u.is_finite() && v.is_finite() && u >= -0.5 && v >= -0.5;
        if !inside || u > image.width as f64 - 0.5 || v > image.height as f64 - 0.5 {
            return Err("outside the image".into());
        }
        let d_in_room = self.pair.top.room_from_camera * image.ray(u, v);
        let (au, av) = image.pixel(&d_in_room).ok_or("a degenerate ray")?;
        let au = au.rem_euclid(image.width as f64);
        let av = av.clamp(0.0, image.height as f64 - 1.0);
        // Aligned-image rays are room directions from the top camera at the origin.
        self.depth.pixel_position(au, av, 2).map_err(|e| e.to_string())
    }

    /// What vision says about each side (room frame, [`crate::core::geometry::Side::ALL`]
    /// order).
    pub fn vision_sides(&self) -> [VisionSide; 6] {
        std::array::from_fn(|k| {
            let side = &self.world.room.sides[k];
            VisionSide {
                offset_m: side.offset_m,
                confidence: self.side_faces[k].confidence,
                bounded: side.plane.is_some(),
            }
        })
    }

    pub(super) fn evidence<'a>(&'a self, params: &'a VisionParams) -> Evidence<'a> {
        let image = Equirect::new(self.depth.width, self.depth.height);
        Evidence {
            image,
            rays: Rays::new(image),
            depth: &self.depth,
            texture: &self.texture,
            params,
        }
    }

    /// Labels, materials and confidences of every plane, room side and cuboid from the vision
    /// evidence.
    fn label(&mut self, params: &VisionParams) {
        normalise_cuboids(&mut self.world);
        let evidence = self.evidence(params);
        let plane_faces = self
            .world
            .planes
            .iter()
            .map(|p| vision_face(evidence.plane(p), plane_label(p), 1.0, params))
            .collect();
        let room = &self.world.room;
        let seen_through: Vec<Option<SeenThrough>> =
            (0..room.sides.len()).map(|k| seen_through(&self.world, k, params)).collect();
        let side_faces = room
            .sides
            .iter()
            .zip(&seen_through)
            .map(|(s, through)| {
                let seen = evidence.measure(s.axis.index(), s.offset_m, &room.min_m, &room.max_m);
                let mut factor = if s.plane.is_some() { 1.0 } else { params.fallback_confidence };
                if through.is_some() {
                    factor *= params.see_through_confidence;
                }
                let label = labels::label_plane(s.axis, s.offset_m.signum(), true);
                let mut face = vision_face(seen, label, factor, params);
                if let Some(t) = through {
                    face.materials.extend(t.materials());
                }
                face
            })
            .collect();
        self.plane_faces = plane_faces;
        self.side_faces = side_faces;
        self.seen_through = seen_through;
        self.cuboid_faces = self.cuboid_faces(params);
    }

    /// Per cuboid: its label from its extent, materials from the best-seen face's evidence,
    /// the sources of the planes it was extruded from, and the larger of that face's confidence
    /// and its planes'.
    pub(super) fn cuboid_faces(&self, params: &VisionParams) -> Vec<Face> {
        let evidence = self.evidence(params);
        let room = &self.world.room;
        self.world
            .cuboids
            .iter()
            .map(|c| {
                let label = labels::label_cuboid(
                    &c.min_m,
                    &c.max_m,
                    &room.min_m,
                    &room.max_m,
                    &params.labels,
                );
                let mut face = vision_face(evidence.cuboid(c), label, 1.0, params);
                face.sources.clear();
                for f in c.planes.iter().filter_map(|&id| self.plane_faces.get(id)) {
                    face.confidence = face.confidence.max(f.confidence);
                    face.reflectors.extend(&f.reflectors);
                    face.add_sources(&f.sources);
                }
                face
            })
            .collect()
    }

    /// The range the depth map has toward a room-frame point (the top camera is the origin):
    /// the median of the valid ranges within 2 pixels of where the point projects.
    pub fn range_toward(&self, p: &Vector3<f64>) -> Option<f64> {
        let image = Equirect::new(self.depth.width, self.depth.height);
        let (u, v) = image.pixel(p)?;
        let u = u.rem_euclid(image.width as f64);
        let v = v.clamp(0.0, image.height as f64 - 1.0);
        self.depth.pixel_position(u, v, 2).ok().map(|q| q.norm())
    }

    /// Where the depth map has no range toward a room-frame point but the pixels within 2 of
    /// where it projects matched at a disparity below its noise: what is seen there lies beyond
    /// the reliable range, returned as that lower bound.
    pub fn beyond_toward(&self, p: &Vector3<f64>) -> Option<f64> {
        let image = Equirect::new(self.depth.width, self.depth.height);
        let (u, v) = image.pixel(p)?;
        let (u, v) = (u.round() as i64, v.round().clamp(0.0, image.height as f64 - 1.0) as i64);
        let (w, h) = (image.width as i64, image.height as i64);
        let mut far = false;
        for vv in (v - 2).max(0)..=(v + 2).min(h - 1) {
            for uu in u - 2..=u + 2 {
                let i = (vv * w + uu.rem_euclid(w)) as usize;
                if self.depth.range_m[i].is_finite() {
                    return None;
                }
                far |= self.too_far.get(i).copied().unwrap_or(false);
            }
        }
        far.then_some(self.reliable_range_m)
    }

    /// Fraction of all pixels with a valid disparity.
    pub fn valid_fraction(&self) -> f64 {
        self.valid_fraction
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::vision::align::Axis;
    use crate::core::vision::planes::test_plane as plane;

    /// A 4 × 4 × 3 m room whose +y wall holds a mirror (vision sees the virtual −y wall at
    /// 2 · 2 − (−2) = 6 m through it) and whose +x wall is glass (the outdoors at 5 m; floor and
    /// ceiling end at 2 m).
    #[test]
    fn windows_and_mirrors_in_walls_are_reported_as_seen_through() {
        let (lo, hi) = ([-2.0, -2.0, -1.5], [2.0, 2.0, 1.5]);
        let planes = vec![
            plane(0, Axis::Z, -1.5, lo, hi),
            plane(1, Axis::Z, 1.5, lo, hi),
            plane(2, Axis::X, -2.0, lo, hi),
            plane(3, Axis::Y, -2.0, lo, hi),
            plane(4, Axis::Y, 2.0, lo, hi),
            // Through the mirror (x −1…1, z −0.5…1 on the wall): the virtual wall at 6 m.
            plane(5, Axis::Y, 6.0, [-3.0, 0.0, -1.5], [3.0, 0.0, 3.0]),
            plane(6, Axis::X, 5.0, [0.0, -4.0, -3.0], [0.0, 4.0, 3.0]),
        ];
        let world = block_world(&planes, &[], &CuboidParams::default()).expect("room");
        let params = VisionParams::default();
        let found: Vec<Option<SeenThrough>> =
            (0..6).map(|k| seen_through(&world, k, &params)).collect();
        let glass = found[1].expect("+x seen through");
        assert!(!glass.mirror && glass.through_m == 2.0 && glass.seen_m == 5.0, "{glass:?}");
        let mirror = found[3].expect("+y seen through");
        assert!(mirror.mirror && mirror.through_m == 2.0 && mirror.seen_m == 6.0, "{mirror:?}");
        for k in [0, 2, 4, 5] {
            assert_eq!(found[k], None, "side {k}");
        }
    }
}
