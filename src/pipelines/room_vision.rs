//! The vision half of the `room` kind (SPEC §3 room job with `vision`, §4 room result; the
//! layout paper §3.2–3.5): a vertical stereo pair of 360° images → the aligned room frame →
//! disparity → depth → segmentation → Manhattan planes → room box and object cuboids → labels
//! and materials → result JSON and `model.glb`.
//!
//! Stages and artifacts: `decode` (the `top` and `bottom` parts), `align` (`aligned_top.png`,
//! `aligned_bottom.png`, `cube_faces_top.png` with the classified lines), `stereo`
//! (`disparity.png`), `depth` (`depth_mm.png`, 16-bit millimetres; `points.ply`), `segment`
//! (`segmentation.png`), `planes`, `cuboids`, `labels`, `export`.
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
//!
//! `elements` (eq. 7): `[type, x_min, x_max, y_min, y_max, z_min, z_max, label, materials]`,
//! type 1 per plane (order of `planes`), then type 2 per cuboid; the label index table is
//! [`labels::LABELS`], the material bits [`labels::MATERIALS`].

use std::io::Cursor;

use image::RgbImage;
use nalgebra::{Rotation3, Vector3};
use serde_json::{Value, json};

use crate::core::export::glb::{Facing, GlbError, NodeId, Rgba, SceneBuilder, Shape};
use crate::core::vision::align::{
    PairAlignment, PairParams, align_pair, aligned_image, cube_faces_image, rgb_to_f32,
};
use crate::core::vision::cuboids::{BlockWorld, Cuboid, CuboidParams, SIDES, block_world, furnish};
use crate::core::vision::depth::{DepthMap, encode_disparity_png, encode_ply, range_map};
use crate::core::vision::equirect::Equirect;
use crate::core::vision::labels::{self, FaceEvidence, LabelParams};
use crate::core::vision::planes::{
    Plane, PlaneParams, PlaneRole, StereoNoise, absorb, fit_planes, merge_until_stable,
    plane_from_points, quantile,
};
use crate::core::vision::segment::{
    SegmentParams, Segmentation, points_from_range, segment, segmentation_image,
};
use crate::core::vision::stereo::{DisparityMap, StereoParams, match_vertical};
use crate::jobs::manifest::Truth;
use crate::jobs::manifest::room::VisionSpec;
use crate::jobs::pipeline::{JobContext, JobInputs, PipelineError};
use crate::pipelines::room_fusion::{
    AudioPoint, FusedSide, FusionParams, VisionSide, either_confidence,
};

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
    /// When the two images' own alignments differ by at most this angle, the bottom image is
    /// resampled with the top's rotation (radians, default 2°): the rig mounts its cameras
    /// parallel, and two independent estimates differ by their noise (a few tenths of a
    /// degree), which at a 0.2 m baseline biases the range by several per cent. Beyond it, the
    /// bottom's own alignment is used.
    pub shared_rotation_max_rad: f64,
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
            see_through_gap_m: 0.3,
            see_through_overlap: 0.5,
            see_through_confidence: 0.25,
            evidence_margin_m: 0.02,
            marker_m: 0.08,
            shared_rotation_max_rad: 2f64.to_radians(),
        }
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
struct Face {
    label: &'static str,
    materials: Vec<&'static str>,
    confidence: f64,
    /// The sensors that found it: `audio`, `vision`.
    sources: Vec<&'static str>,
    /// Indices of the reflectors (result `reflectors`) that measured it.
    reflectors: Vec<usize>,
}

impl Face {
    fn has_audio(&self) -> bool {
        self.sources.contains(&"audio")
    }

    /// Adds sensors to `sources`, each once, `audio` first.
    fn add_sources<'s>(&mut self, sources: impl IntoIterator<Item = &'s &'static str>) {
        add_new(&mut self.sources, sources.into_iter().copied());
        self.sources.sort_by_key(|s| *s != "audio");
    }

    /// Folds `other` (the same surface, measured again) into this face.
    fn absorb(&mut self, other: Face) {
        self.add_sources(&other.sources);
        add_new(&mut self.materials, other.materials);
        self.reflectors.extend(other.reflectors);
        self.confidence = either_confidence(self.confidence, other.confidence);
    }
}

/// Appends the names `items` has that `list` lacks, in order.
fn add_new(list: &mut Vec<&'static str>, items: impl IntoIterator<Item = &'static str>) {
    for item in items {
        if !list.contains(&item) {
            list.push(item);
        }
    }
}

/// What fusion did: the fused sides, how many vision planes and cuboids it dropped as phantom
/// geometry behind a boundary, and what became of each reflection point.
struct Fusion {
    sides: [FusedSide; 6],
    dropped: usize,
    points: Vec<Value>,
}

