//! The vision half of the `room` kind end to end through the API: the small textured room of
//! `examples/room-vision-small` rendered by our ray tracer (768×384, baseline 0.2 m, camera
//! yawed 20° and tilted), uploaded as `top` + `bottom` with a vision-only manifest,
//! reconstructed, and checked against its truth (errors worked out here from `truth.json`, see
//! `oracle`); the model checked by the Khronos validator.

use serde_json::Value;

use avrecon::synth::room_audio::RoomAudioScene;
use avrecon::synth::room_files;

use super::oracle::{SIDES, assert_boundaries_within, best_cuboids, size_relative_errors};
use super::support::{
    TestApp, floor_plan_pixels, form, glb_node_names, room_boundary, validate_glb,
};

fn file<'f>(files: &'f [(String, Vec<u8>)], name: &str) -> &'f [u8] {
    files.iter().find(|(n, _)| n == name).map(|(_, b)| b.as_slice()).expect(name)
}

/// The scene of `examples/{name}`.
fn example(name: &str) -> RoomAudioScene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("examples/{name}/scene.json"));
    let text = std::fs::read_to_string(&path).expect("example scene");
    serde_json::from_str(&text).expect("scene parses")
}

/// The scene of `examples/room-vision-small`.
fn small_room() -> RoomAudioScene {
    example("room-vision-small")
}

#[tokio::test]
async fn a_rendered_stereo_pair_gives_the_room_and_its_boxes() {
    let scene = small_room();
    let files = room_files(&scene).expect("renders");
    let mut manifest: Value = serde_json::from_slice(file(&files, "manifest.json")).expect("json");
    assert!(manifest["audio"].is_object() && manifest["vision"]["baseline_m"] == 0.2);
    manifest.as_object_mut().expect("object").remove("audio");
    let truth: Value = serde_json::from_slice(file(&files, "truth.json")).expect("truth");

    let app = TestApp::spawn(0).await;
    let parts = [
        ("top", file(&files, "top.png").to_vec()),
        ("bottom", file(&files, "bottom.png").to_vec()),
    ];
    let (id, result) =
        app.succeeded_result(form(&manifest.to_string(), &parts), "RoomResult").await;
    for stage in
        ["decode", "align", "stereo", "depth", "segment", "planes", "cuboids", "labels", "export"]
    {
        assert!(result["timings_ms"][stage].is_u64(), "stage {stage} timed: {result}");
    }
    assert_eq!(result["frame"]["origin"], "top_camera");
    assert_eq!(result["sensors"]["top_camera_m"], serde_json::json!([0.0, 0.0, 0.0]));
    let bottom_z = result["sensors"]["bottom_camera_m"][2].as_f64().expect("bottom camera");
    assert!((bottom_z + 0.2).abs() < 0.01, "bottom camera 0.2 m below: {bottom_z}");

    eprintln!("room-vision-small: vision: {}", result["vision"]);
    // Tolerances: issue 5 point 9's — 5 cm up to 4 m (2 % beyond) per textured boundary, 3 %
    // on the room size and 10 cm per textured box — held at this small test size (768×384,
    // 0.47°/pixel); the measured values are beside the constants below.
    assert_boundaries_within(&result, &truth, BOUNDARY_TOLERANCE_M, "room-vision-small");
    for side in SIDES {
        assert_eq!(room_boundary(&result, side)["sources"][0], "vision");
    }
    // No wall of this textured room is taken for a window or a mirror.
    assert_eq!(result["vision"]["seen_through"], serde_json::json!([]), "{}", result["vision"]);
    let size = size_relative_errors(&result, &truth);
    assert!(size.iter().all(|e| *e <= SIZE_TOLERANCE), "size relative errors {size:?}");
    let boxes = best_cuboids(&result, &truth);
    eprintln!("room-vision-small: per truth box {boxes:?}");
    for label in ["table", "cabinet"] {
        let b = boxes.iter().find(|b| b.label.as_deref() == Some(label)).expect("box in the truth");
        assert!(b.iou >= BOX_MIN_IOU, "{label}: {b:?}");
        assert!(b.max_face_error_m.is_some_and(|e| e <= BOX_FACE_TOLERANCE_M), "{label}: {b:?}");
    }
    let elements = result["elements"].as_array().expect("elements");
    let planes = result["planes"].as_array().map_or(0, Vec::len);
    let cuboids = result["cuboids"].as_array().map_or(0, Vec::len);
    assert_eq!(elements.len(), planes + cuboids);

    let artifacts = app.get_json(&format!("/v1/jobs/{id}/artifacts")).await;
    let names: Vec<&str> =
        artifacts.as_array().expect("list").iter().filter_map(|a| a["name"].as_str()).collect();
    for name in [
        "aligned_top.png",
        "aligned_bottom.png",
        "cube_faces_top.png",
        "disparity.png",
        "depth_mm.png",
        "points.ply",
        "segmentation.png",
        "model.glb",
        "result.json",
        "floor_plan.png",
    ] {
        assert!(names.contains(&name), "{name} in {names:?}");
    }
    assert!(floor_plan_pixels(&app, &id, [34, 139, 34]).await > 100, "seen walls drawn green");
    let glb =
        app.get(&format!("/v1/jobs/{id}/model.glb")).await.bytes().await.expect("glb").to_vec();
    let nodes = glb_node_names(&glb);
    for name in [
        "boundary:-x",
        "boundary:+z",
        "plane:0",
        "cuboid:0",
        "sensor:top_camera",
        "sensor:bottom_camera",
    ] {
        assert!(nodes.iter().any(|n| n == name), "{name} in {nodes:?}");
    }
    if let Some(report) = validate_glb(&glb) {
        assert_eq!(report["numErrors"], 0, "{report}");
    }
    app.stop().await;
}

