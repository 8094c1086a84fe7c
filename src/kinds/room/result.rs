//! The room result JSON (SPEC §4 room result): the frame, the room box and its boundaries, the
//! planes, the cuboids, the reflectors, `elements` (eq. 7 of the layout paper), the sensors,
//! the vision and fusion blocks, and the evaluation against the truth when the manifest
//! carried one.
//!
//! `elements`: `[type, x_min, x_max, y_min, y_max, z_min, z_max, label, materials]`, type 1
//! per plane (order of `planes`), then type 2 per cuboid; the label index table is
//! [`labels::LABELS`], the material bits [`labels::MATERIALS`]. An audio-only job's elements
//! have label 0 (unknown: audio names nothing) and material mask 0 (audio measures no
//! materials). `room.boundaries` lists the measured sides in the order −x, +x, −y, +y, −z, +z
//! ([`RESULT_SCHEMA_VERSION`]).

use nalgebra::{Rotation3, Vector3};
use serde_json::{Value, json};

use super::RoomParams;
use super::audio::AudioHalf;
use super::fuse::Heard;
use super::vision::{AXES, Face, Fusion, VisionModel, vec3};
use crate::core::audio::reflectors::{AudioRoom, Boundary, Reflector};
use crate::core::fusion::sides::Outcome;
use crate::core::geometry::Side;
use crate::core::vision::cuboids::SIDES;
use crate::core::vision::labels;
use crate::core::vision::planes::PlaneRole;
use crate::spec::Truth;

/// `schema_version` of the room result: 2 since `room.boundaries` is a list of the six sides,
/// each naming its `side` (1 keyed them by `-x`, `+x`…, which client generators cannot
/// represent). A side nothing measured has `offset_m: null` and a `reason`, and is `null` in
/// the matching coordinates of `room.min_m`, `max_m` and `size_m`.
pub const RESULT_SCHEMA_VERSION: u32 = 2;

pub(super) fn to_array3(values: &[Value]) -> Option<[f64; 3]> {
    match values {
        [x, y, z] => Some([x.as_f64()?, y.as_f64()?, z.as_f64()?]),
        _ => None,
    }
}

/// A reflector record (room axes, origin at the array centre) in the room frame:
/// `p_in_room = p + a`.
pub(super) fn reflector_in_room(mut record: Value, array_m: &Vector3<f64>) -> Value {
    let point = |v: &Value| {
        let q = Vector3::from(to_array3(v.as_array()?)?) + array_m;
        Some(json!([q.x, q.y, q.z]))
    };
    for key in ["image_source_m", "point_m"] {
        if let Some(moved) = point(&record[key]) {
            record[key] = moved;
        }
    }
    let normal = record["plane"]["normal"].as_array().and_then(|n| to_array3(n));
    let offset = record["plane"]["offset_m"].as_f64();
    if let (Some(n), Some(offset)) = (normal, offset) {
        record["plane"]["offset_m"] = json!(offset + Vector3::from(n).dot(array_m));
    }
    record
}

/// One plane of the result: a boundary or an object plane, with its bounding box.
pub(super) struct PlaneOut {
    pub(super) axis: usize,
    pub(super) normal: [f64; 3],
    pub(super) offset_m: f64,
    pub(super) min_m: [f64; 3],
    pub(super) max_m: [f64; 3],
    pub(super) boundary: Option<Side>,
    pub(super) confidence: f64,
    pub(super) reflector: Option<usize>,
}

/// The room box (partly unknown) and every plane with its extent.
pub(super) struct Layout {
    /// Per side (in [`Side::ALL`] order), the coordinate and confidence when found.
    pub(super) sides: [Option<(f64, f64)>; 6],
    /// Per side, the order of the echo that placed it ([`Boundary::echo_order`]; 0 when none).
    pub(super) echo_orders: [usize; 6],
    pub(super) planes: Vec<PlaneOut>,
}

