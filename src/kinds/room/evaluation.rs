//! A room result against a synthetic scene's truth (the `evaluation` block): per boundary the
//! truth, the estimate and the error, the room size, per truth box its best cuboid, each
//! reflector matched to the true surface whose first-order image it found (or a phantom), and
//! for a fused job the paper's Table 3.

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::audio::norm;
use super::vision::{AXES, VisionModel};
use crate::core::audio::reflectors::{AudioRoom, Reflector};
use crate::core::fusion::sides::FusedSide;
use crate::core::geometry::Side;
use crate::core::vision::cuboids::RoomBox;
use crate::spec::{Truth, TruthBox};

/// Per boundary: truth, estimate and error; per axis the room-size error. `None` without a
/// truth room.
pub(super) fn audio(
    truth: &Truth,
    room: &AudioRoom,
    reflectors: &[Reflector],
    source_m: [f64; 3],
    array_m: [f64; 3],
) -> Option<Value> {
    let t = truth.room.as_ref()?;
    let truth_of =
        |side: Side| if side.sign() < 0.0 { t.min_m[side.axis()] } else { t.max_m[side.axis()] };
    let mut boundaries = serde_json::Map::new();
    let mut errors = Vec::new();
    for side in Side::ALL {
        let estimate = room.boundary(side).map(|b| b.offset_m);
        let error = estimate.map(|e| (e - truth_of(side)).abs());
        errors.extend(error);
        boundaries.insert(
            side.as_str().to_owned(),
            json!({"truth_m": truth_of(side), "estimate_m": estimate, "error_m": error}),
        );
    }
    let size_error: Vec<Option<f64>> = (0..3)
        .map(|a| {
            let lo = room.boundary(Side::ALL[2 * a])?.offset_m;
            let hi = room.boundary(Side::ALL[2 * a + 1])?.offset_m;
            Some(((hi - lo) - (t.max_m[a] - t.min_m[a])).abs())
        })
        .collect();
    let (matches, phantoms, max_azimuth_error_deg) =
        evaluate_reflectors(truth, reflectors, source_m, array_m);
    Some(json!({
        "boundaries": boundaries,
        "found": errors.len(),
        "max_error_m": errors.iter().copied().reduce(f64::max),
        "size_error_m": size_error,
        "reflectors": matches,
        "phantoms": phantoms,
        "max_azimuth_error_deg": max_azimuth_error_deg,
    }))
}

/// An accepted reflector whose image source lies farther than this from every true first-order
/// image is a phantom, metres.
const PHANTOM_IMAGE_DISTANCE_M: f64 = 0.10;

/// Each accepted reflector matched to the true surface (room side or box face) whose
/// first-order image of the loudspeaker lies nearest its image source: the surface, the image
/// distance and the direction errors. Returns the matches, the number of phantoms (no true image
/// within [`PHANTOM_IMAGE_DISTANCE_M`]) and the largest azimuth error of the matched reflectors
/// whose true elevation is within 60° of the horizon (azimuth means little nearer the poles).
fn evaluate_reflectors(
    truth: &Truth,
    reflectors: &[Reflector],
    source_m: [f64; 3],
    array_m: [f64; 3],
) -> (Vec<Value>, usize, Option<f64>) {
    use crate::core::audio::beamformer::direction_angles;
    use crate::core::audio::reflectors::{Plane, mirror};
    let source = truth.source_m.unwrap_or(source_m);
    let faces = |prefix: String, min_m: [f64; 3], max_m: [f64; 3]| {
        Side::ALL.map(|side| {
            let mut normal = [0.0; 3];
            normal[side.axis()] = side.sign();
            let at = if side.sign() < 0.0 { min_m[side.axis()] } else { max_m[side.axis()] };
            (format!("{prefix}{}", side.as_str()), Plane { normal, offset_m: side.sign() * at })
        })
    };
    let mut surfaces: Vec<(String, Plane)> = Vec::new();
    if let Some(r) = &truth.room {
        surfaces.extend(faces(String::new(), r.min_m, r.max_m));
    }
    for (k, b) in truth.boxes.iter().enumerate() {
        surfaces.extend(faces(format!("box:{k}:"), b.min_m, b.max_m));
    }
    let images: Vec<(String, [f64; 3])> =
        surfaces.into_iter().map(|(name, plane)| (name, mirror(&plane, source))).collect();
    let mut matches = Vec::new();
    let mut phantoms = 0;
    let mut worst_azimuth: Option<f64> = None;
    for (i, r) in reflectors.iter().enumerate().filter(|(_, r)| r.accepted) {
        let distance = |p: &[f64; 3]| {
            let d = [
                p[0] - r.image_source_m[0],
                p[1] - r.image_source_m[1],
                p[2] - r.image_source_m[2],
            ];
            norm(d)
        };
        let Some((name, image)) =
            images.iter().min_by(|a, b| distance(&a.1).total_cmp(&distance(&b.1)))
        else {
            continue;
        };
        // Directions as the array sees them, from its centre.
        let (azimuth, elevation) = direction_angles([0, 1, 2].map(|a| image[a] - array_m[a]));
        let d_az = (r.azimuth_rad - azimuth + std::f64::consts::PI)
            .rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        let image_error_m = distance(image);
        let phantom = image_error_m > PHANTOM_IMAGE_DISTANCE_M;
        phantoms += usize::from(phantom);
        if !phantom && elevation.abs() <= 60.0_f64.to_radians() {
            worst_azimuth = Some(worst_azimuth.unwrap_or(0.0).max(d_az.abs().to_degrees()));
        }
        matches.push(json!({
            "reflector": i,
            "surface": if phantom { Value::Null } else { json!(name) },
            "image_error_m": image_error_m,
            "azimuth_error_deg": d_az.to_degrees(),
            "elevation_error_deg": (r.elevation_rad - elevation).to_degrees(),
        }));
    }
    (matches, phantoms, worst_azimuth)
}