/// Issue 5 point 9's failure modes, vision alone: a featureless −y wall leaves vision nothing
/// to match but the light's fall-off, so no plane bounds its side: it is placed where the floor
/// and ceiling planes reach (2.1 cm off) and reported `flat` with a confidence under
/// [`FEATURELESS_MAX_CONFIDENCE`] (measured 0.04), never hidden; a glass +y wall shows the outdoors 3 m beyond it, which vision keeps as
/// the side but reports as seen through (floor and ceiling end at the glass), `glass`, with a
/// quarter of the confidence.
#[tokio::test]
async fn a_featureless_or_glass_wall_is_reported_with_low_confidence() {
    use avrecon::synth::room_vision::Material;
    let app = TestApp::spawn(0).await;
    for (material, name) in [(Material::Featureless, "flat"), (Material::Glass, "glass")] {
        let mut scene = small_room();
        let materials = scene.room.materials.as_mut().expect("the example names its materials");
        if material == Material::Featureless {
            materials.neg_y = material;
        } else {
            materials.pos_y = material;
        }
        let side = if material == Material::Featureless { "-y" } else { "+y" };
        let files = room_files(&scene).expect("renders");
        let mut manifest: Value =
            serde_json::from_slice(file(&files, "manifest.json")).expect("json");
        manifest.as_object_mut().expect("object").remove("audio");
        let parts = [
            ("top", file(&files, "top.png").to_vec()),
            ("bottom", file(&files, "bottom.png").to_vec()),
        ];
        let (_, result) =
            app.succeeded_result(form(&manifest.to_string(), &parts), "RoomResult").await;
        let boundary = room_boundary(&result, side);
        eprintln!("{name} {side}: {boundary}; seen through {}", result["vision"]["seen_through"]);
        let materials = boundary["materials"].as_array().expect("materials");
        assert!(materials.iter().any(|m| m == name), "{side}: {boundary}");
        let confidence = boundary["confidence"].as_f64().expect("confidence");
        assert!(confidence <= FEATURELESS_MAX_CONFIDENCE, "{side}: {boundary}");
        for other in ["-x", "+x", "-z", "+z"] {
            let c = room_boundary(&result, other)["confidence"].as_f64();
            assert!(c.is_some_and(|c| c > 0.9), "{other}: {}", result["room"]["boundaries"]);
        }
    }
    app.stop().await;
}

/// Highest confidence a featureless or seen-through wall may be reported with.
const FEATURELESS_MAX_CONFIDENCE: f64 = 0.3;

