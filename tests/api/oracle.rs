//! Test oracles: a job's errors worked out in the test from the scene's truth (`truth.json`, as
//! the simulator wrote it), never read from the result's own `evaluation` block. That block is
//! the code under test too; it is checked on its own against hand-computed cases in the
//! kinds' unit tests (`kinds::sonar::evaluation::evaluation_tests`, `kinds::room::evaluation::evaluation_tests`).
//!
//! The helpers here match what the result reports (boundaries, cuboids, reflectors, points) to
//! the truth. The tests at the bottom feed them small hand-made results so that each can be seen
//! to fail when a result is wrong.

use serde_json::Value;

/// The six sides of a room, in the order of SPEC §4.
pub const SIDES: [&str; 6] = ["-x", "+x", "-y", "+y", "-z", "+z"];

/// A JSON `[x, y, z]` of numbers.
pub fn vec3(v: &Value) -> [f64; 3] {
    let at = |i: usize| v[i].as_f64().unwrap_or_else(|| panic!("not [x, y, z]: {v}"));
    [at(0), at(1), at(2)]
}

pub fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The file `name` of a rendered capture, parsed as JSON.
pub fn json_file(files: &[(String, Vec<u8>)], name: &str) -> Value {
    let bytes = files.iter().find(|(n, _)| n == name).map(|(_, b)| b).expect(name);
    serde_json::from_slice(bytes).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The axis (0, 1, 2) and whether `side` is the far (`+`) one.
fn axis_of(side: &str) -> (usize, bool) {
    let b = side.as_bytes();
    (usize::from(b[1] - b'x'), b[0] == b'+')
}

/// Where the truth puts `side` of the room, metres.
pub fn truth_side(truth: &Value, side: &str) -> f64 {
    let (a, far) = axis_of(side);
    truth["room"][if far { "max_m" } else { "min_m" }][a].as_f64().expect("truth room")
}

/// Per side, how far the result's boundary is from the truth: `None` where the result has no
/// boundary there. The side's `offset_m` and the room's `min_m`/`max_m` coordinate are both
/// compared; the larger of the two errors counts (they should be the same number).
pub fn boundary_errors(result: &Value, truth: &Value) -> Vec<(&'static str, Option<f64>)> {
    SIDES
        .iter()
        .map(|&side| {
            let (a, far) = axis_of(side);
            let want = truth_side(truth, side);
            let offset = super::support::room_boundary(result, side)["offset_m"].as_f64();
            let corner = result["room"][if far { "max_m" } else { "min_m" }][a].as_f64();
            let error = match (offset, corner) {
                (Some(o), Some(c)) => Some((o - want).abs().max((c - want).abs())),
                _ => None,
            };
            (side, error)
        })
        .collect()
}

/// Every side found and within `tolerance_m` of the truth; the message names every side that
/// is not.
pub fn assert_boundaries_within(result: &Value, truth: &Value, tolerance_m: f64, what: &str) {
    let errors = boundary_errors(result, truth);
    eprintln!("{what}: boundary errors {errors:?}");
    let bad: Vec<String> = errors
        .iter()
        .filter(|(_, e)| !e.is_some_and(|e| e <= tolerance_m))
        .map(|(side, e)| match e {
            Some(e) => format!("{side} {:.1} mm off", e * 1e3),
            None => format!("{side} not found"),
        })
        .collect();
    assert!(
        bad.is_empty(),
        "{what}: boundaries beyond {tolerance_m} m of the truth: {bad:?}\nresult room {}\ntruth room {}",
        result["room"],
        truth["room"]
    );
}

/// Per axis, the room's size error relative to the true size.
pub fn size_relative_errors(result: &Value, truth: &Value) -> [f64; 3] {
    let (lo, hi) = (vec3(&result["room"]["min_m"]), vec3(&result["room"]["max_m"]));
    let (tlo, thi) = (vec3(&truth["room"]["min_m"]), vec3(&truth["room"]["max_m"]));
    [0, 1, 2].map(|a| ((hi[a] - lo[a]) - (thi[a] - tlo[a])).abs() / (thi[a] - tlo[a]).abs())
}

/// Intersection over union of two axis-aligned boxes.
pub fn iou(amin: &[f64; 3], amax: &[f64; 3], bmin: &[f64; 3], bmax: &[f64; 3]) -> f64 {
    let vol =
        |lo: [f64; 3], hi: [f64; 3]| (0..3).map(|a| (hi[a] - lo[a]).max(0.0)).product::<f64>();
    let inter =
        vol([0, 1, 2].map(|a| amin[a].max(bmin[a])), [0, 1, 2].map(|a| amax[a].min(bmax[a])));
    let union = vol(*amin, *amax) + vol(*bmin, *bmax) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// A truth box and the result's cuboid that overlaps it most.
#[derive(Debug, Clone)]
pub struct BoxMatch {
    pub label: Option<String>,
    /// Index into the result's `cuboids` (not its `id`); `None` when none overlaps the box.
    pub cuboid: Option<usize>,
    pub iou: f64,
    /// The worst of the six faces: |cuboid face − box face|, metres.
    pub max_face_error_m: Option<f64>,
    /// Per axis and end (`[axis][0]` the min face, `[axis][1]` the max face), the face errors.
    pub face_errors_m: Option<[[f64; 2]; 3]>,
}

/// Per truth box (in truth order), the result's best-overlapping cuboid.
pub fn best_cuboids(result: &Value, truth: &Value) -> Vec<BoxMatch> {
    let cuboids: Vec<([f64; 3], [f64; 3])> = result["cuboids"]
        .as_array()
        .expect("cuboids")
        .iter()
        .map(|c| (vec3(&c["min_m"]), vec3(&c["max_m"])))
        .collect();
    truth["boxes"]
        .as_array()
        .expect("truth boxes")
        .iter()
        .map(|b| {
            let (tmin, tmax) = (vec3(&b["min_m"]), vec3(&b["max_m"]));
            let best = cuboids
                .iter()
                .enumerate()
                .map(|(k, (lo, hi))| (k, iou(lo, hi, &tmin, &tmax)))
                .filter(|(_, iou)| *iou > 0.0)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let faces = best.map(|(k, _)| {
                let (lo, hi) = cuboids[k];
                [0, 1, 2].map(|a| [(lo[a] - tmin[a]).abs(), (hi[a] - tmax[a]).abs()])
            });
            BoxMatch {
                label: b["label"].as_str().map(str::to_owned),
                cuboid: best.map(|b| b.0),
                iou: best.map_or(0.0, |b| b.1),
                max_face_error_m: faces.map(|f| f.iter().flatten().copied().fold(0.0, f64::max)),
                face_errors_m: faces,
            }
        })
        .collect()
}

/// The first-order images of `source_m` in every face of the truth's room and boxes: the name
/// of the face and where the image is. The mirror of `p` in the plane `x_a = c` is `p` with
/// `x_a` replaced by `2c − x_a`.
pub fn truth_images(truth: &Value, source_m: [f64; 3]) -> Vec<(String, [f64; 3])> {
    let mut faces: Vec<(String, usize, f64)> = Vec::new();
    let mut add = |prefix: String, b: &Value| {
        let (lo, hi) = (vec3(&b["min_m"]), vec3(&b["max_m"]));
        for side in SIDES {
            let (a, far) = axis_of(side);
            faces.push((format!("{prefix}{side}"), a, if far { hi[a] } else { lo[a] }));
        }
    };
    add(String::new(), &truth["room"]);
    for (k, b) in truth["boxes"].as_array().into_iter().flatten().enumerate() {
        add(format!("box:{k}:"), b);
    }
    faces
        .into_iter()
        .map(|(name, a, c)| {
            let mut image = source_m;
            image[a] = 2.0 * c - source_m[a];
            (name, image)
        })
        .collect()
}

/// The accepted reflectors judged against the truth's first-order images.
#[derive(Debug, Clone, Default)]
pub struct ReflectorVerdict {
    /// Accepted reflectors (indices into `reflectors`) whose image source is farther than
    /// `phantom_m` from every true image.
    pub phantoms: Vec<usize>,
    /// Largest azimuth error, degrees, over the explained reflectors whose true image is within
    /// 60° of the horizon as seen from the array (azimuth means little nearer the poles).
    pub max_azimuth_error_deg: Option<f64>,
    pub accepted: usize,
}

/// Judge every accepted reflector of `result`: its `image_source_m` against the nearest true
/// image of the loudspeaker, its `azimuth_deg` against that image's azimuth (from +y towards
/// +x, as SPEC §4 measures it) seen from the array centre at the origin.
pub fn judge_reflectors(
    result: &Value,
    truth: &Value,
    source_m: [f64; 3],
    phantom_m: f64,
) -> ReflectorVerdict {
    let images = truth_images(truth, source_m);
    let mut verdict = ReflectorVerdict::default();
    for (i, r) in result["reflectors"].as_array().expect("reflectors").iter().enumerate() {
        if r["accepted"] != true {
            continue;
        }
        verdict.accepted += 1;
        let at = vec3(&r["image_source_m"]);
        let (_, image) = images
            .iter()
            .min_by(|a, b| distance(&a.1, &at).total_cmp(&distance(&b.1, &at)))
            .expect("the truth has faces");
        if distance(image, &at) > phantom_m {
            verdict.phantoms.push(i);
            continue;
        }
        let azimuth = image[0].atan2(image[1]).to_degrees();
        let elevation = image[2].atan2(image[0].hypot(image[1])).to_degrees();
        if elevation.abs() <= 60.0 {
            let got = r["azimuth_deg"].as_f64().expect("azimuth_deg");
            let error = (got - azimuth + 180.0).rem_euclid(360.0) - 180.0;
            verdict.max_azimuth_error_deg =
                Some(verdict.max_azimuth_error_deg.unwrap_or(0.0).max(error.abs()));
        }
    }
    verdict
}

/// Each truth point matched to an estimate within `radius_m`, each estimate used once, closest
/// pairs first: per truth point `(estimate index, distance)`, `None` where it was missed.
pub fn match_points(
    truth: &[[f64; 3]],
    estimates: &[[f64; 3]],
    radius_m: f64,
) -> Vec<Option<(usize, f64)>> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (t, tp) in truth.iter().enumerate() {
        for (e, ep) in estimates.iter().enumerate() {
            let d = distance(tp, ep);
            if d <= radius_m {
                pairs.push((d, t, e));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut matched = vec![None; truth.len()];
    let mut used = vec![false; estimates.len()];
    for (d, t, e) in pairs {
        if matched[t].is_none() && !used[e] {
            matched[t] = Some((e, d));
            used[e] = true;
        }
    }
    matched
}

/// The truth's `points_m` and the result's points' `position_m`.
pub fn sonar_points(result: &Value, truth: &Value) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let truth_points = truth["points_m"].as_array().expect("truth points_m").iter().map(vec3);
    let estimates = result["points"].as_array().expect("points").iter();
    (truth_points.collect(), estimates.map(|p| vec3(&p["position_m"])).collect())
}

/// The sonar result against its truth: matched within `radius_m`, per truth point its error.
#[derive(Debug, Clone)]
pub struct PointVerdict {
    pub errors_m: Vec<Option<f64>>,
    pub matched: usize,
    pub missed: usize,
    pub rmse_m: Option<f64>,
}

pub fn judge_points(result: &Value, truth: &Value, radius_m: f64) -> PointVerdict {
    let (truth_points, estimates) = sonar_points(result, truth);
    let errors_m: Vec<Option<f64>> =
        match_points(&truth_points, &estimates, radius_m).iter().map(|m| m.map(|m| m.1)).collect();
    let found: Vec<f64> = errors_m.iter().flatten().copied().collect();
    let rmse_m = (!found.is_empty())
        .then(|| (found.iter().map(|d| d * d).sum::<f64>() / found.len() as f64).sqrt());
    PointVerdict { matched: found.len(), missed: errors_m.len() - found.len(), errors_m, rmse_m }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    fn truth() -> Value {
        json!({"room": {"min_m": [-1.0, -2.0, -1.5], "max_m": [3.0, 2.0, 1.0]},
               "boxes": [{"min_m": [0.0, 0.0, -1.5], "max_m": [1.0, 0.5, -0.7], "label": "table"}],
               "points_m": [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]})
    }

    fn room(min_m: [f64; 3], max_m: [f64; 3]) -> Value {
        let boundaries: Vec<Value> = SIDES
            .iter()
            .map(|&side| {
                let (a, far) = axis_of(side);
                json!({"side": side, "offset_m": if far { max_m[a] } else { min_m[a] }})
            })
            .collect();
        json!({"room": {"min_m": min_m, "max_m": max_m, "boundaries": boundaries}})
    }

    #[test]
    fn a_boundary_3_cm_off_is_3_cm_off_and_fails_a_2_cm_tolerance() {
        let result = room([-1.0, -2.0, -1.5], [3.03, 2.0, 1.0]);
        let errors = boundary_errors(&result, &truth());
        for (side, e) in &errors {
            let want = if *side == "+x" { 0.03 } else { 0.0 };
            assert!(e.is_some_and(|e| (e - want).abs() < 1e-12), "{side}: {e:?}");
        }
        assert_boundaries_within(&result, &truth(), 0.031, "3 cm off");
        let failed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            assert_boundaries_within(&result, &truth(), 0.02, "3 cm off");
        }));
        assert!(failed.is_err(), "a boundary 3 cm off passed a 2 cm tolerance");
    }

    #[test]
    fn a_missing_boundary_or_one_whose_room_corner_disagrees_fails() {
        let mut result = room([-1.0, -2.0, -1.5], [3.0, 2.0, 1.0]);
        let boundaries = result["room"]["boundaries"].as_array_mut().expect("a list");
        boundaries.retain(|b| b["side"] != "-z");
        let errors = boundary_errors(&result, &truth());
        assert_eq!(errors[4], ("-z", None));
        assert!(
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                assert_boundaries_within(&result, &truth(), 1.0, "")
            }))
            .is_err()
        );
        // The side's offset right but the room's corner 5 cm off: the corner counts.
        let mut result = room([-1.0, -2.0, -1.5], [3.0, 2.0, 1.0]);
        result["room"]["max_m"][1] = json!(2.05);
        let e = boundary_errors(&result, &truth())[3].1.expect("+y");
        assert!((e - 0.05).abs() < 1e-12, "{e}");
        let size = size_relative_errors(&result, &truth());
        assert!((size[1] - 0.05 / 4.0).abs() < 1e-12 && size[0] == 0.0, "{size:?}");
    }

    #[test]
    fn a_cuboid_2_cm_too_tall_overlaps_its_box_by_0_975() {
        // The table is 1 × 0.5 × 0.8 m; a cuboid 2 cm taller holds it whole: IoU 0.8 / 0.82.
        let result = json!({"cuboids": [
            {"min_m": [2.0, 1.0, 0.0], "max_m": [2.5, 1.5, 0.5]},
            {"min_m": [0.0, 0.0, -1.5], "max_m": [1.0, 0.5, -0.68]}]});
        let m = &best_cuboids(&result, &truth())[0];
        assert_eq!(m.cuboid, Some(1));
        assert!((m.iou - 0.8 / 0.82).abs() < 1e-12, "{m:?}");
        assert!((m.max_face_error_m.expect("matched") - 0.02).abs() < 1e-12, "{m:?}");
        assert_eq!(m.label.as_deref(), Some("table"));
        let none = best_cuboids(&json!({"cuboids": []}), &truth());
        assert_eq!((none[0].cuboid, none[0].iou), (None, 0.0));
    }

    #[test]
    fn a_reflector_from_no_true_surface_is_a_phantom() {
        // Loudspeaker at (1, 0, 0): its image in the +x wall (x = 3) is at (5, 0, 0), azimuth
        // 90°, and in the +y wall (y = 2) at (1, 4, 0), azimuth atan2(1, 4) = 14.04°.
        let truth = truth();
        let source = [1.0, 0.0, 0.0];
        let images = truth_images(&truth, source);
        assert_eq!(images.len(), 12);
        assert!(images.contains(&("+x".to_owned(), [5.0, 0.0, 0.0])), "{images:?}");
        let az_y = 1.0_f64.atan2(4.0).to_degrees();
        let result = json!({"reflectors": [
            {"accepted": true, "image_source_m": [5.02, 0.0, 0.0], "azimuth_deg": 91.5},
            {"accepted": true, "image_source_m": [1.0, 4.0, 0.05], "azimuth_deg": az_y - 0.5 + 360.0},
            {"accepted": true, "image_source_m": [0.0, 0.0, 7.0], "azimuth_deg": 0.0},
            {"accepted": false, "image_source_m": [9.0, 9.0, 9.0], "azimuth_deg": 0.0}]});
        let v = judge_reflectors(&result, &truth, source, 0.10);
        assert_eq!((v.accepted, v.phantoms.clone()), (3, vec![2]), "{v:?}");
        assert!((v.max_azimuth_error_deg.expect("matched") - 1.5).abs() < 1e-9, "{v:?}");
    }

    #[test]
    fn a_point_5_mm_off_a_missed_vertex_and_a_spurious_point() {
        let result = json!({"points": [
            {"position_m": [0.105, 0.0, 0.0]},
            {"position_m": [0.0, 0.0, 0.003]},
            {"position_m": [0.5, 0.5, 0.5]}]});
        let v = judge_points(&result, &truth(), 0.03);
        assert_eq!((v.matched, v.missed), (2, 1), "{v:?}");
        assert!((v.errors_m[0].expect("matched") - 0.003).abs() < 1e-12, "{v:?}");
        assert!((v.errors_m[1].expect("matched") - 0.005).abs() < 1e-12, "{v:?}");
        assert_eq!(v.errors_m[2], None);
        let rmse = ((0.003_f64.powi(2) + 0.005_f64.powi(2)) / 2.0).sqrt();
        assert!((v.rmse_m.expect("rmse") - rmse).abs() < 1e-12);
        // One estimate between two truth points serves only the nearer one.
        let m = match_points(&[[0.0; 3], [0.01, 0.0, 0.0]], &[[0.004, 0.0, 0.0]], 0.03);
        assert_eq!(m.iter().filter(|x| x.is_some()).count(), 1, "{m:?}");
        assert_eq!(m[0].map(|x| x.0), Some(0));
    }
}
