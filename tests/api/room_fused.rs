//! Fused room jobs on renders another renderer made (issue 22 point 3): Blender Cycles pairs
//! (`tests/fixtures/blender`) with the same shells heard through pyroomacoustics
//! (`tests/tools/fuse_render.py --prepare`), through the API. Oracles come from each render's
//! `truth.json`. Without pyroomacoustics the test is skipped, saying so, unless
//! `AVRECON_REQUIRE_PYROOMACOUSTICS=1` (set by `.ci/run`), where it fails.

use std::process::Command;

use serde_json::Value;

use super::room_spread::{python_or_skip, repo};
use super::support::{TestApp, form};

const SIDES: [&str; 6] = ["-x", "+x", "-y", "+y", "-z", "+z"];

/// Seed 16 (every side textured) gives all six sides within 2 cm, heard and seen. Seed 13's
/// floor (tiles) and ceiling (white) are not measured by vision, and its planar array has no
/// `array_height_m`: its echoes fit the floor and ceiling swapped as well, so both are `null`
/// with `up-down-unknown` (sound's choice put them a metre or more off), while its four walls
/// come out within 2 cm. Seed 15's floor vision measures, which settles sound's up and down:
/// all six within 2 cm (before, sound's room fit also read the floor's echo upward, as the
/// ceiling of a room half as high, 1.78 m off).
#[tokio::test]
async fn blender_renders_fused_with_responses_from_another_simulator() {
    let Some(python) = python_or_skip() else { return };
    let app = TestApp::spawn(0).await;
    for (name, floor_and_ceiling_measured) in
        [("seed013-1024", false), ("seed015-1024", true), ("seed016-1024", true)]
    {
        let render = repo().join("tests/fixtures/blender").join(name);
        let dir = tempfile::tempdir().expect("dir");
        let made = Command::new(&python)
            .arg(repo().join("tests/tools/fuse_render.py"))
            .arg("--prepare")
            .arg(&render)
            .arg("--out")
            .arg(dir.path())
            .output()
            .expect("fuse_render.py runs");
        assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
        let read = |path: std::path::PathBuf| std::fs::read(&path).expect("input");
        let manifest = String::from_utf8(read(dir.path().join("manifest.json"))).expect("utf-8");
        let parts = [
            ("top", read(render.join("top.png"))),
            ("bottom", read(render.join("bottom.png"))),
            ("rir", read(dir.path().join("rir.wav"))),
        ];
        let (_, result) = app.succeeded_result(form(&manifest, &parts), "RoomResult").await;
        let truth: Value = serde_json::from_slice(&read(render.join("truth.json"))).expect("truth");
        let boundaries = result["room"]["boundaries"].as_array().expect("boundaries");
        for (k, side) in SIDES.iter().enumerate() {
            let b = &boundaries[k];
            assert_eq!(b["side"], *side);
            let bound = if k % 2 == 0 { "min_m" } else { "max_m" };
            let want = truth["room"][bound][k / 2].as_f64().expect("truth");
            if k >= 4 && !floor_and_ceiling_measured {
                assert!(b["offset_m"].is_null(), "{name} {side}: {b}");
                assert_eq!(b["reason"], "up-down-unknown", "{name} {side}: {b}");
                continue;
            }
            let offset = b["offset_m"].as_f64().unwrap_or_else(|| panic!("{name} {side}: {b}"));
            eprintln!("{name} {side}: {:+.1} cm, {}", 100.0 * (offset - want), b["sources"]);
            assert!((offset - want).abs() <= 0.02, "{name} {side}: {offset} for {want}: {b}");
        }
    }
}