/// Worst boundary error allowed at 768×384 (the 5 cm up to 4 m); measured ≤ 1.1 mm for
/// the walls at 2.0–2.9 m, 1.6 mm (floor, 1.5 m) and 1.0 mm (ceiling, 1.3 m) since matching moved
/// into the rig frame. Matched in the room frame with the rig tilted 2°, floor and ceiling were
/// 6 and 10 cm off: the columns of the room-aligned pair are not its epipolar lines then.
const BOUNDARY_TOLERANCE_M: f64 = 0.05;
/// Worst relative room-size error allowed (the 3 %); measured ≤ 0.09 %.
const SIZE_TOLERANCE: f64 = 0.03;
/// Least overlap of each textured box's best cuboid with the true box, and its worst face
/// error (the 10 cm); measured IoU 0.83 / 0.85, worst faces 7.2 / 6.7 cm (table,
/// cabinet).
const BOX_MIN_IOU: f64 = 0.6;
const BOX_FACE_TOLERANCE_M: f64 = 0.10;

/// Render `scene`, submit it with both halves (top, bottom, rir), and return the result of the
/// succeeded job, the truth and the model's node names.
async fn combined_result(app: &TestApp, scene: &RoomAudioScene) -> (Value, Value, Vec<String>) {
    let files = room_files(scene).expect("renders");
    let manifest = String::from_utf8_lossy(file(&files, "manifest.json")).into_owned();
    let truth: Value = serde_json::from_slice(file(&files, "truth.json")).expect("truth");
    let parts = [
        ("top", file(&files, "top.png").to_vec()),
        ("bottom", file(&files, "bottom.png").to_vec()),
        ("rir", file(&files, "rir.wav").to_vec()),
    ];
    let (id, result) = app.succeeded_result(form(&manifest, &parts), "RoomResult").await;
    // Walls both halves measured are purple on the floor plan.
    assert!(floor_plan_pixels(app, &id, [128, 48, 160]).await > 100, "fused walls drawn");
    let glb = app.get(&format!("/v1/jobs/{id}/model.glb")).await.bytes().await.expect("glb");
    if let Some(report) = validate_glb(&glb) {
        assert_eq!(report["numErrors"], 0, "{report}");
    }
    (result, truth, glb_node_names(&glb))
}

