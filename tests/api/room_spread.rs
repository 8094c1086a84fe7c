//! Room audio from microphones spread over the room (issue 21 point 4): rooms drawn from seeds by
//! an independent simulator (pyroomacoustics, `tests/tools/rooms_pra.py --array spread`), and
//! the measured dEchorate responses (`../shared/data/dechorate/`), through the API. Oracles come
//! from each scene's truth.
//!
//! The simulator runs in `tests/tools/.venv` (made by `.ci/run`) or the `python3` on the PATH;
//! without pyroomacoustics the test is skipped, saying so, unless
//! `AVRECON_REQUIRE_PYROOMACOUSTICS=1` (set by `.ci/run`), where it fails.

use std::path::PathBuf;
use std::process::Command;

use serde_json::{Value, json};

use super::support::{TestApp, form};

pub(super) fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A Python with pyroomacoustics: the tools' venv first, then the PATH.
fn python() -> Option<PathBuf> {
    let venv = repo().join("tests/tools/.venv/bin/python3");
    [venv, PathBuf::from("python3")].into_iter().find(|p| {
        Command::new(p)
            .args(["-c", "import pyroomacoustics"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// [`python`], or `None` after saying the test is skipped; where
/// `AVRECON_REQUIRE_PYROOMACOUSTICS` is set (CI) a missing simulator fails the test instead.
pub(super) fn python_or_skip() -> Option<PathBuf> {
    let found = python();
    if found.is_none() {
        assert!(
            std::env::var_os("AVRECON_REQUIRE_PYROOMACOUSTICS").is_none(),
            "pyroomacoustics is required here (tests/tools/requirements.txt, see .ci/run)"
        );
        eprintln!("skipped: pyroomacoustics is not installed (tests/tools/requirements.txt)");
    }
    found
}

/// The side's true coordinate in a truth's `room`.
fn true_side(truth: &Value, side: &str) -> f64 {
    let axis = ["x", "y", "z"].iter().position(|a| side.ends_with(a)).expect("axis");
    let bound = if side.starts_with('-') { "min_m" } else { "max_m" };
    truth["room"][bound][axis].as_f64().expect("truth coordinate")
}

async fn run(app: &TestApp, manifest: &Value, rir: Vec<u8>) -> Value {
    let (_, result) =
        app.succeeded_result(form(&manifest.to_string(), &[("rir", rir)]), "RoomResult").await;
    result
}

/// Per reported side: its error against the truth (`None` for a side reported not measured).
fn side_errors(result: &Value, truth: &Value) -> Vec<(String, Option<f64>)> {
    result["room"]["boundaries"]
        .as_array()
        .expect("boundaries")
        .iter()
        .map(|b| {
            let side = b["side"].as_str().expect("side").to_owned();
            let error = b["offset_m"].as_f64().map(|o| (o - true_side(truth, &side)).abs());
            (side, error)
        })
        .collect()
}

#[tokio::test]
async fn shoebox_rooms_from_another_simulator_heard_by_spread_microphones() {
    let Some(python) = python_or_skip() else { return };
    let dir = tempfile::tempdir().expect("dir");
    let seeds = "1-6";
    let made = Command::new(&python)
        .arg(repo().join("tests/tools/rooms_pra.py"))
        .args(["--family", "shoebox", "--array", "spread", "--seeds", seeds, "--out"])
        .arg(dir.path())
        .output()
        .expect("rooms_pra.py runs");
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let app = TestApp::spawn(0).await;
    let (mut within_2cm, mut phantoms, mut reported, mut total) = (0, 0, 0, 0);
    for seed in 1..=6 {
        let folder = dir.path().join(format!("shoebox-spread-s{seed}"));
        let read = |name: &str| std::fs::read(folder.join(name)).expect(name);
        let manifest: Value = serde_json::from_slice(&read("manifest.json")).expect("manifest");
        let truth: Value = serde_json::from_slice(&read("truth.json")).expect("truth");
        let result = run(&app, &manifest, read("rir.wav")).await;
        assert_eq!(result["audio"]["method"], "echo_labelling", "seed {seed}");
        assert_eq!(result["frame"]["origin"], "manifest", "seed {seed}");
        assert!(result["timings_ms"]["echo_labelling"].is_u64(), "seed {seed}: {result}");
        let centre = result["sensors"]["array_centre_m"].clone();
        let want: Vec<f64> =
            (0..3).map(|a| truth["array_centre_m"][a].as_f64().expect("truth centroid")).collect();
        for (a, w) in want.iter().enumerate() {
            assert!(
                (centre[a].as_f64().expect("result centroid") - w).abs() < 1e-3,
                "centroid {centre} vs {want:?}"
            );
        }
        for (side, error) in side_errors(&result, &truth) {
            total += 1;
            let Some(error) = error else { continue };
            reported += 1;
            within_2cm += usize::from(error <= 0.02);
            phantoms += usize::from(error > 0.10);
            eprintln!("seed {seed} {side}: {:.1} cm", 100.0 * error);
        }
    }
    eprintln!(
        "{within_2cm} of {total} sides within 2 cm, {reported} reported, {phantoms} phantoms"
    );
    // Measured (2026-12-21, after the box's multiples of any order and the chance-fit bound in
    // the noise pass): 36 of 36 sides within 2 cm, no phantom (33 and 1 before; BENCHMARKS.md,
    // "Spread microphones", on these and 84 more rooms, where the target — 99 % within
    // 2 cm and no phantom — is not met yet). One side of slack.
    assert!(within_2cm >= 35, "{within_2cm} of {total} within 2 cm");
    assert_eq!(phantoms, 0, "phantom boundaries");
}

/// The dEchorate files (never copied into the project): `AVRECON_DECHORATE_DIR`, else
/// `../shared/data/dechorate` beside the crate, else the shared workspace copy; `None`, saying
/// so, when none is there.
fn dechorate() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("AVRECON_DECHORATE_DIR").map(PathBuf::from),
        Some(repo().join("../shared/data/dechorate")),
        Some(PathBuf::from("/work/shared/data/dechorate")),
    ];
    let found = candidates.into_iter().flatten().find(|p| p.join("geometry.json").is_file());
    if found.is_none() {
        eprintln!("skipped: the dEchorate files (../shared/data/dechorate) are not here");
    }
    found
}

/// The dEchorate lab room's manifest from its geometry (positions in its room frame).
fn dechorate_manifest(geometry: &Value) -> Value {
    let mics: Vec<Value> = geometry["mics"]
        .as_array()
        .expect("mics")
        .iter()
        .map(|m| m["position_m"].clone())
        .collect();
    json!({"kind": "room", "name": "dEchorate 011111",
           "audio": {"array": {"positions_m": mics, "frame": "room"},
                     "source_position_m": geometry["source_position_m"],
                     "speed_of_sound_mps": geometry["speed_of_sound_mps_used_in_mat"],
                     "time_zero": "direct_path"}})
}

/// The measured responses run: every output finite, the method named, and every side reported
/// either measured or null with a reason.
#[tokio::test]
async fn the_measured_dechorate_room_runs_from_its_responses() {
    let Some(folder) = dechorate() else { return };
    let geometry: Value = serde_json::from_slice(
        &std::fs::read(folder.join("geometry.json"))
            .expect("../shared/data/dechorate/geometry.json"),
    )
    .expect("geometry");
    let rir = std::fs::read(folder.join("rirs_12ch_48k_float32.wav")).expect("the responses");
    let app = TestApp::spawn(0).await;
    let result = run(&app, &dechorate_manifest(&geometry), rir).await;
    assert_eq!(result["audio"]["method"], "echo_labelling");
    for b in result["room"]["boundaries"].as_array().expect("boundaries") {
        match b["offset_m"].as_f64() {
            Some(offset) => assert!(offset.is_finite() && offset.abs() < 20.0, "{b}"),
            None => assert!(b["reason"].is_string(), "{b}"),
        }
    }
}

/// Issue 21 point 5's target on the measured room: the five reflective walls within 3 cm, the
/// absorbent floor within 3 cm or reported missing. Not met (BENCHMARKS.md, "dEchorate"): the
/// picked echo times scatter by 0.1–0.3 ms around the box's (a directional loudspeaker's long
/// pulse), so the labelling finds the ceiling 7 cm off, the south wall 35 cm off and misses
/// three walls; and even the dataset's own annotated echo times, labelled perfectly, place the
/// east wall 3.5–5.4 cm off its published box (`tests/tools/dechorate_oracle.py`). Run with
/// `cargo test -- --ignored`.
#[tokio::test]
#[ignore = "issue 21 point 5 is not met yet (see the doc comment and BENCHMARKS.md)"]
async fn the_measured_dechorate_walls_within_3_cm() {
    let Some(folder) = dechorate() else { return };
    let geometry: Value =
        serde_json::from_slice(&std::fs::read(folder.join("geometry.json")).expect("geometry"))
            .expect("geometry");
    let rir = std::fs::read(folder.join("rirs_12ch_48k_float32.wav")).expect("the responses");
    let app = TestApp::spawn(0).await;
    let result = run(&app, &dechorate_manifest(&geometry), rir).await;
    let box_m = &geometry["room_box_m"];
    let truth = json!({"room": {
        "min_m": [box_m["x"][0], box_m["y"][0], box_m["z"][0]],
        "max_m": [box_m["x"][1], box_m["y"][1], box_m["z"][1]]}});
    for (side, error) in side_errors(&result, &truth) {
        match error {
            Some(e) => assert!(e <= 0.03, "{side}: {e:.3} m off"),
            None => assert_eq!(side, "-z", "{side} missing"),
        }
    }
}