impl Layout {
    /// With the array centre at `centre_m`: a side no wall was found on reaches
    /// `unknown_extent_m` from it.
    pub(super) fn new(
        room: &AudioRoom,
        reflectors: &[Reflector],
        centre_m: [f64; 3],
        params: &RoomParams,
    ) -> Self {
        let confidence_of = |b: &Boundary| {
            // A floor placed from `array_height_m` alone is half trusted.
            b.reflector.and_then(|i| reflectors.get(i)).map_or(0.5, Reflector::confidence)
        };
        let mut sides = [None; 6];
        let mut echo_orders = [0; 6];
        for side in Side::ALL {
            if let Some(b) = room.boundary(side) {
                sides[side as usize] = Some((b.offset_m, confidence_of(b)));
                echo_orders[side as usize] = b.echo_order;
            }
        }
        // Extent of the model along each axis: the found walls, else ± unknown_extent_m.
        let span = |axis: usize| {
            let lo = sides[2 * axis].map_or(centre_m[axis] - params.unknown_extent_m, |s| s.0);
            let hi = sides[2 * axis + 1].map_or(centre_m[axis] + params.unknown_extent_m, |s| s.0);
            (lo.min(hi - 0.01), hi.max(lo + 0.01))
        };
        let spans = [span(0), span(1), span(2)];
        let mut planes = Vec::new();
        for side in Side::ALL {
            let Some(b) = room.boundary(side) else { continue };
            let axis = side.axis();
            let (mut min_m, mut max_m) = ([0.0; 3], [0.0; 3]);
            for a in 0..3 {
                (min_m[a], max_m[a]) = if a == axis { (b.offset_m, b.offset_m) } else { spans[a] };
            }
            let mut normal = [0.0; 3];
            normal[axis] = side.sign();
            planes.push(PlaneOut {
                axis,
                normal,
                offset_m: b.offset_m * side.sign(),
                min_m,
                max_m,
                boundary: Some(side),
                confidence: confidence_of(b),
                reflector: b.reflector,
            });
        }
        for &i in &room.object_planes {
            let Some(r) = reflectors.get(i) else { continue };
            let n = r.plane.normal;
            let axis = (0..3).max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).unwrap_or(0);
            let centre = r.point_m.unwrap_or(r.image_source_m);
            let (mut min_m, mut max_m) = ([0.0; 3], [0.0; 3]);
            for a in 0..3 {
                if a == axis {
                    (min_m[a], max_m[a]) = (centre[a], centre[a]);
                } else {
                    min_m[a] = (centre[a] - params.object_patch_half_m).max(spans[a].0);
                    max_m[a] = (centre[a] + params.object_patch_half_m).min(spans[a].1);
                }
            }
            planes.push(PlaneOut {
                axis,
                normal: n,
                offset_m: r.plane.offset_m,
                min_m,
                max_m,
                boundary: None,
                confidence: r.confidence(),
                reflector: Some(i),
            });
        }
        Self { sides, echo_orders, planes }
    }
}