/// Issue 6 (fusion, first part): both halves of the small room together. Every boundary is
/// within 5 cm of the truth (both halves place them to millimetres here; where they disagree the
/// fusion says why), each names the sensors that found it, and the evaluation carries
/// the paper's Table 3 layout. With the +x wall a mirror, the camera sees a virtual room behind
/// it: the fused side is marked glossy and shiny, stays where sound found it, and no plane or
/// cuboid is left behind it. With the +y wall glass, the camera sees the outdoors through it
/// while sound bounces off: the side is marked glass, and nothing seen outside is kept.
#[tokio::test]
async fn sound_and_vision_fuse_into_one_room_and_a_mirror_is_found() {
    use avrecon::synth::room_vision::Material;
    let scene = small_room();
    let app = TestApp::spawn(0).await;

    let mut mirrored = scene.clone();
    let materials = mirrored.room.materials.as_mut().expect("the example names its materials");
    materials.pos_x = Material::Mirror;
    let mut glazed = scene.clone();
    let materials = glazed.room.materials.as_mut().expect("the example names its materials");
    materials.pos_y = Material::Glass;
    for (what, scene) in [("textured", &scene), ("mirror on +x", &mirrored), ("glass +y", &glazed)]
    {
        let (result, truth, _) = combined_result(&app, scene).await;
        eprintln!("{what}: fusion {}", result["fusion"]);
        eprintln!("{what}: seen through {}", result["vision"]["seen_through"]);
        assert_boundaries_within(&result, &truth, 0.05, what);
        for side in SIDES {
            let sources = room_boundary(&result, side)["sources"].as_array().expect("sources");
            assert!(!sources.is_empty(), "{what} {side}: measured by neither");
            if side != "+y" {
                let mats = &room_boundary(&result, side)["materials"];
                let glass = mats.as_array().is_some_and(|m| m.iter().any(|v| v == "glass"));
                assert!(!glass, "{what}: no glass on {side}: {mats}");
            }
        }
        // The cabinet stands against the −x wall and shadows its echo: sound's farthest −x
        // plane is the cabinet's front, which vision sees there too, so vision's wall stands.
        let fusion = &result["fusion"]["sides"];
        assert_eq!(fusion["-x"]["outcome"], "audio_object", "{fusion}");
        // ...and that echo's plane merged with the cabinet's front: its cuboid is seen and heard.
        let boxes = best_cuboids(&result, &truth);
        let cabinet = boxes.iter().find(|b| b.label.as_deref() == Some("cabinet"));
        let k = cabinet.and_then(|b| b.cuboid).expect("the cabinet's cuboid");
        let cuboid = &result["cuboids"][k];
        assert_eq!(cuboid["sources"], serde_json::json!(["audio", "vision"]), "{what}: {cuboid}");
        for side in ["-y", "-z"] {
            assert_eq!(fusion[side]["outcome"], "agree", "{side}: {fusion}");
        }
        // The floor is fused from both (Table 3's "A+V").
        let floor = &fusion["-z"]["sources"];
        assert_eq!(floor, &serde_json::json!(["audio", "vision"]), "{what}: {fusion}");
        let (min, max) = (&truth["room"]["min_m"], &truth["room"]["max_m"]);
        let inside = |p: &Value| {
            (0..3).all(|a| {
                let v = p[a].as_f64().expect("coordinate");
                v >= min[a].as_f64().expect("min") - 0.1 && v <= max[a].as_f64().expect("max") + 0.1
            })
        };
        for c in result["cuboids"].as_array().expect("cuboids") {
            assert!(inside(&c["min_m"]) && inside(&c["max_m"]), "{what}: phantom cuboid {c}");
        }
        for p in result["planes"].as_array().expect("planes") {
            assert!(inside(&p["bounds_min_m"]) && inside(&p["bounds_max_m"]), "{what}: {p}");
        }
        let glass_y = scene.room.materials.as_ref().is_some_and(|m| m.pos_y == Material::Glass);
        let mats = &room_boundary(&result, "+y")["materials"];
        let is_glass = mats.as_array().is_some_and(|m| m.iter().any(|v| v == "glass"));
        assert_eq!(is_glass, glass_y, "{what}: +y {mats}, {}", result["fusion"]);
        // Vision alone already reports the glass wall, from the floor and ceiling ending 3 m
        // short of the outdoors it sees: kept, with a quarter of the confidence.
        let seen_through = result["vision"]["seen_through"].as_array().expect("seen through");
        let glass_seen = seen_through.iter().any(|t| t["side"] == "+y" && t["kind"] == "glass");
        assert_eq!(glass_seen, glass_y, "{what}: {seen_through:?}");
        let want = if glass_y { "glass" } else { "agree" };
        assert_eq!(result["fusion"]["sides"]["+y"]["outcome"], want, "{}", result["fusion"]);
        if scene.room.materials.as_ref().is_some_and(|m| m.pos_x == Material::Mirror) {
            let mats = &room_boundary(&result, "+x")["materials"];
            assert!(mats.as_array().is_some_and(|m| m.iter().any(|v| v == "glossy")), "{mats}");
            assert_eq!(
                result["fusion"]["sides"]["+x"]["outcome"], "mirror",
                "{}",
                result["fusion"]
            );
        } else {
            assert_eq!(result["fusion"]["sides"]["+x"]["outcome"], "agree", "{}", result["fusion"]);
        }
    }
    app.stop().await;
}