/// What the vision half found, ready for export.
pub struct VisionModel {
    pair: PairAlignment,
    world: BlockWorld,
    plane_faces: Vec<Face>,
    side_faces: Vec<Face>,
    cuboid_faces: Vec<Face>,
    bottom_camera_m: Vector3<f64>,
    /// How the pair's range noise grows with distance and toward the baseline.
    noise: StereoNoise,
    valid_fraction: f64,
    /// Range of the aligned top image (its rays are room-frame directions).
    depth: DepthMap,
    /// The segmentation of the aligned top image (fusion projects reflection points onto it).
    segmentation: Segmentation,
    /// The occupancy cloud the cuboids were extruded through (room frame).
    occupancy: Vec<Vector3<f64>>,
    /// Local contrast of the aligned top image ([`labels::texture_map`]).
    texture: Vec<f32>,
    /// Whether the bottom image was resampled with the top's rotation.
    shared_rotation: bool,
    /// Per room side, when vision's boundary there is seen through a nearer wall.
    seen_through: Vec<Option<SeenThrough>>,
    /// Set once [`VisionModel::fuse`] ran.
    fusion: Option<Fusion>,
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
    let shared = pair.top_from_bottom.angle() <= params.shared_rotation_max_rad;
    let room_from_bottom =
        if shared { pair.top.room_from_camera } else { pair.bottom.room_from_camera };
    let aligned_bottom = aligned_image(&bottom, &room_from_bottom);
    ctx.artifact("aligned_top.png", "image/png", png(&aligned_top, "align")?)?;
    ctx.artifact("aligned_bottom.png", "image/png", png(&aligned_bottom, "align")?)?;
    let cube = cube_faces_image(&top, &pair.top, params.cube_face_px);
    ctx.artifact("cube_faces_top.png", "image/png", png(&cube, "align")?)?;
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
    let rig_disparity = match_vertical(rig_top, rig_bottom, vision.baseline_m, &params.stereo)
        .map_err(|e| PipelineError::failed("stereo", e.to_string()))?;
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
    let mm =
        depth.encode_range_png_mm().map_err(|e| PipelineError::failed("depth", e.to_string()))?;
    ctx.artifact("depth_mm.png", "image/png", mm)?;
    let cloud = depth
        .point_cloud(&aligned_top, params.cloud_stride)
        .map_err(|e| PipelineError::failed("depth", e.to_string()))?;
    ctx.artifact("points.ply", "application/x-ply", encode_ply(&cloud))?;

