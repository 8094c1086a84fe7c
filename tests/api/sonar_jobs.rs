//! The `sonar` kind end to end through the API: a scene rendered by our simulator, uploaded,
//! reconstructed, and checked against its truth (errors worked out here from `truth.json`, see
//! `oracle`); its model checked by the Khronos validator.

use serde_json::Value;

use avrecon::core::sonar::associate::Correspondence;
use avrecon::core::sonar::evaluate::{Verdict, judge, label_views};
use avrecon::core::sonar::features::Feature;
use avrecon::spec::{Truth, TruthView};
use avrecon::synth::sonar::{SonarScene, TruthPoints, files, render};

use super::oracle::{self, PointVerdict, distance, judge_points, vec3};
use super::support::{TestApp, assert_schema, form, glb_node_names, validate_glb};

fn example(name: &str) -> Vec<(String, Vec<u8>)> {
    files(&render(&example_scene(name)).expect("renders")).expect("files")
}

fn example_scene(name: &str) -> SonarScene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
        .join("scene.json");
    let text = std::fs::read_to_string(&path).expect("example scene");
    SonarScene::from_json(&text).expect("scene parses")
}

async fn run(app: &TestApp, files: &[(String, Vec<u8>)]) -> (Value, Value, Vec<u8>) {
    let manifest = files
        .iter()
        .find(|(n, _)| n == "manifest.json")
        .map(|(_, b)| String::from_utf8_lossy(b).into_owned())
        .expect("manifest");
    let frames: Vec<(&str, Vec<u8>)> = files
        .iter()
        .filter(|(n, _)| n.starts_with("frame_"))
        .map(|(_, b)| ("frame", b.clone()))
        .collect();
    let job = app.submit(form(&manifest, &frames)).await;
    let id = job["id"].as_str().expect("id").to_owned();
    app.drain().await;
    let job = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let result = app.get_json(&format!("/v1/jobs/{id}/result")).await;
    // The example scenes show their object in every view: each view reports features.
    let views = result["views"].as_array().expect("views");
    assert_eq!(views.len(), frames.len());
    for v in views {
        assert!(v["features"].as_u64() > Some(0) && v["no_feature_reason"].is_null(), "{v}");
    }
    let glb =
        app.get(&format!("/v1/jobs/{id}/model.glb")).await.bytes().await.expect("glb").to_vec();
    let artifacts = app.get_json(&format!("/v1/jobs/{id}/artifacts")).await;
    let names: Vec<&str> =
        artifacts.as_array().expect("list").iter().filter_map(|a| a["name"].as_str()).collect();
    for k in 0..frames.len() {
        assert!(names.contains(&format!("features_view{k}.png").as_str()), "{names:?}");
    }
    (job, result, glb)
}

/// An estimate farther than this from a truth point does not measure it (the job's own
/// evaluation radius, SPEC §4: about the paper's worst vertex error), metres.
const MATCH_RADIUS_M: f64 = 0.03;

/// The result's points against the capture's `truth.json`, matched within [`MATCH_RADIUS_M`].
fn verdict(result: &Value, capture: &[(String, Vec<u8>)]) -> PointVerdict {
    let truth = oracle::json_file(capture, "truth.json");
    let verdict = judge_points(result, &truth, MATCH_RADIUS_M);
    eprintln!("truth points {}: {verdict:?}", truth["points_m"]);
    verdict
}

/// Every truth point measured, each within `tolerance_m`, and their RMSE within it too.
fn assert_all_within(verdict: &PointVerdict, tolerance_m: f64, what: &str) {
    assert_eq!(verdict.missed, 0, "{what}: {verdict:?}");
    let bad: Vec<(usize, Option<f64>)> = verdict
        .errors_m
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, e)| !e.is_some_and(|e| e <= tolerance_m))
        .collect();
    assert!(bad.is_empty(), "{what}: truth points beyond {tolerance_m} m: {bad:?}");
    assert!(verdict.rmse_m.is_some_and(|r| r <= tolerance_m), "{what}: {verdict:?}");
}

/// Every measured point lies near a corner of the prism: within 15 mm of a top corner (the
/// truth), or within 25 mm of the bottom corner under it (the prism stands on the seabed, z = 0,
/// whose own returns blur the outline there: these come out 2–17 mm off). A spurious point (two
/// features of different things paired) lands far from both.
fn assert_only_prism_corners(result: &Value, capture: &[(String, Vec<u8>)]) {
    let truth = oracle::json_file(capture, "truth.json");
    let tops: Vec<[f64; 3]> =
        truth["points_m"].as_array().expect("truth").iter().map(vec3).collect();
    assert_eq!(tops.len(), 3, "the truth holds the prism's three top corners: {truth}");
    for p in result["points"].as_array().expect("points") {
        let x = vec3(&p["position_m"]);
        let near_top = tops.iter().any(|c| distance(&x, c) <= 0.015);
        let near_bottom = tops.iter().any(|c| distance(&x, &[c[0], c[1], 0.0]) <= 0.025);
        assert!(near_top || near_bottom, "a point far from every prism corner: {p}");
    }
}