/// Issue 6 point 6: the paper's UR2 room seen and heard (`examples/room-av-ur2`, rendered here
/// at 1024×512 instead of 2048×1024), with a glass right wall (+x), a featureless rear wall (−y)
/// behind a cabinet, a mirror panel on the front wall and a glass table. Vision alone puts +x
/// at the outdoors 3 m beyond the glass and −y at the cabinet's front; fused, all six
/// boundaries are within 5 cm (measured ≤ 1 cm: the mirror panel's face is 1 cm in front of
/// the +y wall), +x is glass, −y comes from sound, nothing seen through the glass or in the
/// mirror is left outside the room, every boundary, plane and cuboid names its sources and a
/// confidence, and each reflection point became a plane over its segment or a 50 cm patch.
#[tokio::test]
async fn the_papers_ur2_room_fuses_through_its_glass_and_featureless_walls() {
    let mut scene = example("room-av-ur2");
    let camera = &mut scene.vision.as_mut().expect("a vision block").camera;
    (camera.width, camera.height) = (1024, 512);
    let app = TestApp::spawn(0).await;
    let (result, truth, nodes) = combined_result(&app, &scene).await;
    let fusion = &result["fusion"];
    // The model: room, objects, planes, reflectors and sensors.
    for name in ["boundary:+x", "plane:0", "cuboid:0", "reflector:0", "sensor:top_camera"] {
        assert!(nodes.iter().any(|n| n == name), "{name} in {nodes:?}");
    }
    for name in ["sensor:array", "sensor:source", "sensor:bottom_camera"] {
        assert!(nodes.iter().any(|n| n == name), "{name} in {nodes:?}");
    }
    eprintln!("UR2: fusion {fusion}");
    eprintln!("UR2: seen through {}", result["vision"]["seen_through"]);
    // Each boundary's fused value (Table 3's fused rows) within 5 cm.
    assert_boundaries_within(&result, &truth, 0.05, "UR2 seen and heard");
    for side in SIDES {
        let boundary = room_boundary(&result, side);
        assert!(!boundary["sources"].as_array().expect("sources").is_empty(), "{side}");
        assert!(boundary["confidence"].as_f64().is_some_and(|c| (0.0..=1.0).contains(&c)));
    }
    assert_eq!(fusion["sides"]["+x"]["outcome"], "glass", "{fusion}");
    let seen_through = &result["vision"]["seen_through"];
    assert_eq!(seen_through[0]["side"], "+x", "vision alone flags the glass: {seen_through}");
    let mats = &room_boundary(&result, "+x")["materials"];
    assert!(mats.as_array().is_some_and(|m| m.iter().any(|v| v == "glass")), "{mats}");
    // Vision's own −y is the cabinet's front (the wall behind it has no texture to match).
    let minus_y = &fusion["sides"]["-y"];
    assert!(minus_y["sources"].as_array().is_some_and(|s| s.iter().any(|v| v == "audio")));
    let (min, max) = (&truth["room"]["min_m"], &truth["room"]["max_m"]);
    let inside = |p: &Value| {
        (0..3).all(|a| {
            let v = p[a].as_f64().expect("coordinate");
            v >= min[a].as_f64().expect("min") - 0.1 && v <= max[a].as_f64().expect("max") + 0.1
        })
    };
    assert!(fusion["dropped_behind_boundaries"].as_u64().is_some_and(|n| n > 0), "{fusion}");
    let sourced = |v: &Value| {
        v["sources"].as_array().is_some_and(|s| !s.is_empty())
            && v["confidence"].as_f64().is_some_and(|c| (0.0..=1.0).contains(&c))
    };
    for c in result["cuboids"].as_array().expect("cuboids") {
        assert!(inside(&c["min_m"]) && inside(&c["max_m"]), "phantom cuboid {c}");
        assert!(sourced(c), "{c}");
    }
    let planes = result["planes"].as_array().expect("planes");
    for p in planes {
        assert!(inside(&p["bounds_min_m"]) && inside(&p["bounds_max_m"]), "{p}");
        assert!(sourced(p), "{p}");
    }
    // Every accepted reflection point became a plane, and the walls' merged with vision's.
    let points = fusion["reflection_points"].as_array().expect("reflection points");
    let accepted = result["reflectors"].as_array().expect("reflectors");
    let accepted = accepted.iter().filter(|r| r["accepted"] == true).count();
    assert_eq!(points.len(), accepted, "{fusion}");
    for extent in ["segment", "patch"] {
        assert!(points.iter().any(|p| p["extent"] == extent), "no {extent}: {fusion}");
    }
    let merged = planes.iter().filter(|p| p["sources"] == serde_json::json!(["audio", "vision"]));
    assert!(merged.count() >= 3, "walls seen and heard: {planes:?}");
    // Each sofa's top seen within 5 cm: the top face of the cuboid that overlaps it most (by at
    // least Table 3's 0.1).
    let boxes = best_cuboids(&result, &truth);
    let sofas: Vec<_> = boxes.iter().filter(|b| b.label.as_deref() == Some("sofa")).collect();
    assert_eq!(sofas.len(), 2, "{boxes:?}");
    for sofa in sofas {
        let top = sofa.face_errors_m.map(|f| f[2][1]);
        assert!(sofa.iou >= 0.1 && top.is_some_and(|e| e <= 0.05), "sofa top: {sofa:?}");
    }
    app.stop().await;
}