/// The evaluation laid out like Table 3 of the audio-visual paper: per boundary what sound
/// (`A`) and vision (`V`) measured and the fused value (its source the sensors behind it), the
/// truth, the estimate and the error.
pub(super) fn sources_table(fused: &[FusedSide; 6], t: &crate::spec::TruthBox) -> Vec<Value> {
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
pub(super) fn source_code(sources: &[&str]) -> &'static str {
    match (sources.contains(&"audio"), sources.contains(&"vision")) {
        (true, true) => "A+V",
        (true, false) => "A",
        (false, true) => "V",
        (false, false) => "none",
    }
}

pub(super) fn iou(
    amin: &Vector3<f64>,
    amax: &Vector3<f64>,
    bmin: &Vector3<f64>,
    bmax: &Vector3<f64>,
) -> f64 {
    let vol = |lo: &Vector3<f64>, hi: &Vector3<f64>| {
        let d = hi - lo;
        d.x.max(0.0) * d.y.max(0.0) * d.z.max(0.0)
    };
    let inter = vol(&amin.sup(bmin), &amax.inf(bmax));
    let union = vol(amin, amax) + vol(bmin, bmax) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

pub(super) fn face_error(
    c: &crate::core::vision::cuboids::Cuboid,
    tmin: &Vector3<f64>,
    tmax: &Vector3<f64>,
) -> f64 {
    (c.min_m - tmin).abs().max().max((c.max_m - tmax).abs().max())
}

impl VisionModel {
    /// Errors against the truth: per boundary, room size, per truth box its best cuboid.
    /// `None` without a truth room.
    pub(super) fn evaluate(&self, truth: &Truth) -> Option<Value> {
        let t = truth.room.as_ref()?;
        let room = &self.world.room;
        let RoomErrors { boundaries, worst, size_error, size_relative } = room_errors(room, t);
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
        room: &crate::spec::TruthBox,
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
}

/// The vision room box against the truth room: per side the truth, the estimate, the error, the
/// truth's distance from the camera and the error relative to it; the worst error; per axis the
/// size error, absolute and relative.
pub(super) struct RoomErrors {
    pub boundaries: serde_json::Map<String, Value>,
    pub worst: Option<f64>,
    pub size_error: Vec<f64>,
    pub size_relative: Vec<f64>,
}

pub(super) fn room_errors(room: &RoomBox, t: &TruthBox) -> RoomErrors {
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
    RoomErrors { boundaries, worst, size_error, size_relative }
}

#[cfg(test)]
mod evaluation_tests {
    use super::*;
    use crate::core::audio::reflectors::Boundary;
    use crate::core::audio::reflectors::{ElevationSign, Plane};
    use crate::spec::TruthBox;

    /// A 5 × 4 × 3 m room around the array; the loudspeaker at (1, 0.5, 0).
    fn truth() -> Truth {
        Truth {
            room: Some(TruthBox {
                min_m: [-2.0, -1.5, -1.2],
                max_m: [3.0, 2.5, 1.8],
                label: None,
                material: None,
            }),
            source_m: Some([1.0, 0.5, 0.0]),
            ..Truth::default()
        }
    }

    /// The truth room with +x 3 cm too far and no floor.
    fn room() -> AudioRoom {
        let at = [-2.0, 3.03, -1.5, 2.5, f64::NAN, 1.8];
        let boundaries = Side::ALL.map(|side| {
            let offset_m = at[side as usize];
            (!offset_m.is_nan()).then_some(Boundary {
                side,
                offset_m,
                reflector: Some(0),
                echo_order: 1,
            })
        });
        AudioRoom { boundaries, object_planes: Vec::new(), ambiguous: Vec::new() }
    }

    fn reflector(image_m: [f64; 3], azimuth_deg: f64, accepted: bool) -> Reflector {
        Reflector {
            toa_s: 0.01,
            azimuth_rad: azimuth_deg.to_radians(),
            elevation_rad: 0.0,
            amplitude: 0.5,
            image_source_m: image_m,
            point_m: None,
            plane: Plane { normal: [1.0, 0.0, 0.0], offset_m: 3.0 },
            accepted,
            reason: None,
            elevation_sign: ElevationSign::Measured,
            explained_by: Vec::new(),
            support: None,
        }
    }

    fn close(v: &Value, want: f64) -> bool {
        v.as_f64().is_some_and(|v| (v - want).abs() < 1e-9)
    }

    #[test]
    fn a_boundary_3_cm_off_and_a_missing_floor() {
        let e = audio(&truth(), &room(), &[], [1.0, 0.5, 0.0], [0.0; 3]).expect("a truth room");
        let b = &e["boundaries"];
        assert!(close(&b["+x"]["error_m"], 0.03), "{b}");
        assert!(close(&b["+x"]["truth_m"], 3.0) && close(&b["+x"]["estimate_m"], 3.03), "{b}");
        for side in ["-x", "-y", "+y", "+z"] {
            assert!(close(&b[side]["error_m"], 0.0), "{side}: {b}");
        }
        assert_eq!((&b["-z"]["estimate_m"], &b["-z"]["error_m"]), (&Value::Null, &Value::Null));
        assert!(close(&b["-z"]["truth_m"], -1.2), "{b}");
        assert_eq!(e["found"], 5);
        assert!(close(&e["max_error_m"], 0.03), "{e}");
        // Size: x 5.03 m for 5 m; y right; z unknown without a floor.
        assert!(close(&e["size_error_m"][0], 0.03) && close(&e["size_error_m"][1], 0.0), "{e}");
        assert_eq!(e["size_error_m"][2], Value::Null);
        assert_eq!((&e["phantoms"], &e["max_azimuth_error_deg"]), (&json!(0), &Value::Null));
    }

    #[test]
    fn a_reflector_no_true_surface_explains_is_a_phantom() {
        // The loudspeaker's image in +x (x = 3) is (5, 0.5, 0): azimuth atan2(5, 0.5) from +y
        // towards +x = 84.29°; reported 1.5° more, 2 cm off. Its image in the floor (z = −1.2)
        // is (1, 0.5, −2.4), 65° below the horizon: its azimuth error (20°) is not counted.
        // (0, 0, 9) is 5.5 m from the nearest image, the ceiling's (1, 0.5, 3.6): a phantom.
        let azimuth_x = 5.0_f64.atan2(0.5).to_degrees();
        let azimuth_floor = 1.0_f64.atan2(0.5).to_degrees();
        let reflectors = [
            reflector([5.02, 0.5, 0.0], azimuth_x + 1.5, true),
            reflector([1.0, 0.5, -2.43], azimuth_floor + 20.0, true),
            reflector([0.0, 0.0, 9.0], 0.0, true),
            reflector([40.0, 0.0, 0.0], 0.0, false),
        ];
        let e =
            audio(&truth(), &room(), &reflectors, [1.0, 0.5, 0.0], [0.0; 3]).expect("a truth room");
        assert_eq!(e["phantoms"], 1, "{e}");
        assert!(close(&e["max_azimuth_error_deg"], 1.5), "{e}");
        let matches = e["reflectors"].as_array().expect("matches");
        assert_eq!(matches.len(), 3, "the rejected one is not judged: {e}");
        assert_eq!((&matches[0]["surface"], &matches[1]["surface"]), (&json!("+x"), &json!("-z")));
        assert!(close(&matches[0]["image_error_m"], 0.02), "{e}");
        assert!(close(&matches[0]["azimuth_error_deg"], 1.5), "{e}");
        assert!(close(&matches[1]["azimuth_error_deg"], 20.0), "{e}");
        assert_eq!(matches[2]["surface"], Value::Null);
        let far = (1.0_f64 + 0.25 + 5.4 * 5.4).sqrt();
        assert!(close(&matches[2]["image_error_m"], far), "{e}");
    }

    #[test]
    fn a_box_face_explains_its_echo_and_no_truth_room_means_no_evaluation() {
        // A table top at z = −0.4 under the loudspeaker: its image (1, 0.5, −0.8) is no phantom.
        let mut truth = truth();
        truth.boxes.push(TruthBox {
            min_m: [0.5, 0.0, -1.2],
            max_m: [1.5, 1.0, -0.4],
            label: Some("table".into()),
            material: None,
        });
        let reflectors = [reflector([1.0, 0.5, -0.83], 63.43, true)];
        let e =
            audio(&truth, &room(), &reflectors, [1.0, 0.5, 0.0], [0.0; 3]).expect("a truth room");
        assert_eq!(e["phantoms"], 0, "{e}");
        assert_eq!(e["reflectors"][0]["surface"], "box:0:+z", "{e}");
        assert!(close(&e["reflectors"][0]["image_error_m"], 0.03), "{e}");
        assert!(audio(&Truth::default(), &room(), &reflectors, [0.0; 3], [0.0; 3]).is_none());
    }
}

#[cfg(test)]
mod table_tests {
    use super::*;
    use crate::core::fusion::sides::Outcome;
    use crate::core::vision::cuboids::Cuboid;
    use crate::spec::TruthBox;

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

    #[test]
    fn the_vision_room_box_worked_by_hand() {
        use crate::core::vision::align::Axis;
        use crate::core::vision::cuboids::RoomSide;
        // Truth 4 × 5 × 3 m around the camera; the estimate's +y wall 4 cm short, floor 1 cm low.
        let t = TruthBox {
            min_m: [-2.0, -2.0, -1.5],
            max_m: [2.0, 3.0, 1.5],
            label: None,
            material: None,
        };
        let at = [
            ("-x", Axis::X, -2.0),
            ("+x", Axis::X, 2.0),
            ("-y", Axis::Y, -2.0),
            ("+y", Axis::Y, 2.96),
            ("-z", Axis::Z, -1.51),
            ("+z", Axis::Z, 1.5),
        ];
        let sides = at
            .iter()
            .map(|&(name, axis, offset_m)| RoomSide {
                name,
                axis,
                offset_m,
                plane: Some(0),
                planes: vec![0],
                reach_m: None,
            })
            .collect();
        let room = RoomBox {
            min_m: Vector3::new(-2.0, -2.0, -1.51),
            max_m: Vector3::new(2.0, 2.96, 1.5),
            sides,
        };
        let e = room_errors(&room, &t);
        let y = &e.boundaries["+y"];
        assert_eq!(y["truth_m"], 3.0);
        assert!((y["error_m"].as_f64().unwrap_or(0.0) - 0.04).abs() < 1e-12, "{y}");
        assert!((y["relative_error"].as_f64().unwrap_or(0.0) - 0.04 / 3.0).abs() < 1e-12);
        assert!((e.boundaries["-z"]["error_m"].as_f64().unwrap_or(0.0) - 0.01).abs() < 1e-12);
        assert_eq!(e.boundaries["-x"]["error_m"], 0.0);
        assert!((e.worst.unwrap_or(0.0) - 0.04).abs() < 1e-12);
        // Sizes 4, 4.96, 3.01 against 4, 5, 3.
        let want = [0.0, 0.04, 0.01];
        for (got, want) in e.size_error.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{:?}", e.size_error);
        }
        assert!((e.size_relative[1] - 0.04 / 5.0).abs() < 1e-12);
    }
}
