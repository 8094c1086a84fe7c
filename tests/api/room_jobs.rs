//! The audio-only `room` kind end to end through the API: the paper's UR2 room rendered by our
//! image-source simulator (`examples/room-audio-ur2`), uploaded, reconstructed and checked
//! against its truth (errors worked out here from `truth.json`, see `oracle`); its model
//! checked by the Khronos validator.

use serde_json::{Value, json};

use avrecon::synth::room_audio::RoomAudioScene;
use avrecon::synth::room_files;

use super::oracle::{self, SIDES, assert_boundaries_within, judge_reflectors, vec3};
use super::support::{
    TestApp, floor_plan_pixels, form, glb_node_names, room_boundary, validate_glb,
};

fn example(name: &str) -> Vec<(String, Vec<u8>)> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
        .join("scene.json");
    let text = std::fs::read_to_string(&path).expect("example scene");
    let scene: RoomAudioScene = serde_json::from_str(&text).expect("scene parses");
    room_files(&scene).expect("renders")
}

fn file<'f>(files: &'f [(String, Vec<u8>)], name: &str) -> &'f [u8] {
    files.iter().find(|(n, _)| n == name).map(|(_, b)| b.as_slice()).expect(name)
}

#[tokio::test]
async fn the_papers_ur2_room_is_measured_from_its_impulse_responses() {
    let files = example("room-audio-ur2");
    let manifest = String::from_utf8_lossy(file(&files, "manifest.json")).into_owned();
    let truth: Value = serde_json::from_slice(file(&files, "truth.json")).expect("truth");
    let app = TestApp::spawn(0).await;
    let parts = [("rir", file(&files, "rir.wav").to_vec())];
    let (id, result) = app.succeeded_result(form(&manifest, &parts), "RoomResult").await;
    let job = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(job["progress"], 1.0);
    assert!(floor_plan_pixels(&app, &id, [232, 120, 20]).await > 100, "heard walls drawn orange");
    for stage in ["read_audio", "preprocess", "beamform", "peaks", "reflectors", "export"] {
        assert!(result["timings_ms"][stage].is_u64(), "stage {stage} timed: {result}");
    }
    // Tolerance: every boundary within 1 cm of the truth (measured: ≤ 1 mm on this scene; issue
    // 4 asks 2 cm). The floor here comes from array_height_m: the table shadows the floor's
    // first-order reflection at every mic.
    assert_boundaries_within(&result, &truth, 0.01, "UR2, audio only");
    for side in SIDES {
        let boundary = room_boundary(&result, side);
        if side == "-z" {
            // Placed from array_height_m: no sensor measured it, and the result says so.
            assert_eq!(boundary["sources"], json!([]), "{boundary}");
            assert_eq!(boundary["placed_from"], "array_height_m", "{boundary}");
        } else {
            assert_eq!(boundary["sources"], json!(["audio"]), "{boundary}");
        }
    }
    // No phantom boundary: every plane of the result is one of the six walls.
    let planes = result["planes"].as_array().expect("planes");
    assert_eq!(planes.iter().filter(|p| p["role"] == "boundary").count(), 6, "{planes:?}");
    assert_eq!(result["elements"].as_array().map(Vec::len), Some(planes.len()));
    // Higher-order echoes are reported, not built.
    let reflectors = result["reflectors"].as_array().expect("reflectors");
    assert!(reflectors.iter().any(|r| r["reason"] == "second_order"), "{reflectors:?}");
    let artifacts = app.get_json(&format!("/v1/jobs/{id}/artifacts")).await;
    let names: Vec<&str> =
        artifacts.as_array().expect("list").iter().filter_map(|a| a["name"].as_str()).collect();
    for name in ["energy_azimuth_time.png", "elevation_profiles.json", "model.glb", "result.json"] {
        assert!(names.contains(&name), "{names:?}");
    }
    let glb =
        app.get(&format!("/v1/jobs/{id}/model.glb")).await.bytes().await.expect("glb").to_vec();
    let nodes = glb_node_names(&glb);
    for name in ["boundary:-x", "boundary:+z", "sensor:array", "sensor:source", "reflector:0"] {
        assert!(nodes.iter().any(|n| n == name), "{name} in {nodes:?}");
    }
    if let Some(report) = validate_glb(&glb) {
        assert_eq!(report["numErrors"], 0, "{report}");
    }
    app.stop().await;
}

/// Submit `parts` with `manifest`, drain, and return the result of the succeeded job.
async fn result_of(app: &TestApp, manifest: &str, parts: &[(&str, Vec<u8>)]) -> Value {
    app.succeeded_result(form(manifest, parts), "RoomResult").await.1
}