/// Issue 6 point 1: the array and the loudspeaker placed from pixels of the top image. With
/// `draw_sensors` the small room's cameras see the array (a 22 cm plate) and the loudspeaker (a
/// 15 cm cube), and `synth room` writes `array_pixel` and `source_pixel` (their centres
/// projected into the top image) instead of positions; the job reads each position from the
/// depth there — the near face of the sensor, as the paper did (its errors 5–17 cm). Both come
/// out within [`SENSOR_TOLERANCE_M`], and the fused room within [`PIXEL_BOUNDARY_TOLERANCE_M`]
/// (sound's walls move with the sensors' errors).
#[tokio::test]
async fn the_array_and_loudspeaker_are_placed_from_their_pixels() {
    let mut scene = small_room();
    scene.vision.as_mut().expect("a vision block").draw_sensors = true;
    let files = room_files(&scene).expect("renders");
    let manifest: Value = serde_json::from_slice(file(&files, "manifest.json")).expect("json");
    let audio = &manifest["audio"];
    assert!(audio["array_pixel"].is_array() && audio["array_position_m"].is_null(), "{audio}");
    assert!(audio["source_pixel"].is_array() && audio["source_position_m"].is_null(), "{audio}");
    let app = TestApp::spawn(0).await;
    let (result, truth, _) = combined_result(&app, &scene).await;
    let sensors = &result["sensors"];
    eprintln!("sensors {sensors}\ntruth {truth}\nfusion {}", result["fusion"]);
    for (found, want) in [("array_centre_m", "array_centre_m"), ("source_m", "source_m")] {
        let error = (0..3)
            .map(|a| {
                let d = sensors[found][a].as_f64().expect("found")
                    - truth[want][a].as_f64().expect("truth");
                d * d
            })
            .sum::<f64>()
            .sqrt();
        eprintln!("{found}: {error:.3} m off");
        assert!(error <= SENSOR_TOLERANCE_M, "{found}: {} vs {}", sensors[found], truth[want]);
    }
    assert_boundaries_within(&result, &truth, PIXEL_BOUNDARY_TOLERANCE_M, "sensors from pixels");
    app.stop().await;
}

/// A sensor placed from its pixel lands on its near face: half the loudspeaker cube plus the
/// depth error (measured: array 2 mm, loudspeaker 7.4 cm).
const SENSOR_TOLERANCE_M: f64 = 0.10;
/// The fused room's tolerance when the sensors come from pixels: the 5 cm (measured
/// ≤ 3.4 cm, ±y, where the loudspeaker's 7 cm error along y moves sound's walls).
const PIXEL_BOUNDARY_TOLERANCE_M: f64 = 0.05;

/// Issue 22 point 4: the real pairs of `../shared/data/stereo360/` (no truth): every number of
/// the result is finite, every measured side of the room lies 0.5–20 m across, no plane or
/// cuboid lies beyond 20 m of the camera, and the floor plan shows the walls seen.
#[tokio::test]
async fn real_stereo_pairs_give_finite_plausible_rooms() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/stereo360");
    if !dir.join("room_top.png").exists() {
        eprintln!("skipped: {} not found", dir.display());
        return;
    }
    let app = TestApp::spawn(0).await;
    let manifest = serde_json::json!({"kind": "room", "vision": {"baseline_m": 0.2}}).to_string();
    for name in ["room", "hall"] {
        let read =
            |half: &str| std::fs::read(dir.join(format!("{name}_{half}.png"))).expect("pair");
        let parts = [("top", read("top")), ("bottom", read("bottom"))];
        let (id, result) = app.succeeded_result(form(&manifest, &parts), "RoomResult").await;
        fn finite(v: &Value, at: &str, name: &str) {
            match v {
                Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{name} {at}"),
                Value::Array(a) => {
                    a.iter().enumerate().for_each(|(i, x)| finite(x, &format!("{at}/{i}"), name))
                }
                Value::Object(o) => {
                    o.iter().for_each(|(k, x)| finite(x, &format!("{at}/{k}"), name))
                }
                _ => {}
            }
        }
        finite(&result, "", name);
        for size in
            result["room"]["size_m"].as_array().expect("size").iter().filter_map(Value::as_f64)
        {
            assert!(
                (0.5..=20.0).contains(&size),
                "{name}: a side {size} m across: {}",
                result["room"]
            );
        }
        for plane in result["planes"].as_array().expect("planes") {
            let offset = plane["offset_m"].as_f64().expect("offset").abs();
            assert!(offset <= 20.0, "{name}: plane {} at {offset} m", plane["id"]);
        }
        for cuboid in result["cuboids"].as_array().expect("cuboids") {
            for k in ["min_m", "max_m"] {
                let far = cuboid[k]
                    .as_array()
                    .expect("corner")
                    .iter()
                    .filter_map(Value::as_f64)
                    .map(f64::abs);
                assert!(far.fold(0.0, f64::max) <= 20.0, "{name}: cuboid {cuboid}");
            }
        }
        assert!(floor_plan_pixels(&app, &id, [34, 139, 34]).await > 100, "{name}: walls drawn");
    }
    app.stop().await;
}