#[tokio::test]
async fn the_papers_prism_is_measured_from_two_views() {
    let app = TestApp::spawn(0).await;
    let capture = example("sonar-prism-2views");
    let (job, result, glb) = run(&app, &capture).await;
    assert_schema(&result, "SonarResult");
    for stage in ["decode", "features", "associate", "triangulate", "export"] {
        assert!(result["timings_ms"][stage].is_u64(), "stage {stage} timed: {result}");
    }
    assert_eq!(job["progress"], 1.0);
    // Two views (the example's own noise seed), tolerance the 10 mm on each of the three
    // top corners, as the paper measured them: looking 54° and 60° down, each is a corner of
    // what both views show.
    let measured = verdict(&result, &capture);
    assert_eq!(measured.matched, 3, "prism, 2 views: {measured:?}");
    assert_all_within(&measured, 0.010, "prism, 2 views");
    // The other points are the prism's bottom corners (not in this truth): no spurious point.
    assert_only_prism_corners(&result, &capture);
    // Every point reports its per-view elevations within the aperture and a residual.
    for p in result["points"].as_array().expect("points") {
        let elevations = p["elevations_deg"].as_array().expect("elevations");
        assert_eq!(elevations.len(), p["views"].as_array().expect("views").len());
        assert!(
            elevations.iter().all(|e| e.as_f64().is_some_and(|e| e.abs() <= 7.0 + 1e-9)),
            "{p}"
        );
        assert!(p["residual_m"].as_f64().is_some_and(|r| r >= 0.0));
    }
    // The model: points, frustums, truth markers, valid glTF.
    let nodes = glb_node_names(&glb);
    assert!(
        nodes.iter().any(|n| n == "sensor:view0")
            && nodes.iter().any(|n| n == "sensor:view1")
            && nodes.iter().any(|n| n == "point:0"),
        "{nodes:?}"
    );
    if let Some(report) = validate_glb(&glb) {
        assert_eq!(report["numErrors"], 0, "{report}");
    }
    app.stop().await;
}

#[tokio::test]
async fn the_papers_prism_from_three_views_is_within_tolerance() {
    let app = TestApp::spawn(0).await;
    let capture = example("sonar-prism-3views");
    let (_, result, _) = run(&app, &capture).await;
    // Tolerance: the 5 mm for three views, on every top corner, with speckle and
    // Rayleigh noise on (the paper measured 14–27 mm from 2 views), and no spurious point.
    assert_all_within(&verdict(&result, &capture), 0.005, "prism, 3 views");
    assert_only_prism_corners(&result, &capture);
    app.stop().await;
}

/// How many of a job's correspondences are wrong or spurious, judged as the accuracy bench
/// judges them: each feature labelled with the vertex (of `truth`, all six of the prism) whose
/// projection in its view is nearest, 6 px at most, among those the view sees.
fn not_right(result: &Value, truth: &Truth) -> Vec<String> {
    let mut features: Vec<Vec<Feature>> = vec![Vec::new(); truth.views.len()];
    for f in result["features"].as_array().expect("features") {
        let view = f["view"].as_u64().expect("view") as usize;
        assert_eq!(f["id"].as_u64(), Some(features[view].len() as u64), "ids in order: {f}");
        let at = |k: &str| f[k].as_f64().expect("number");
        features[view].push(Feature {
            row: at("row"),
            col: at("col"),
            range_m: at("range_m"),
            azimuth_rad: at("azimuth_deg").to_radians(),
        });
    }
    let projections: Vec<Vec<Option<(f64, f64)>>> =
        truth.views.iter().map(TruthView::image_points).collect();
    let slices: Vec<&[Feature]> = features.iter().map(Vec::as_slice).collect();
    let labels = label_views(&slices, &projections, 6.0);
    result["correspondences"]
        .as_array()
        .expect("correspondences")
        .iter()
        .filter_map(|c| {
            let c: Correspondence = serde_json::from_value(c.clone()).expect("a correspondence");
            match judge(&c, &labels) {
                Verdict::Right(_) => None,
                verdict => Some(format!("{verdict:?}: {:?}", c.views)),
            }
        })
        .collect()
}

#[tokio::test]
async fn no_correspondence_on_the_prism_is_wrong_over_twelve_noise_seeds() {
    // Issue 3 point 7: no wrong correspondence on the prism, with speckle and noise on. Both
    // examples, noise seeds 1000–1011 (the bench, `cargo bench --bench sonar_accuracy`, runs 96),
    // every vertex in the truth so that a bottom corner's pair is judged too.
    let app = TestApp::spawn(0).await;
    let mut bad = Vec::new();
    for name in ["sonar-prism-2views", "sonar-prism-3views"] {
        for seed in 1000..1012 {
            let mut scene = example_scene(name);
            scene.noise.seed = seed;
            scene.truth.points = TruthPoints::Vertices;
            let capture = files(&render(&scene).expect("renders")).expect("files");
            let truth: Truth = capture
                .iter()
                .find(|(n, _)| n == "truth.json")
                .map(|(_, b)| serde_json::from_slice(b).expect("truth parses"))
                .expect("truth.json");
            let (_, result, _) = run(&app, &capture).await;
            let found = not_right(&result, &truth);
            assert!(
                result["correspondences"].as_array().is_some_and(|c| c.len() >= 3),
                "{name} seed {seed}: {result}"
            );
            bad.extend(found.into_iter().map(|f| format!("{name} seed {seed}: {f}")));
        }
    }
    assert!(bad.is_empty(), "{bad:#?}");
    app.stop().await;
}