/// The accepted reflectors of `result` that no true surface explains (their image source over
/// 10 cm from every first-order image of the truth's loudspeaker), and the largest azimuth error
/// of the others.
fn reflector_verdict(result: &Value, truth: &Value) -> oracle::ReflectorVerdict {
    judge_reflectors(result, truth, vec3(&truth["source_m"]), PHANTOM_IMAGE_DISTANCE_M)
}

/// An accepted reflector whose image source lies farther than this from every true first-order
/// image is a phantom, metres.
const PHANTOM_IMAGE_DISTANCE_M: f64 = 0.10;

#[tokio::test]
async fn mono_files_and_a_sweep_recording_give_the_same_room() {
    use avrecon::core::formats::wav::{self, SampleFormat};
    use avrecon::synth::room_audio::{SweepRecordingParams, render_sweep_recording};

    let files = example("room-audio-ur2");
    let manifest = String::from_utf8_lossy(file(&files, "manifest.json")).into_owned();
    let truth = oracle::json_file(&files, "truth.json");
    let rir = wav::decode(file(&files, "rir.wav")).expect("wav");
    let fs = rir.info.sample_rate_hz;
    let app = TestApp::spawn(0).await;

    // One mono 64-bit float file per mic, in mic order.
    let mono: Vec<(&str, Vec<u8>)> = rir
        .channels
        .iter()
        .map(|c| {
            (
                "rir",
                wav::encode(std::slice::from_ref(c), fs, SampleFormat::F64, false).expect("wav"),
            )
        })
        .collect();
    let result = result_of(&app, &manifest, &mono).await;
    assert_boundaries_within(&result, &truth, 0.01, "UR2 from mono files");

    // The same room measured with a 0.2 s sweep and deconvolved by the service.
    let params = SweepRecordingParams {
        sweep: avrecon::core::audio::deconvolve::SweepParams {
            duration_s: 0.2,
            ..Default::default()
        },
        ..Default::default()
    };
    let rec = render_sweep_recording(&rir.channels, fs, &params).expect("recording");
    let peak = rec.recording.iter().flatten().fold(0.0_f64, |m, v| m.max(v.abs())).max(1e-12);
    let scaled: Vec<Vec<f64>> =
        rec.recording.iter().map(|c| c.iter().map(|v| v / peak * 0.9).collect()).collect();
    let parts = [
        ("recording", wav::encode(&scaled, fs, SampleFormat::F32, true).expect("wav")),
        (
            "sweep",
            wav::encode(std::slice::from_ref(&rec.sweep), fs, SampleFormat::F32, false)
                .expect("wav"),
        ),
    ];
    let result = result_of(&app, &manifest, &parts).await;
    assert!(result["timings_ms"]["deconvolve"].is_u64(), "{result}");
    assert_boundaries_within(&result, &truth, 0.01, "UR2 from a sweep recording");

    // The same recording with the sweep's band given: Farina's inverse filter.
    let mut farina: Value = serde_json::from_str(&manifest).expect("manifest");
    farina["audio"]["sweep_band_hz"] = json!([params.sweep.start_hz, params.sweep.end_hz]);
    let result = result_of(&app, &farina.to_string(), &parts).await;
    assert_boundaries_within(&result, &truth, 0.01, "UR2 from a sweep recording, Farina");
    let verdict = reflector_verdict(&result, &truth);
    assert!(verdict.phantoms.is_empty(), "phantoms: {verdict:?}\n{}", result["reflectors"]);
    app.stop().await;
}

/// An audio-only job whose array is turned 30° in yaw in the room: with `array_rotation` the
/// directions are turned into the room's axes before the walls are placed, so the box comes out
/// in the room's axes as if the array had been aligned.
#[tokio::test]
async fn a_turned_array_with_its_rotation_gives_the_room_in_the_rooms_axes() {
    use avrecon::synth::room_audio::RotationSpec;
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/room-audio-lr/scene.json");
    let mut scene: RoomAudioScene =
        serde_json::from_str(&std::fs::read_to_string(path).expect("scene")).expect("parses");
    scene.array.rotation = RotationSpec::from_ypr_deg([30.0, 0.0, 0.0]);
    let files = room_files(&scene).expect("renders");
    let manifest = String::from_utf8_lossy(file(&files, "manifest.json")).into_owned();
    let truth = oracle::json_file(&files, "truth.json");
    assert!(manifest.contains("array_rotation"), "{manifest}");
    let app = TestApp::spawn(0).await;
    let result = result_of(&app, &manifest, &[("rir", file(&files, "rir.wav").to_vec())]).await;
    assert_boundaries_within(&result, &truth, 0.02, "LR, array turned 30°");
    let verdict = reflector_verdict(&result, &truth);
    assert!(verdict.phantoms.is_empty(), "phantoms: {verdict:?}\n{}", result["reflectors"]);

    // Without the rotation the walls are seen 30° off the array's axes: not a room.
    let mut unturned: Value = serde_json::from_str(&manifest).expect("manifest");
    unturned["audio"].as_object_mut().expect("audio").remove("array_rotation");
    let result =
        result_of(&app, &unturned.to_string(), &[("rir", file(&files, "rir.wav").to_vec())]).await;
    let found = oracle::boundary_errors(&result, &truth);
    assert!(found.iter().any(|(_, e)| e.is_none()), "all six found unturned: {found:?}");
    app.stop().await;
}