/// Blender Cycles renders (`tests/fixtures/blender`, independent of our renderer) of rooms
/// with white ceilings, glass walls and sky behind them, where the matcher once found noise at
/// a fraction of a row of disparity and reported walls 25–300 m away: no boundary, plane or
/// cuboid may lie beyond the farthest range the pair resolves (a disparity of 2.5 rows at a
/// noise of 0.25 rows, from the manifest's baseline and the image height alone), a side with no
/// number says why, and every side it does give is within 0.5 m of the truth.
#[tokio::test]
async fn blender_renders_report_nothing_beyond_the_reliable_range() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/blender");
    let app = TestApp::spawn(0).await;
    // Seeds whose vision result once held sides 25–300 m away (3, 13, 15) and two that held none.
    for seed in [3, 13, 15, 8, 16] {
        let scene = dir.join(format!("seed{seed:03}-1024"));
        let read = |name: &str| std::fs::read(scene.join(name)).expect("committed render");
        let manifest: Value = serde_json::from_slice(&read("manifest.json")).expect("manifest");
        let truth = &manifest["truth"]["room"];
        let baseline_m = manifest["vision"]["baseline_m"].as_f64().expect("baseline");
        let top = read("top.png");
        let height = image::load_from_memory(&top).expect("png").height() as f64;
        let reach_m = baseline_m / (2.5 * std::f64::consts::PI / height);
        let parts = [("top", top), ("bottom", read("bottom.png"))];
        let (_, result) =
            app.succeeded_result(form(&manifest.to_string(), &parts), "RoomResult").await;
        let within = |v: &Value, what: &str| {
            for x in v.as_array().expect("a point").iter().filter_map(Value::as_f64) {
                assert!(x.abs() <= reach_m, "seed {seed}: {what} at {x} m beyond {reach_m} m");
            }
        };
        let reported = result["vision"]["reliable_range_m"].as_f64().expect("reliable range");
        assert!((reported - reach_m).abs() < 1e-6 * reach_m, "seed {seed}: {reported}");
        for (k, side) in ["-x", "+x", "-y", "+y", "-z", "+z"].iter().enumerate() {
            let boundary = room_boundary(&result, side);
            let true_m = truth[if k % 2 == 0 { "min_m" } else { "max_m" }][k / 2].as_f64();
            match boundary["offset_m"].as_f64() {
                Some(at) => {
                    assert!(at.abs() <= reach_m, "seed {seed} {side}: {boundary}");
                    let error = (at - true_m.expect("truth")).abs();
                    assert!(error <= 0.5, "seed {seed} {side}: {error} m off: {boundary}");
                }
                None => {
                    let reason = boundary["reason"].as_str().unwrap_or("");
                    assert!(reason.starts_with("no-"), "seed {seed} {side}: {boundary}");
                }
            }
        }
        for plane in result["planes"].as_array().expect("planes") {
            within(&plane["bounds_min_m"], "a plane");
            within(&plane["bounds_max_m"], "a plane");
        }
        for cuboid in result["cuboids"].as_array().expect("cuboids") {
            within(&cuboid["min_m"], "a cuboid");
            within(&cuboid["max_m"], "a cuboid");
        }
    }
    app.stop().await;
}