#[tokio::test]
async fn the_association_threshold_is_the_jobs_option_sigma_m() {
    // The 3-view example with σ given: 12 mm (about the default's 2 cells) measures the three
    // top corners as the default does; 0.1 mm, far below the arcs' noise, pairs almost nothing.
    let app = TestApp::spawn(0).await;
    let capture = example("sonar-prism-3views");
    let with_sigma = |sigma: f64| -> Vec<(String, Vec<u8>)> {
        capture
            .iter()
            .map(|(name, bytes)| {
                if name != "manifest.json" {
                    return (name.clone(), bytes.clone());
                }
                let mut m: Value = serde_json::from_slice(bytes).expect("manifest");
                m["options"] = serde_json::json!({ "sigma_m": sigma });
                (name.clone(), m.to_string().into_bytes())
            })
            .collect()
    };
    let (_, wide, _) = run(&app, &with_sigma(0.012)).await;
    assert_eq!(verdict(&wide, &capture).missed, 0, "σ 12 mm");
    let (_, narrow, _) = run(&app, &with_sigma(0.0001)).await;
    let count = |r: &Value| r["correspondences"].as_array().map_or(0, Vec::len);
    assert!(count(&narrow) < count(&wide), "{} vs {}", count(&narrow), count(&wide));
    assert_ne!(verdict(&narrow, &capture).missed, 0, "σ 0.1 mm");
    app.stop().await;
}

#[tokio::test]
async fn noise_free_views_of_the_prism_measure_it_below_a_millimetre() {
    // The noise-free target, < 1 mm, from both examples with speckle and background off
    // (the simulator's ray jitter stays: seed 1).
    let app = TestApp::spawn(0).await;
    for name in ["sonar-prism-3views", "sonar-prism-2views"] {
        let mut scene = example_scene(name);
        scene.noise.seed = 1;
        scene.noise.speckle = false;
        scene.noise.background_level = 0.0;
        let capture = files(&render(&scene).expect("renders")).expect("files");
        let (_, result, _) = run(&app, &capture).await;
        let measured = verdict(&result, &capture);
        assert_eq!(measured.matched, 3, "{name}, noise-free: {measured:?}");
        assert!(measured.rmse_m.is_some_and(|r| r < 0.001), "{name}, noise-free: {measured:?}");
        assert_only_prism_corners(&result, &capture);
    }
    app.stop().await;
}

#[tokio::test]
async fn a_real_aris_recording_runs_as_a_sonar_job() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/aris/sample.aris");
    let Ok(aris) = std::fs::read(&path) else {
        eprintln!("skipped: {} not found", path.display());
        return;
    };
    let app = TestApp::spawn(0).await;
    // Two pings of the recording seen from two poses: the job must run through every stage on
    // real data and say what it found, whatever the scene holds.
    let manifest = serde_json::json!({"kind": "sonar", "views": [
        {"frame": 0, "aris_frame_index": 0, "pose": {"position_m": [0, 0, 0], "rotation": {"ypr_deg": [0, 0, 0]}}},
        {"frame": 0, "aris_frame_index": 5, "pose": {"position_m": [0.05, 0, 0.02], "rotation": {"ypr_deg": [1, -2, 0]}}}]});
    let job = app.submit(form(&manifest.to_string(), &[("frame", aris)])).await;
    let id = job["id"].as_str().expect("id").to_owned();
    app.drain().await;
    let job = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let result = app.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert_schema(&result, "SonarResult");
    let overlay = app.get(&format!("/v1/jobs/{id}/artifacts/features_view0.png")).await;
    assert_eq!(overlay.headers()["content-type"], "image/png");
    let png = overlay.bytes().await.expect("png");
    let img = image::load_from_memory(&png).expect("decodes");
    assert_eq!(img.width() % 48, 0, "one column group per ARIS beam");
    // Every view is reported, and one with nothing found says why (docs/sonar.md: the sample
    // holds no target brighter than its speckle).
    let views = result["views"].as_array().expect("views");
    assert_eq!(views.len(), 2, "{views:?}");
    for (k, v) in views.iter().enumerate() {
        assert_eq!(v["view"], k);
        let found = v["features"].as_u64().expect("count");
        let in_view = result["features"]
            .as_array()
            .expect("features")
            .iter()
            .filter(|f| f["view"] == k)
            .count();
        assert_eq!(found as usize, in_view, "{v}");
        assert_eq!(
            v["no_feature_reason"].is_null(),
            found > 0,
            "a reason exactly when nothing was found: {v}"
        );
    }
    app.stop().await;
}