/// The paper's dual circle with its two rings 6 cm apart in height (inner at +3 cm, outer at
/// −3 cm): the same 48 channels, but a 3D array that tells up from down.
fn split_dual_circle() -> Vec<[f64; 3]> {
    let preset = avrecon::kinds::room::manifest::ArraySpec {
        preset: Some(avrecon::kinds::room::manifest::ArrayPreset::DualCircle48),
        positions_m: None,
        frame: Default::default(),
    };
    preset
        .positions_m()
        .into_iter()
        .enumerate()
        .map(|(i, m)| [m[0], m[1], if i < 24 { 0.03 } else { -0.03 }])
        .collect()
}

/// Issue 4 point 9: the paper's four rooms (order 3, 30 dB SNR, diffuse tail), each measured by
/// the planar `dual-circle-48` with `array_height_m` and by a 3D array without it (except in
/// UR2, where the table shadows the floor's first-order echo at every mic, so only the height
/// can place the floor). Tolerances: every boundary within 2 cm (measured ≤ 3.7 mm over six
/// noise seeds), no phantom reflector (an accepted one that no true surface explains), azimuth
/// error of the accepted reflectors ≤ 2° (measured ≤ 1.0°). S1, a 14.6 m × 17.1 m hall, is
/// analysed over 60 ms after the direct sound (`options.audio_window_ms`, which the simulator
/// writes into its manifest): its far walls are 10 m away.
#[tokio::test]
async fn the_papers_four_rooms_are_found_within_2_cm_by_a_planar_and_a_3d_array() {
    use avrecon::synth::room_audio::{PaperRoom, paper_scene};
    let app = TestApp::spawn(0).await;
    let planar = avrecon::kinds::room::manifest::ArraySpec {
        preset: Some(avrecon::kinds::room::manifest::ArrayPreset::DualCircle48),
        positions_m: None,
        frame: Default::default(),
    }
    .positions_m();
    for room in PaperRoom::ALL {
        for (array, mics) in
            [("dual-circle-48", planar.clone()), ("split rings", split_dual_circle())]
        {
            let mut scene = paper_scene(room, mics);
            scene.length_s = 0.1;
            let files = room_files(&scene).expect("renders");
            let mut manifest: Value =
                serde_json::from_slice(file(&files, "manifest.json")).expect("manifest");
            let three_d = array != "dual-circle-48";
            if three_d && room != PaperRoom::Ur2 {
                manifest["audio"].as_object_mut().expect("audio").remove("array_height_m");
            }
            // The simulator asks for a longer window where the hall needs it.
            let window = manifest["options"]["audio_window_ms"].as_f64();
            assert_eq!(window.is_some(), room == PaperRoom::S1, "{manifest}");
            let result = result_of(
                &app,
                &manifest.to_string(),
                &[("rir", file(&files, "rir.wav").to_vec())],
            )
            .await;
            let truth = oracle::json_file(&files, "truth.json");
            let what = format!("{} with {array}", room.name());
            assert_boundaries_within(&result, &truth, 0.02, &what);
            let verdict = reflector_verdict(&result, &truth);
            eprintln!("{what}: {verdict:?}");
            assert!(verdict.phantoms.is_empty(), "{what}: {verdict:?}\n{}", result["reflectors"]);
            let azimuth = verdict.max_azimuth_error_deg;
            assert!(azimuth.is_some_and(|a| a <= 2.0), "{what}: {verdict:?}");
            let planes = result["planes"].as_array().expect("planes");
            assert_eq!(planes.iter().filter(|p| p["role"] == "boundary").count(), 6, "{what}");
            // With the 3D array and no height given, the floor is measured.
            if three_d && room != PaperRoom::Ur2 {
                let floor = planes.iter().find(|p| p["boundary"] == "-z").expect("floor plane");
                assert!(floor["reflector"].is_u64(), "{what}: {floor}");
            }
        }
    }
    app.stop().await;
}
