//! A room job with both halves (the audio-visual paper §3.5 and §4): the audio half runs in the
//! vision room frame (origin at the top camera), and the two halves are fused.
//!
//! `array_position_m`/`array_pixel`, `array_rotation` (room_from_array) and
//! `source_position_m`/`source_pixel` are read in the vision room frame; a planar array's
//! up/down comes from the manifest's `array_height_m` or else from the floor vision found; every
//! reflector is moved into the room frame. The two halves' boundaries are then fused per side
//! ([`crate::core::fusion::sides`]): audio offsets where both agree, glass and mirrors from their
//! disagreement, vision geometry seen behind a boundary dropped; each accepted reflection point
//! becomes a plane (over its image segment, or a patch) merged with vision's planes, and the
//! cuboids are built again from them.

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::RoomParams;
use super::audio;
use super::manifest::AudioSpec;
use super::vision::{
    Face, Fusion, SeenThrough, VisionModel, VisionParams, add_new, normalise_cuboids, plane_label,
    vec3,
};
use crate::core::audio::reflectors::{AudioRoom, Reflector};
use crate::core::fusion::planes::{AudioPoint, merge_with_heard, plane_of_point};
use crate::core::fusion::sides::{AudioSide, FusedSide, FusionParams, Probe, fuse_sides};
use crate::core::geometry::Side;
use crate::core::vision::cuboids::furnish;
use crate::core::vision::labels::{self, FaceEvidence};
use crate::core::vision::planes::Plane;
use crate::jobs::pipeline::{JobContext, JobInputs, PipelineError};

/// What the audio half heard, in the vision room frame's axes: the array centre and the
/// loudspeaker in the room frame, and the audio room and reflectors relative to the array centre.
pub(super) struct Heard {
    pub array_m: Vector3<f64>,
    pub source_m: Vector3<f64>,
    pub method: super::manifest::AudioMethod,
    pub room: AudioRoom,
    pub reflectors: Vec<Reflector>,
    /// [`super::audio::AudioHalf::up_down_known`].
    pub up_down_known: bool,
}

/// Runs the audio stages with the array and the loudspeaker placed in the vision room frame
/// (module docs).
///
/// # Errors
/// A pixel position outside the image or with no range; the audio stages' errors.
pub(super) fn hear_in_vision_room(
    audio: &AudioSpec,
    vision: &VisionModel,
    inputs: &JobInputs,
    ctx: &JobContext<'_>,
    params: &RoomParams,
) -> Result<Heard, PipelineError> {
    let position = |at: Option<[f64; 3]>, pixel: Option<[f64; 2]>, what: &str| match (at, pixel) {
        (_, Some([u, v])) => vision.pixel_in_room(u, v).map_err(|e| {
            PipelineError::failed("reflectors", format!("{what}_pixel [{u}, {v}]: {e}"))
        }),
        (Some(p), None) => Ok(Vector3::from(p)),
        (None, None) => Ok(Vector3::zeros()),
    };
    let array_m = match audio.array.room_centre_m() {
        Some(centre) => Vector3::from(centre),
        None => position(audio.array_position_m, audio.array_pixel, "array")?,
    };
    let source_m = position(audio.source_position_m, audio.source_pixel, "source")?;
    let room_from_array = audio::room_from_array(audio)?;
    let source_from_array = source_m - array_m;
    // A planar array's up/down: the manifest's height, else the floor vision found (SPEC §3).
    let floor = &vision.vision_sides()[Side::NegZ as usize];
    let array_height_m = audio
        .array_height_m
        .or_else(|| floor.bounded.then_some(array_m.z - floor.offset_m).filter(|h| *h > 0.0));
    let half = audio::run(
        audio,
        [source_from_array.x, source_from_array.y, source_from_array.z],
        array_height_m,
        &room_from_array,
        inputs,
        ctx,
        params,
    )?;
    Ok(Heard {
        array_m,
        source_m,
        method: half.method,
        room: half.room,
        reflectors: half.reflectors,
        up_down_known: half.up_down_known,
    })
}