/// The result of an audio-only job: the room frame is the array's (origin at its centre), or
/// the manifest's when it gave the microphones in the room frame (`array_centre_m` then says
/// where their centroid is).
pub(super) fn audio(
    layout: &Layout,
    heard: &AudioHalf,
    source_m: [f64; 3],
    array_centre_m: [f64; 3],
    evaluation: Option<Value>,
) -> Value {
    let reflectors = &heard.reflectors;
    let coordinate = |side: Side| layout.sides[side as usize].map(|s| s.0);
    let min_m: Vec<Option<f64>> =
        [Side::NegX, Side::NegY, Side::NegZ].into_iter().map(coordinate).collect();
    let max_m: Vec<Option<f64>> =
        [Side::PosX, Side::PosY, Side::PosZ].into_iter().map(coordinate).collect();
    let size_m: Vec<Option<f64>> =
        min_m.iter().zip(&max_m).map(|(lo, hi)| Some((*hi)? - (*lo)?)).collect();
    let mut boundaries = Vec::new();
    // A boundary no reflector measured (the floor from `array_height_m`) names no source.
    let measured = |side: Side| {
        layout.planes.iter().any(|p| p.boundary == Some(side) && p.reflector.is_some())
    };
    for side in Side::ALL {
        let b = match layout.sides[side as usize] {
            Some((offset_m, confidence)) => {
                let mut b = json!({"side": side.as_str(), "offset_m": offset_m,
                                   "sources": ["audio"], "materials": [],
                                   "confidence": confidence});
                if !measured(side) {
                    b["sources"] = json!([]);
                    b["placed_from"] = json!("array_height_m");
                }
                if layout.echo_orders[side as usize] >= 2 {
                    b["echo_order"] = json!(layout.echo_orders[side as usize]);
                }
                b
            }
            // Not heard: no accepted reflector made this side's boundary.
            None => json!({"side": side.as_str(), "offset_m": null, "reason": "no-echo",
                           "sources": [], "materials": [], "confidence": 0.0}),
        };
        boundaries.push(b);
    }
    let planes: Vec<Value> = layout
        .planes
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let placed = p.reflector.is_none() && p.boundary.is_some();
            let mut plane = json!({
                "id": id,
                "axis": AXES[p.axis],
                "offset_m": p.offset_m,
                "normal": p.normal,
                "bounds_min_m": p.min_m,
                "bounds_max_m": p.max_m,
                "role": if p.boundary.is_some() { "boundary" } else { "object" },
                "boundary": p.boundary.map(Side::as_str),
                "reflector": p.reflector,
                "label": null,
                "materials": [],
                "sources": if placed { json!([]) } else { json!(["audio"]) },
                "confidence": p.confidence,
            });
            if placed {
                plane["placed_from"] = json!("array_height_m");
            }
            plane
        })
        .collect();
    let elements: Vec<Value> = layout
        .planes
        .iter()
        .map(|p| {
            json!([1, p.min_m[0], p.max_m[0], p.min_m[1], p.max_m[1], p.min_m[2], p.max_m[2], 0, 0])
        })
        .collect();
    let reflectors: Vec<Value> = reflectors
        .iter()
        .map(|r| serde_json::to_value(r.record()).unwrap_or(Value::Null))
        .collect();
    json!({
        "schema_version": RESULT_SCHEMA_VERSION,
        "frame": {"origin": if array_centre_m == [0.0; 3] { "array_centre" } else { "manifest" }, "room_from_array_rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]},
        "room": {"min_m": min_m, "max_m": max_m, "size_m": size_m, "boundaries": boundaries},
        "planes": planes,
        "cuboids": [],
        "reflectors": reflectors,
        "elements": elements,
        "sensors": {"array_centre_m": array_centre_m, "source_m": source_m, "top_camera_m": null, "bottom_camera_m": null},
        "audio": {"method": heard.method.as_str()},
        "evaluation": evaluation,
    })
}

