//! The room model (SPEC §4 glTF naming): `boundary:±x…` quads facing into the room, `plane:k`,
//! `cuboid:k`, the sensors (`sensor:top_camera`, `sensor:bottom_camera`, `sensor:array`,
//! `sensor:source`) and `reflector:{i}` markers, each with its result JSON in `extras`.

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::RoomParams;
use super::fuse::Heard;
use super::result::{Layout, to_array3};
use super::vision::{AXES, VisionModel, VisionParams, vec3};
use crate::core::audio::reflectors::Reflector;
use crate::core::export::glb::{Facing, GlbError, NodeId, Rgba, SceneBuilder, Shape};
use crate::jobs::pipeline::PipelineError;

/// The audio markers of a room model: `reflector:{i}` at each reflection point (grey when not
/// accepted; a reflector without a point keeps its index and gets no node), and
/// `sensor:array`, `sensor:source`.
fn add_audio_markers(
    scene: &mut SceneBuilder,
    reflectors: impl IntoIterator<Item = (bool, Option<[f64; 3]>, Value)>,
    array_m: [f64; 3],
    source_m: [f64; 3],
    marker_m: f64,
) -> Result<(), crate::core::export::glb::GlbError> {
    for (i, (accepted, point, record)) in reflectors.into_iter().enumerate() {
        let Some(point) = point else { continue };
        let colour = if accepted { 0xE8_4A_27 } else { 0x80_80_80 };
        let shape = Shape::Marker { centre_m: point, size_m: marker_m };
        scene.add(
            NodeId::ROOT,
            &format!("reflector:{i}"),
            shape,
            Rgba::from_srgb_hex(colour),
            record,
        )?;
    }
    for (name, at) in [("sensor:array", array_m), ("sensor:source", source_m)] {
        let shape = Shape::Marker { centre_m: at, size_m: 2.0 * marker_m };
        scene.add(
            NodeId::ROOT,
            name,
            shape,
            Rgba::from_srgb_hex(0x3A_7B_D5),
            json!({"position_m": at}),
        )?;
    }
    Ok(())
}

/// The model of an audio-only job.
///
/// # Errors
/// A message from the glTF writer.
fn audio_glb(
    layout: &Layout,
    reflectors: &[Reflector],
    source_m: [f64; 3],
    array_m: [f64; 3],
    params: &RoomParams,
) -> Result<Vec<u8>, String> {
    let err = |e: crate::core::export::glb::GlbError| e.to_string();
    let mut scene = SceneBuilder::new();
    for (id, p) in layout.planes.iter().enumerate() {
        let (b, c) = ((p.axis + 1) % 3, (p.axis + 2) % 3);
        let corner = |ub: f64, uc: f64| {
            let mut q = [0.0; 3];
            q[p.axis] = p.min_m[p.axis];
            q[b] = ub;
            q[c] = uc;
            q
        };
        let mut corners = [
            corner(p.min_m[b], p.min_m[c]),
            corner(p.max_m[b], p.min_m[c]),
            corner(p.max_m[b], p.max_m[c]),
            corner(p.min_m[b], p.max_m[c]),
        ];
        let extras = json!({"id": id, "axis": AXES[p.axis], "offset_m": p.offset_m, "normal": p.normal,
                            "confidence": p.confidence, "reflector": p.reflector});
        let (name, colour, double_sided) = match p.boundary {
            Some(side) => {
                // Corners run counter-clockwise about +axis; a + side faces the room from −axis.
                if side.sign() > 0.0 {
                    corners.reverse();
                }
                (format!("boundary:{}", side.as_str()), Rgba::from_srgb_hex(0xB8_C4_D6), false)
            }
            None => (format!("plane:{id}"), Rgba::from_srgb_hex(0xE0_A4_58), true),
        };
        scene
            .add(
                NodeId::ROOT,
                &name,
                Shape::Quad { corners_m: corners, double_sided },
                colour,
                extras,
            )
            .map_err(err)?;
    }
    let mut markers = Vec::with_capacity(reflectors.len());
    for r in reflectors {
        let record = serde_json::to_value(r.record()).map_err(|e| e.to_string())?;
        markers.push((r.accepted, r.point_m, record));
    }
    add_audio_markers(&mut scene, markers, array_m, source_m, params.marker_m).map_err(err)?;
    scene.to_glb().map_err(err)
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

impl VisionModel {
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
            // `room.boundaries` lists the sides in the order of `room.sides`.
            let mut extras = result["room"]["boundaries"][k].clone();
            // A side not measured is still drawn, to close the room; where, says so.
            if extras["offset_m"].is_null() {
                extras["drawn_at_m"] = serde_json::json!(side.offset_m);
            }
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

fn export_error(e: GlbError) -> PipelineError {
    PipelineError::failed("export", e.to_string())
}

/// The model of an audio-only job.
///
/// # Errors
/// [`PipelineError::Failed`] at `export` from the glTF writer.
pub(super) fn audio(
    layout: &Layout,
    reflectors: &[Reflector],
    source_m: [f64; 3],
    array_m: [f64; 3],
    params: &RoomParams,
) -> Result<Vec<u8>, PipelineError> {
    audio_glb(layout, reflectors, source_m, array_m, params)
        .map_err(|e| PipelineError::failed("export", e))
}

/// The model of a vision-only job.
///
/// # Errors
/// As [`audio`].
pub(super) fn vision(
    vision: &VisionModel,
    result: &Value,
    params: &VisionParams,
) -> Result<Vec<u8>, PipelineError> {
    let scene = vision.scene(result, params).map_err(|e| PipelineError::failed("export", e))?;
    scene.to_glb().map_err(export_error)
}

/// The model of a fused job: the vision scene of the fused model, a marker per reflection
/// point and the array and loudspeaker, from the fused result.
///
/// # Errors
/// As [`audio`].
pub(super) fn fused(
    vision: &VisionModel,
    result: &Value,
    heard: &Heard,
    params: &RoomParams,
    vision_params: &VisionParams,
) -> Result<Vec<u8>, PipelineError> {
    let mut scene =
        vision.scene(result, vision_params).map_err(|e| PipelineError::failed("export", e))?;
    let records = result["reflectors"].as_array().map_or(&[][..], Vec::as_slice);
    let markers = heard.reflectors.iter().zip(records).map(|(r, record)| {
        let point = record["point_m"].as_array().and_then(|p| to_array3(p));
        (r.accepted, point, record.clone())
    });
    let (a, s) = (heard.array_m, heard.source_m);
    add_audio_markers(&mut scene, markers, [a.x, a.y, a.z], [s.x, s.y, s.z], params.marker_m)
        .map_err(export_error)?;
    scene.to_glb().map_err(export_error)
}