/// Fuses what was heard into what was seen: each side's two boundaries
/// ([`fuse_sides`]), then every accepted reflection point as a plane
/// ([`VisionModel::fuse`]).
pub(super) fn fuse(
    vision: &mut VisionModel,
    heard: &Heard,
    params: &RoomParams,
    vision_params: &VisionParams,
) {
    let Heard { array_m, room: audio_room, reflectors, up_down_known, .. } = heard;
    let sides = vision.vision_sides();
    // A planar array whose up and down nothing settled (no `array_height_m`, no floor seen)
    // measured neither floor nor ceiling: each could be the other.
    let heard_side = |side: Side| *up_down_known || side.axis() != 2;
    let audio_sides: [Option<AudioSide>; 6] = Side::ALL.map(|side| {
        audio_room.boundary(side).filter(|_| heard_side(side)).map(|b| {
            let reflector = b.reflector.and_then(|i| reflectors.get(i));
            let probe = reflector.and_then(|r| r.point_m).map(|p| {
                let p = Vector3::from(p) + array_m;
                Probe {
                    distance_m: p.norm(),
                    range_m: vision.range_toward(&p),
                    beyond_m: vision.beyond_toward(&p),
                }
            });
            AudioSide {
                offset_m: b.offset_m + array_m[side.axis()],
                confidence: reflector.map_or(0.5, Reflector::confidence),
                measured: reflector.is_some(),
                probe,
            }
        })
    });
    // Every accepted reflection point, in the room frame, for the planes of the fusion.
    let points: Vec<AudioPoint> = reflectors
        .iter()
        .enumerate()
        .filter(|(_, r)| r.accepted)
        .filter(|(_, r)| *up_down_known || r.plane.normal[2].abs() < 0.5)
        .filter_map(|(i, r)| {
            Some(AudioPoint {
                reflector: i,
                point_m: Vector3::from(r.point_m?) + array_m,
                normal: Vector3::from(r.plane.normal),
                confidence: r.confidence(),
            })
        })
        .collect();
    let fused = fuse_sides(&sides, &audio_sides, &params.fusion);
    vision.fuse(fused, &points, &params.fusion, params.fusion_margin_m, vision_params);
    if let Some(fusion) = vision.fusion.as_mut() {
        fusion.up_down_unknown = !up_down_known;
    }
}

impl VisionModel {
    /// Fuses sound into the model (module [`crate::core::fusion`]): the fused sides become the
    /// room (offsets, confidences, sources, the materials the disagreement found); each
    /// reflection point becomes a plane over its segment or a patch, merged with vision's
    /// planes; planes lying wholly outside the fused room by more than `margin_m` — what a
    /// mirror or a glass wall showed behind it — are dropped and the rest clipped to it; the
    /// boundaries and object cuboids are built again from the merged planes.
    pub(super) fn fuse(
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
            // Where the fused side is nearer than the plane vision saw through it, the fused
            // side is the surface seen through (sound's reflection off the glass or mirror).
            let opposite = fused.get(k ^ 1).map_or(0.0, |o| o.offset_m);
            let through = self.seen_through.get(k).copied().flatten().map(|t| {
                if f.offset_m.abs() < t.seen_m.abs() {
                    SeenThrough::new(f.offset_m, t.seen_m, opposite)
                } else {
                    t
                }
            });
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
        merge_with_heard(
            &mut items,
            Face::has_audio,
            |into, other| into.absorb(other),
            fusion,
            params.planes.merge_gap_m,
        );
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
        self.fusion =
            Some(Fusion { sides: fused, dropped, points: report, up_down_unknown: false });
    }

    /// The plane sound's reflection point stands for ([`plane_of_point`]) with its face (the
    /// materials the image shows there, sound's confidence), and the record of what became of
    /// the point.
    fn audio_plane(
        &self,
        point: &AudioPoint,
        fusion: &FusionParams,
        params: &VisionParams,
    ) -> (Option<(Plane, Face)>, Value) {
        let found = plane_of_point(
            point,
            &self.depth,
            &self.segmentation,
            &self.noise,
            fusion,
            &params.planes,
            params.evidence_stride,
        );
        let record = json!({"point_m": vec3(&point.point_m), "segment": found.segment,
                            "extent": found.extent});
        let Some(plane) = found.plane else { return (None, record) };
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
}