pub(super) fn rows(r: &Rotation3<f64>) -> [[f64; 3]; 3] {
    let m = r.matrix();
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

pub(super) fn element(kind: u32, min_m: &Vector3<f64>, max_m: &Vector3<f64>, face: &Face) -> Value {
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

/// Why a room side has no offset: the `reason` of its boundary entry.
/// `no-wall-plane`: no plane within the reliable range bounds the wall (featureless, glass,
/// open), though the floor and ceiling are seen to run toward it; `up-down-unknown`: the floor
/// or ceiling of a fused job whose planar array could not tell up from down (no
/// `array_height_m`, no floor seen) and which vision did not measure; `no-plane`: nothing
/// measured the side.
fn unmeasured_reason(reached: bool, up_down_unknown: bool) -> &'static str {
    if up_down_unknown {
        "up-down-unknown"
    } else if reached {
        "no-wall-plane"
    } else {
        "no-plane"
    }
}

/// The result's `fusion` block: per side how audio and vision related.
pub(super) fn fusion_json(fusion: &Fusion) -> Value {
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

impl VisionModel {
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

    /// The result JSON of SPEC §4 (without `timings_ms`, which the job context adds).
    pub fn result_json(&self, truth: Option<&Truth>) -> Value {
        let world = &self.world;
        let room = &world.room;
        // A side no plane bounds was not measured: `null` with the reason (the model still
        // closes the room where the floor and ceiling reach, or at the points' extent, and says
        // so). Where the floor and ceiling reach is no bound either: on the Blender family it
        // lay up to 0.24 m beyond the wall (points at the corner), 8.8 m through glass.
        let mut boundaries = Vec::new();
        let mut min_m: Vec<Option<f64>> = vec![None; 3];
        let mut max_m: Vec<Option<f64>> = vec![None; 3];
        for (k, (side, face)) in room.sides.iter().zip(&self.side_faces).enumerate() {
            let mut b = json!({"side": side.name, "offset_m": null, "sources": face.sources,
                               "materials": face.materials, "confidence": face.confidence});
            let measured = match &self.fusion {
                Some(fusion) => fusion.sides[k].outcome != Outcome::Neither,
                None => side.plane.is_some(),
            };
            if measured {
                b["offset_m"] = json!(side.offset_m);
                let a = side.axis.index();
                if side.name.starts_with('-') {
                    min_m[a] = Some(side.offset_m)
                } else {
                    max_m[a] = Some(side.offset_m)
                }
            } else {
                b["sources"] = json!([]);
                let up_down_unknown = side.axis.index() == 2
                    && self.fusion.as_ref().is_some_and(|f| f.up_down_unknown);
                b["reason"] = json!(unmeasured_reason(side.reach_m.is_some(), up_down_unknown));
            }
            boundaries.push(b);
        }
        let size_m: Vec<Option<f64>> =
            min_m.iter().zip(&max_m).map(|(lo, hi)| Some((*hi)? - (*lo)?)).collect();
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
            "schema_version": RESULT_SCHEMA_VERSION,
            "frame": {"origin": "top_camera", "room_from_camera_rotation": rows(&self.pair.top.room_from_camera)},
            "room": {"min_m": min_m, "max_m": max_m, "size_m": size_m, "boundaries": boundaries},
            "planes": planes,
            "cuboids": cuboids,
            "reflectors": [],
            "elements": elements,
            "sensors": {"array_centre_m": null, "source_m": null, "top_camera_m": [0.0, 0.0, 0.0],
                        "bottom_camera_m": vec3(&self.bottom_camera_m)},
            "vision": {"valid_disparity_fraction": self.valid_fraction,
                       "reliable_range_m": self.reliable_range_m,
                       "quarter_turns": self.pair.quarter_turns,
                       "pair_rotation_deg": self.pair.top_from_bottom.angle().to_degrees(),
                       "shared_rotation": self.pair.shared,
                       "align_inliers": [self.pair.top.inliers(), self.pair.bottom.inliers()],
                       "align_rms_deg": [self.pair.top.rms_rad.to_degrees(), self.pair.bottom.rms_rad.to_degrees()],
                       "seen_through": self.seen_through_json()},
            "fusion": self.fusion.as_ref().map(fusion_json),
            "evaluation": truth.and_then(|t| self.evaluate(t)),
        })
    }
}

/// The result of a fused job: the vision result of the fused model, with the reflectors and
/// the array and loudspeaker moved into the room frame.
pub(super) fn fused(vision: &VisionModel, heard: &Heard, truth: Option<&Truth>) -> Value {
    let (array_m, source_m) = (heard.array_m, heard.source_m);
    let mut result = vision.result_json(truth);
    let records: Vec<Value> = heard
        .reflectors
        .iter()
        .map(|r| {
            let record = serde_json::to_value(r.record()).unwrap_or(Value::Null);
            reflector_in_room(record, &array_m)
        })
        .collect();
    result["sensors"]["array_centre_m"] = json!([array_m.x, array_m.y, array_m.z]);
    result["sensors"]["source_m"] = json!([source_m.x, source_m.y, source_m.z]);
    result["reflectors"] = Value::Array(records);
    result["audio"] = json!({"method": heard.method.as_str()});
    result
}