    let texture = labels::texture_map(&aligned_top);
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
        depth,
        segmentation,
        occupancy,
        texture,
        shared_rotation: shared,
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
    let w = image.width;
    Some(
        (0..w * image.height)
            .map(|i| {
                let d = rig_from_room * image.ray((i % w) as f64, (i / w) as f64);
                image.nearest_index(&d).unwrap_or(i)
            })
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
fn normalise_cuboids(world: &mut BlockWorld) {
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
struct Evidence<'a> {
    image: Equirect,
    depth: &'a DepthMap,
    /// [`labels::texture_map`] of the aligned top image.
    texture: &'a [f32],
    params: &'a VisionParams,
}

impl Evidence<'_> {
    /// The valid-disparity fraction and median contrast of the pixels (outside the cropped
    /// poles) whose ray meets the rectangle `p[axis] = offset` within `min_m … max_m` on the
    /// other axes; zeros when none do.
    fn measure(
        &self,
        axis: usize,
        offset: f64,
        min_m: &Vector3<f64>,
        max_m: &Vector3<f64>,
    ) -> FaceEvidence {
        let crop = self.params.stereo.pole_crop_deg.to_radians();
        let margin = self.params.evidence_margin_m;
        let stride = self.params.evidence_stride.max(1);
        let mut valid = 0usize;
        // One contrast value per pixel that sees the rectangle.
        let mut contrast: Vec<f32> = Vec::new();
        for v in (0..self.image.height).step_by(stride) {
            let polar = self.image.polar(v as f64);
            if polar < crop || polar > std::f64::consts::PI - crop {
                continue;
            }
            for u in (0..self.image.width).step_by(stride) {
                let d = self.image.ray(u as f64, v as f64);
                if d[axis].abs() < 1e-9 {
                    continue;
                }
                let t = offset / d[axis];
                if t <= 0.0 {
                    continue;
                }
                let p = d * t;
                let inside = (0..3)
                    .filter(|&a| a != axis)
                    .all(|a| p[a] >= min_m[a] - margin && p[a] <= max_m[a] + margin);
                if inside {
                    let i = v * self.image.width + u;
                    valid += usize::from(self.depth.range_m[i].is_finite());
                    contrast.push(self.texture.get(i).copied().unwrap_or(0.0));
                }
            }
        }
        let seen = contrast.len();
        if seen == 0 {
            return FaceEvidence::default();
        }
        // The median: the face's edges and whatever stands in front of part of it do not count.
        let middle = contrast.len() / 2;
        let (_, median, _) = contrast.select_nth_unstable_by(middle, f32::total_cmp);
        FaceEvidence { valid_fraction: valid as f64 / seen as f64, texture: f64::from(*median) }
    }

    fn plane(&self, p: &Plane) -> FaceEvidence {
        self.measure(p.axis.index(), p.offset_m, &p.bounds_min_m, &p.bounds_max_m)
    }

    /// The cuboid's best-seen face (of the six, the one with the most valid disparities).
    fn cuboid(&self, c: &Cuboid) -> FaceEvidence {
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
struct SeenThrough {
    /// The nearer plane's offset (the wall with the hole).
    through_m: f64,
    /// The far plane's offset (vision's side).
    seen_m: f64,
    /// A mirror when the far plane lies where the opposite side's mirror image in the nearer
    /// plane would (`2 · through − opposite`, within 10 cm or 3 %), else glass.
    mirror: bool,
}

impl SeenThrough {
    fn materials(&self) -> Vec<&'static str> {
        if self.mirror { vec!["glossy", "shiny"] } else { vec!["glass"] }
    }
}

/// Whether side `k`'s bounding plane is seen through a nearer plane ([`SeenThrough`]), else, for
/// a wall, through an opening the floor and ceiling end at: both of their planes stop more than
/// the gap short of it (a glass wall from floor to ceiling).
fn seen_through(world: &BlockWorld, k: usize, params: &VisionParams) -> Option<SeenThrough> {
    let side = world.room.sides.get(k)?;
    let far = side.plane.and_then(|id| world.planes.iter().find(|p| p.id == id))?;
    let (b, c) = far.in_plane_axes();
    let opposite = world.room.sides.get(k ^ 1)?.offset_m;
    let classify = |through_m: f64| {
        let image = 2.0 * through_m - opposite;
        let tolerance = 0.1f64.max(0.03 * image.abs());
        let mirror = (far.offset_m - image).abs() <= tolerance;
        SeenThrough { through_m, seen_m: far.offset_m, mirror }
    };
    let nearer = world
        .planes
        .iter()
        .filter(|q| q.axis == far.axis && q.side() == far.side())
        .filter(|q| q.offset_m.abs() <= far.offset_m.abs() - params.see_through_gap_m)
        .filter(|q| q.area_m2() >= params.cuboids.min_boundary_area_m2)
        .find(|q| {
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
        .map(|q| classify(q.offset_m));
    if nearer.is_some() {
        return nearer;
    }
    // Floor and ceiling end short of this wall.
    side.reach_m
        .filter(|reach| far.side() * (far.offset_m - reach) > params.see_through_gap_m)
        .map(classify)
}

/// A face vision measured: its confidence is the share of its pixels matched (relative to
/// [`VisionParams::full_confidence_fraction`]) times `factor`, scaled down where it has little
/// contrast.
fn vision_face(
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

fn plane_label(p: &Plane) -> &'static str {
    labels::label_plane(p.axis, p.side(), p.role == PlaneRole::Boundary)
}

const AXES: [&str; 3] = ["x", "y", "z"];

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn rows(r: &Rotation3<f64>) -> [[f64; 3]; 3] {
    let m = r.matrix();
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

fn element(kind: u32, min_m: &Vector3<f64>, max_m: &Vector3<f64>, face: &Face) -> Value {
    json!([
        kind,
        min_m.x,
        max_m.x,
        min_m.y,
        max_m.y,
        min_m.z,
        max_m.z,
        labels::label_index(face.label),
        labels::material_mask(&face.materials)
    ])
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

    fn evidence<'a>(&'a self, params: &'a VisionParams) -> Evidence<'a> {
        Evidence {
            image: Equirect::new(self.depth.width, self.depth.height),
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
    fn cuboid_faces(&self, params: &VisionParams) -> Vec<Face> {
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

    /// Fuses sound into the model (module [`super::room_fusion`]): the fused sides become the
    /// room (offsets, confidences, sources, the materials the disagreement found); each
    /// reflection point becomes a plane over its segment or a patch, merged with vision's
    /// planes; planes lying wholly outside the fused room by more than `margin_m` — what a
    /// mirror or a glass wall showed behind it — are dropped and the rest clipped to it; the
    /// boundaries and object cuboids are built again from the merged planes.
    pub fn fuse(
        &mut self,
        fused: [FusedSide; 6],
        points: &[AudioPoint],
        fusion: &FusionParams,
        margin_m: f64,
        params: &VisionParams,
    ) {
        let room = &mut self.world.room;
        for (k, f) in fused.iter().enumerate() {
            room.sides[k].offset_m = f.offset_m;
            let a = room.sides[k].axis.index();
            if k % 2 == 0 { room.min_m[a] = f.offset_m } else { room.max_m[a] = f.offset_m }
        }
        // What the image shows where the fused sides are (vision's own side may have been
        // something else: a featureless wall's side is some nearer plane).
        let seen: Vec<FaceEvidence> = {
            let (evidence, room) = (self.evidence(params), &self.world.room);
            room.sides
                .iter()
                .map(|s| evidence.measure(s.axis.index(), s.offset_m, &room.min_m, &room.max_m))
                .collect()
        };
        for (k, f) in fused.iter().enumerate() {
            let face = &mut self.side_faces[k];
            face.confidence = f.confidence;
            face.sources = f.sources.clone();
            let through = self.seen_through.get(k).copied().flatten();
            face.materials = labels::materials_from_evidence(&seen[k], &params.labels);
            let found = through.iter().flat_map(SeenThrough::materials);
            add_new(&mut face.materials, found.chain(f.materials.iter().copied()));
        }
        let room = &self.world.room;
        let (room_min, room_max) = (room.min_m, room.max_m);
        let (lo, hi) = (room_min.add_scalar(-margin_m), room_max.add_scalar(margin_m));
        let outside = |min_m: &Vector3<f64>, max_m: &Vector3<f64>| {
            (0..3).any(|a| max_m[a] < lo[a] || min_m[a] > hi[a])
        };
        // Vision's cuboids are built again below; those the fused room leaves nothing of
        // were phantoms (a slab between vision's boundary and the fused one counts too).
        let phantom_cuboids = self
            .world
            .cuboids
            .iter()
            .filter(|c| {
                let (min_m, max_m) = (c.min_m.sup(&room_min), c.max_m.inf(&room_max));
                outside(&c.min_m, &c.max_m) || (max_m - min_m).min() < margin_m
            })
            .count();

        let mut report = Vec::with_capacity(points.len());
        let mut items: Vec<(Plane, Face)> =
            self.world.planes.drain(..).zip(self.plane_faces.drain(..)).collect();
        for point in points {
            let (plane, mut record) = self.audio_plane(point, fusion, params);
            record["reflector"] = json!(point.reflector);
            report.push(record);
            if let Some(plane) = plane {
                items.push(plane);
            }
        }
        let same_surface = |a: &(Plane, Face), b: &(Plane, Face)| {
            let (pa, pb) = (&a.0, &b.0);
            let (u, v) = pa.in_plane_axes();
            (a.1.has_audio() || b.1.has_audio())
                && pa.axis == pb.axis
                && pa.side() == pb.side()
                && (pa.offset_m - pb.offset_m).abs()
                    <= fusion.tolerance(pa.offset_m.abs().max(pb.offset_m.abs()))
                && [u, v].iter().all(|&k| {
                    let gap = (pa.bounds_min_m[k] - pb.bounds_max_m[k])
                        .max(pb.bounds_min_m[k] - pa.bounds_max_m[k]);
                    gap <= params.planes.merge_gap_m
                })
        };
        merge_until_stable(&mut items, same_surface, |into, other| {
            // Sound's offset where one of the two is sound's (it ranges to millimetres).
            let heard = match (into.1.has_audio(), other.1.has_audio()) {
                (true, false) => Some(into.0.offset_m),
                (false, true) => Some(other.0.offset_m),
                _ => None,
            };
            absorb(&mut into.0, other.0);
            if let Some(offset) = heard {
                let a = into.0.axis.index();
                into.0.offset_m = offset;
                (into.0.bounds_min_m[a], into.0.bounds_max_m[a]) = (offset, offset);
            }
            into.1.absorb(other.1);
        });
        let before = items.len();
        items.retain(|(p, _)| !outside(&p.bounds_min_m, &p.bounds_max_m));
        let dropped = before - items.len() + phantom_cuboids;
        for (id, (p, _)) in items.iter_mut().enumerate() {
            // A plane keeps its own offset; its rectangle is clipped to the fused room.
            p.id = id;
            let a = p.axis.index();
            let at = (p.bounds_min_m[a], p.bounds_max_m[a]);
            p.bounds_min_m = p.bounds_min_m.sup(&room_min);
            p.bounds_max_m = p.bounds_max_m.inf(&room_max);
            (p.bounds_min_m[a], p.bounds_max_m[a]) = at;
        }
        let (mut planes, mut faces): (Vec<Plane>, Vec<Face>) = items.into_iter().unzip();
        let world = &mut self.world;
        world.cuboids = furnish(&mut planes, &mut world.room, &self.occupancy, &params.cuboids);
        for side in world.room.sides.iter_mut() {
            side.plane = side.planes.first().copied();
        }
        for (p, f) in planes.iter().zip(faces.iter_mut()) {
            f.label = plane_label(p);
        }
        for (record, point) in report.iter_mut().zip(points) {
            let plane = faces.iter().position(|f| f.reflectors.contains(&point.reflector));
            record["plane"] = json!(plane);
        }
        world.planes = planes;
        self.plane_faces = faces;
        normalise_cuboids(&mut self.world);
        self.cuboid_faces = self.cuboid_faces(params);
        self.fusion = Some(Fusion { sides: fused, dropped, points: report });
    }

    /// The plane sound's reflection point stands for (audio-visual paper §3.5): the point is
    /// projected onto the segmentation; when the segment's points fit a plane within the
    /// generous angle of the reflector's axis, the plane at the point's offset over the
    /// segment's pixels (their rays cut by the plane), else a square patch at the point. `None`
    /// for a reflector far from every axis or a plane through the camera. The record says
    /// which.
    fn audio_plane(
        &self,
        point: &AudioPoint,
        fusion: &FusionParams,
        params: &VisionParams,
    ) -> (Option<(Plane, Face)>, Value) {
        let n = point.normal;
        let p = point.point_m;
        let mut record = json!({"point_m": vec3(&p), "segment": null, "extent": null});
        let a = (0..3).max_by(|&i, &j| n[i].abs().total_cmp(&n[j].abs())).unwrap_or(0);
        let tilt = (n[a].abs() / n.norm().max(1e-12)).clamp(0.0, 1.0).acos();
        let Some(axis) = crate::core::vision::align::Axis::from_index(a) else {
            return (None, record);
        };
        if tilt > fusion.segment_max_axis_angle_rad || p[a].abs() < 1e-3 || !tilt.is_finite() {
            record["extent"] = json!("none");
            return (None, record);
        }
        let offset = p[a];
        let image = Equirect::new(self.depth.width, self.depth.height);
        let w = image.width;
        let segment = image.nearest_index(&p).map(|i| self.segmentation.labels[i]);
        let pixels: Vec<usize> = match segment {
            Some(label) => (0..self.segmentation.labels.len())
                .filter(|&i| self.segmentation.labels[i] == label)
                .collect(),
            None => Vec::new(),
        };
        let seen: Vec<Vector3<f64>> =
            pixels.iter().filter_map(|&i| self.depth.point_in_top(i % w, i / w)).collect();
        let generous = PlaneParams {
            max_axis_angle_rad: fusion.segment_max_axis_angle_rad,
            ..params.planes.clone()
        };
        let aligned =
            plane_from_points(&seen, &self.noise, &generous).is_some_and(|q| q.axis == axis);
        record["segment"] = json!(segment);
        // The segment's pixels' rays cut by sound's plane, on the camera's side of the plane.
        let mut cut: [Vec<f64>; 3] = Default::default();
        if aligned {
            for &i in pixels.iter().step_by(params.evidence_stride.max(1)) {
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
                min_m[k] = quantile(&mut cut[k], params.planes.bounds_quantile);
                max_m[k] = quantile(&mut cut[k], 1.0 - params.planes.bounds_quantile);
            }
            "segment"
        } else {
            let half = 0.5 * fusion.patch_m;
            for k in (0..3).filter(|&k| k != a) {
                (min_m[k], max_m[k]) = (p[k] - half, p[k] + half);
            }
            "patch"
        };
        (min_m[a], max_m[a]) = (offset, offset);
        record["extent"] = json!(extent);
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
        let evidence = self.evidence(params);
        let face = Face {
            label: plane_label(&plane),
            materials: labels::materials_from_evidence(&evidence.plane(&plane), &params.labels),
            confidence: point.confidence,
            sources: vec!["audio"],
            reflectors: vec![point.reflector],
        };
        (Some((plane, face)), record)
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

    /// The sides vision sees through a nearer wall: side, the wall's and the far plane's
    /// offsets, `glass` or `mirror`.
    fn seen_through_json(&self) -> Vec<Value> {
        SIDES
            .iter()
            .zip(&self.seen_through)
            .filter_map(|(side, t)| {
                let t = t.as_ref()?;
                let kind = if t.mirror { "mirror" } else { "glass" };
                Some(json!({"side": side, "through_m": t.through_m, "seen_m": t.seen_m,
                            "kind": kind}))
            })
            .collect()
    }

    /// Fraction of all pixels with a valid disparity.
    pub fn valid_fraction(&self) -> f64 {
        self.valid_fraction
    }

    /// The result JSON of SPEC §4 (without `timings_ms`, which the job context adds).
    pub fn result_json(&self, truth: Option<&Truth>) -> Value {
        let world = &self.world;
        let room = &world.room;
        let mut boundaries = serde_json::Map::new();
        for (side, face) in room.sides.iter().zip(&self.side_faces) {
            boundaries.insert(
                side.name.to_owned(),
                json!({"offset_m": side.offset_m, "sources": face.sources, "materials": face.materials,
                       "confidence": face.confidence}),
            );
        }
        let planes: Vec<Value> = world
            .planes
            .iter()
            .zip(&self.plane_faces)
            .map(|(p, face)| {
                let a = p.axis.index();
                let boundary = (p.role == PlaneRole::Boundary)
                    .then(|| SIDES[2 * a + usize::from(p.side() > 0.0)]);
                json!({
                    "id": p.id,
                    "axis": AXES[a],
                    "offset_m": p.normal[a] * p.offset_m,
                    "normal": vec3(&p.normal),
                    "bounds_min_m": vec3(&p.bounds_min_m),
                    "bounds_max_m": vec3(&p.bounds_max_m),
                    "role": if p.role == PlaneRole::Boundary { "boundary" } else { "object" },
                    "boundary": boundary,
                    "reflector": face.reflectors.first(),
                    "reflectors": face.reflectors,
                    "label": face.label,
                    "materials": face.materials,
                    "sources": face.sources,
                    "confidence": face.confidence,
                    "inliers": p.inliers,
                    "rms_m": p.rms_m,
                })
            })
            .collect();
        let cuboids: Vec<Value> = world
            .cuboids
            .iter()
            .zip(&self.cuboid_faces)
            .map(|(c, face)| {
                json!({"id": c.id, "min_m": vec3(&c.min_m), "max_m": vec3(&c.max_m),
                       "label": face.label, "materials": face.materials, "sources": face.sources,
                       "confidence": face.confidence, "planes": c.planes})
            })
            .collect();
        let mut elements: Vec<Value> = world
            .planes
            .iter()
            .zip(&self.plane_faces)
            .map(|(p, f)| element(1, &p.bounds_min_m, &p.bounds_max_m, f))
            .collect();
        elements.extend(
            world
                .cuboids
                .iter()
                .zip(&self.cuboid_faces)
                .map(|(c, f)| element(2, &c.min_m, &c.max_m, f)),
        );
        json!({
            "frame": {"origin": "top_camera", "room_from_camera_rotation": rows(&self.pair.top.room_from_camera)},
            "room": {"min_m": vec3(&room.min_m), "max_m": vec3(&room.max_m),
                     "size_m": vec3(&(room.max_m - room.min_m)), "boundaries": boundaries},
            "planes": planes,
            "cuboids": cuboids,
            "reflectors": [],
            "elements": elements,
            "sensors": {"array_centre_m": null, "source_m": null, "top_camera_m": [0.0, 0.0, 0.0],
                        "bottom_camera_m": vec3(&self.bottom_camera_m)},
            "vision": {"valid_disparity_fraction": self.valid_fraction,
                       "quarter_turns": self.pair.quarter_turns,
                       "pair_rotation_deg": self.pair.top_from_bottom.angle().to_degrees(),
                       "shared_rotation": self.shared_rotation,
                       "align_inliers": [self.pair.top.inliers(), self.pair.bottom.inliers()],
                       "align_rms_deg": [self.pair.top.rms_rad.to_degrees(), self.pair.bottom.rms_rad.to_degrees()],
                       "seen_through": self.seen_through_json()},
            "fusion": self.fusion.as_ref().map(fusion_json),
            "evaluation": truth.and_then(|t| self.evaluate(t)),
        })
    }

    /// Errors against the truth: per boundary, room size, per truth box its best cuboid.
    /// `None` without a truth room.
    fn evaluate(&self, truth: &Truth) -> Option<Value> {
        let t = truth.room.as_ref()?;
        let room = &self.world.room;
        let mut boundaries = serde_json::Map::new();
        let mut worst: Option<f64> = None;
        for side in &room.sides {
            let a = side.axis.index();
            let truth_m = if side.name.starts_with('-') { t.min_m[a] } else { t.max_m[a] };
            let error = (side.offset_m - truth_m).abs();
            worst = Some(worst.map_or(error, |w| w.max(error)));
            boundaries.insert(
                side.name.to_owned(),
                json!({"truth_m": truth_m, "estimate_m": side.offset_m, "error_m": error,
                       "distance_m": truth_m.abs(), "relative_error": error / truth_m.abs().max(1e-9)}),
            );
        }
        let size_error: Vec<f64> = (0..3)
            .map(|a| ((room.max_m[a] - room.min_m[a]) - (t.max_m[a] - t.min_m[a])).abs())
            .collect();
        let size_relative: Vec<f64> =
            (0..3).map(|a| size_error[a] / (t.max_m[a] - t.min_m[a]).abs().max(1e-9)).collect();
        // Per truth box its best-overlapping cuboid: (index, IoU, worst face error).
        let matches: Vec<Option<(usize, f64, f64)>> = truth
            .boxes
            .iter()
            .map(|b| {
                let (tmin, tmax) = (Vector3::from(b.min_m), Vector3::from(b.max_m));
                self.world
                    .cuboids
                    .iter()
                    .enumerate()
                    .map(|(k, c)| {
                        (k, iou(&c.min_m, &c.max_m, &tmin, &tmax), face_error(c, &tmin, &tmax))
                    })
                    .filter(|(_, iou, _)| *iou > 0.0)
                    .max_by(|a, b| a.1.total_cmp(&b.1))
            })
            .collect();
        let cuboids: Vec<Value> = truth
            .boxes
            .iter()
            .zip(&matches)
            .map(|(b, best)| {
                let best = best.map(|(k, iou, error)| (self.world.cuboids[k].id, iou, error));
                json!({"truth_min_m": b.min_m, "truth_max_m": b.max_m, "label": b.label,
                       "material": b.material, "cuboid": best.map(|b| b.0),
                       "iou": best.map_or(0.0, |b| b.1), "max_face_error_m": best.map(|b| b.2)})
            })
            .collect();
        let table = self.fusion.as_ref().map(|f| {
            let mut rows = sources_table(&f.sides, t);
            rows.extend(self.object_rows(truth, t, &matches));
            rows
        });
        let found = match &self.fusion {
            Some(f) => f.sides.iter().filter(|f| !f.sources.is_empty()).count(),
            None => room.sides.iter().filter(|s| s.plane.is_some()).count(),
        };
        Some(json!({
            "boundaries": boundaries,
            "table": table,
            "found": found,
            "max_error_m": worst,
            "size_error_m": size_error,
            "size_relative_error": size_relative,
            "cuboids": cuboids,
        }))
    }

    /// Table 3 rows of the truth boxes: every face not on a room boundary, against the face of
    /// the box's best cuboid (overlapping it by at least [`TABLE_MIN_IOU`]), with that cuboid's
    /// sources. A box thinner than 5 cm against a wall (a mirror or a picture on it) is part of
    /// the wall and gets no rows.
    fn object_rows(
        &self,
        truth: &Truth,
        room: &crate::jobs::manifest::TruthBox,
        matches: &[Option<(usize, f64, f64)>],
    ) -> Vec<Value> {
        let on_boundary_m = 0.05;
        let mut rows = Vec::new();
        for (i, (b, best)) in truth.boxes.iter().zip(matches).enumerate() {
            let on_wall = (0..3).any(|a| {
                let near = |wall: f64| {
                    (b.min_m[a] - wall).abs() < on_boundary_m
                        && (b.max_m[a] - wall).abs() < on_boundary_m
                };
                near(room.min_m[a]) || near(room.max_m[a])
            });
            if on_wall {
                continue;
            }
            let name = b.label.as_deref().unwrap_or("box");
            let cuboid = best
                .filter(|(_, iou, _)| *iou >= TABLE_MIN_IOU)
                .map(|(k, _, _)| (&self.world.cuboids[k], &self.cuboid_faces[k]));
            for (a, axis) in AXES.iter().enumerate() {
                for (sign, truth_m, wall_m) in
                    [("-", b.min_m[a], room.min_m[a]), ("+", b.max_m[a], room.max_m[a])]
                {
                    if (truth_m - wall_m).abs() < on_boundary_m {
                        continue;
                    }
                    let estimate =
                        cuboid.map(|(c, _)| if sign == "-" { c.min_m[a] } else { c.max_m[a] });
                    let source = cuboid.map_or("none", |(_, f)| source_code(&f.sources));
                    rows.push(json!({"object": format!("{name} {i} {sign}{axis}"), "axis": axis, "row": "object",
                                     "source": source, "truth_m": truth_m, "estimate_m": estimate,
                                     "error_m": estimate.map(|e| (e - truth_m).abs())}));
                }
            }
        }
        rows
    }

    /// The glTF scene: `boundary:±x…` (inward), `plane:k`, `cuboid:k` (outward) and the two
    /// camera markers, each with its JSON fields in `extras`. The caller may add nodes.
    ///
    /// # Errors
    /// A message from the glTF writer (degenerate geometry).
    pub fn scene(&self, result: &Value, params: &VisionParams) -> Result<SceneBuilder, String> {
        let err = |e: GlbError| e.to_string();
        let mut scene = SceneBuilder::new();
        let room = &self.world.room;
        for (k, side) in room.sides.iter().enumerate() {
            let axis = side.axis.index();
            let mut corners = quad(axis, side.offset_m, &room.min_m, &room.max_m);
            // Corners run counter-clockwise about +axis; a + side faces the room from −axis.
            if k % 2 == 1 {
                corners.reverse();
            }
            let extras = result["room"]["boundaries"][side.name].clone();
            scene
                .add(
                    NodeId::ROOT,
                    &format!("boundary:{}", side.name),
                    Shape::Quad { corners_m: corners, double_sided: false },
                    Rgba::from_srgb_hex(label_colour(self.side_faces[k].label)),
                    extras,
                )
                .map_err(err)?;
        }
        for (k, p) in self.world.planes.iter().enumerate() {
            let corners = quad(p.axis.index(), p.offset_m, &p.bounds_min_m, &p.bounds_max_m);
            let extras = result["planes"][k].clone();
            scene
                .add(
                    NodeId::ROOT,
                    &format!("plane:{}", p.id),
                    Shape::Quad { corners_m: corners, double_sided: true },
                    Rgba::from_srgb_hex(label_colour(self.plane_faces[k].label)),
                    extras,
                )
                .map_err(err)?;
        }
        for (k, c) in self.world.cuboids.iter().enumerate() {
            let min_m = vec3(&c.min_m);
            let mut max_m = vec3(&c.max_m);
            for a in 0..3 {
                max_m[a] = max_m[a].max(min_m[a] + 1e-3);
            }
            scene
                .add(
                    NodeId::ROOT,
                    &format!("cuboid:{}", c.id),
                    Shape::Box { min_m, max_m, facing: Facing::Outward },
                    Rgba::from_srgb_hex(label_colour(self.cuboid_faces[k].label)),
                    result["cuboids"][k].clone(),
                )
                .map_err(err)?;
        }
        for (name, at) in
            [("sensor:top_camera", [0.0; 3]), ("sensor:bottom_camera", vec3(&self.bottom_camera_m))]
        {
            scene
                .add(
                    NodeId::ROOT,
                    name,
                    Shape::Marker { centre_m: at, size_m: params.marker_m },
                    Rgba::from_srgb_hex(0x3A_7B_D5),
                    json!({"position_m": at}),
                )
                .map_err(err)?;
        }
        Ok(scene)
    }
}

/// The result's `fusion` block: per side how audio and vision related.
fn fusion_json(fusion: &Fusion) -> Value {
    let sides: serde_json::Map<String, Value> = fusion
        .sides
        .iter()
        .map(|f| {
            (
                f.side.as_str().to_owned(),
                json!({"outcome": f.outcome, "audio_m": f.audio_m, "vision_m": f.vision_m,
                       "fused_m": f.offset_m, "sources": f.sources, "materials": f.materials}),
            )
        })
        .collect();
    json!({"sides": sides, "dropped_behind_boundaries": fusion.dropped,
           "reflection_points": fusion.points})
}

/// The evaluation laid out like Table 3 of the audio-visual paper: per boundary what sound
/// (`A`) and vision (`V`) measured and the fused value (its source the sensors behind it), the
/// truth, the estimate and the error.
fn sources_table(fused: &[FusedSide; 6], t: &crate::jobs::manifest::TruthBox) -> Vec<Value> {
    let name = |f: &FusedSide| match f.side.as_str() {
        "-z" => "floor".to_owned(),
        "+z" => "ceiling".to_owned(),
        s => format!("wall {s}"),
    };
    let mut rows = Vec::new();
    for f in fused {
        let a = f.side.axis();
        let truth_m = if f.side.sign() < 0.0 { t.min_m[a] } else { t.max_m[a] };
        let fused_by = source_code(&f.sources);
        let estimates = [
            ("audio", "A", f.audio_m),
            ("vision", "V", f.vision_m),
            ("fused", fused_by, Some(f.offset_m)),
        ];
        for (row, source, estimate) in estimates {
            if let Some(e) = estimate {
                rows.push(json!({"object": name(f), "axis": AXES[a], "row": row, "source": source,
                                 "truth_m": truth_m, "estimate_m": e, "error_m": (e - truth_m).abs()}));
            }
        }
    }
    rows
}

/// Least overlap of a cuboid with a truth box for the evaluation table to compare their faces.
const TABLE_MIN_IOU: f64 = 0.1;

/// The paper's source column: `A`, `V`, `A+V`, or `none`.
fn source_code(sources: &[&str]) -> &'static str {
    match (sources.contains(&"audio"), sources.contains(&"vision")) {
        (true, true) => "A+V",
        (true, false) => "A",
        (false, true) => "V",
        (false, false) => "none",
    }
}

/// The rectangle `p[axis] = offset` over `min_m … max_m`, corners counter-clockwise about +axis.
fn quad(axis: usize, offset: f64, min_m: &Vector3<f64>, max_m: &Vector3<f64>) -> [[f64; 3]; 4] {
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    let corner = |ub: f64, uc: f64| {
        let mut q = [0.0; 3];
        q[axis] = offset;
        q[b] = ub;
        q[c] = uc;
        q
    };
    // Keep the quad non-degenerate for a rectangle that collapsed to a line.
    let (b_hi, c_hi) = (max_m[b].max(min_m[b] + 1e-3), max_m[c].max(min_m[c] + 1e-3));
    [corner(min_m[b], min_m[c]), corner(b_hi, min_m[c]), corner(b_hi, c_hi), corner(min_m[b], c_hi)]
}

/// A colour per label.
fn label_colour(label: &str) -> u32 {
    match label {
        "floor" => 0x9C_7A_54,
        "ceiling" => 0xE8_E8_E0,
        "wall" => 0xB8_C4_D6,
        "table" => 0xD0_8C_3C,
        "cabinet" => 0x8E_5A_A8,
        "shelf" => 0x5A_A8_6E,
        "sofa" => 0xC0_48_48,
        _ => 0xE0_A4_58,
    }
}

fn iou(amin: &Vector3<f64>, amax: &Vector3<f64>, bmin: &Vector3<f64>, bmax: &Vector3<f64>) -> f64 {
    let vol = |lo: &Vector3<f64>, hi: &Vector3<f64>| {
        let d = hi - lo;
        d.x.max(0.0) * d.y.max(0.0) * d.z.max(0.0)
    };
    let inter = vol(&amin.sup(bmin), &amax.inf(bmax));
    let union = vol(amin, amax) + vol(bmin, bmax) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

fn face_error(
    c: &crate::core::vision::cuboids::Cuboid,
    tmin: &Vector3<f64>,
    tmax: &Vector3<f64>,
) -> f64 {
    (c.min_m - tmin).abs().max().max((c.max_m - tmax).abs().max())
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

/// The pieces of the vision `evaluation` block against cases worked out by hand (the API tests
/// judge accuracy from the truth themselves; these judge the evaluator).
#[cfg(test)]
mod evaluation_tests {
    use super::*;
    use crate::core::geometry::Side;
    use crate::jobs::manifest::TruthBox;
    use crate::pipelines::room_fusion::Outcome;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn overlap_of_boxes_worked_by_hand() {
        // Two unit cubes half a metre apart along x: 0.5 m³ shared of 1.5 m³.
        let iou_half =
            iou(&v(0.0, 0.0, 0.0), &v(1.0, 1.0, 1.0), &v(0.5, 0.0, 0.0), &v(1.5, 1.0, 1.0));
        assert!((iou_half - 1.0 / 3.0).abs() < 1e-12, "{iou_half}");
        // A table 1 × 0.5 × 0.8 m and a cuboid 2 cm taller holding it: 0.8 / 0.82.
        let (tmin, tmax) = (v(0.0, 0.0, -1.5), v(1.0, 0.5, -0.7));
        let taller = Cuboid { id: 3, min_m: tmin, max_m: v(1.0, 0.5, -0.68), planes: Vec::new() };
        let got = iou(&taller.min_m, &taller.max_m, &tmin, &tmax);
        assert!((got - 0.8 / 0.82).abs() < 1e-12, "{got}");
        assert!((face_error(&taller, &tmin, &tmax) - 0.02).abs() < 1e-12);
        // Touching faces share no volume; a flat cuboid has none.
        assert_eq!(
            iou(&v(0.0, 0.0, 0.0), &v(1.0, 1.0, 1.0), &v(1.0, 0.0, 0.0), &v(2.0, 1.0, 1.0)),
            0.0
        );
        assert_eq!(
            iou(&v(0.0, 0.0, 0.0), &v(0.0, 0.0, 0.0), &v(0.0, 0.0, 0.0), &v(0.0, 0.0, 0.0)),
            0.0
        );
        // The worst face counts, on any axis and either end: 4 cm short at −y.
        let short = Cuboid { id: 0, min_m: v(0.0, 0.04, -1.5), max_m: tmax, planes: Vec::new() };
        assert!((face_error(&short, &tmin, &tmax) - 0.04).abs() < 1e-12);
    }

    #[test]
    fn table_3_rows_worked_by_hand() {
        let truth = TruthBox {
            min_m: [-2.0, -1.5, -1.2],
            max_m: [3.0, 2.5, 1.8],
            label: None,
            material: None,
        };
        let fused = Side::ALL.map(|side| {
            let t =
                if side.sign() < 0.0 { truth.min_m[side.axis()] } else { truth.max_m[side.axis()] };
            FusedSide {
                side,
                offset_m: t,
                confidence: 1.0,
                sources: vec!["audio", "vision"],
                materials: Vec::new(),
                outcome: Outcome::Agree,
                audio_m: Some(t),
                vision_m: Some(t),
            }
        });
        let mut fused = fused;
        // +x: sound 2 cm short, vision 3 cm long, fused at sound's; the floor from vision alone.
        fused[Side::PosX as usize].audio_m = Some(2.98);
        fused[Side::PosX as usize].vision_m = Some(3.03);
        fused[Side::PosX as usize].offset_m = 2.98;
        let floor = &mut fused[Side::NegZ as usize];
        (floor.audio_m, floor.sources, floor.offset_m) = (None, vec!["vision"], -1.25);
        floor.vision_m = Some(-1.25);
        let rows = sources_table(&fused, &truth);
        assert_eq!(rows.len(), 6 * 3 - 1, "three rows a side, the floor has no audio row");
        let row = |object: &str, kind: &str| {
            rows.iter()
                .find(|r| r["object"] == object && r["row"] == kind)
                .cloned()
                .unwrap_or_default()
        };
        let error =
            |object: &str, kind: &str| row(object, kind)["error_m"].as_f64().expect("error");
        assert!((error("wall +x", "audio") - 0.02).abs() < 1e-12);
        assert!((error("wall +x", "vision") - 0.03).abs() < 1e-12);
        assert!((error("wall +x", "fused") - 0.02).abs() < 1e-12);
        assert_eq!(row("wall +x", "fused")["source"], "A+V");
        assert_eq!(row("wall +x", "audio")["source"], "A");
        assert!((error("floor", "fused") - 0.05).abs() < 1e-12);
        assert_eq!(row("floor", "fused")["source"], "V");
        assert_eq!(row("floor", "audio"), Value::Null);
        assert_eq!(row("ceiling", "fused")["truth_m"], 1.8);
        assert_eq!(error("wall -y", "fused"), 0.0);
        assert_eq!(source_code(&[]), "none");
    }
}
