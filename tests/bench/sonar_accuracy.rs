//! Accuracy of sonar jobs over noise realisations (issue 3 point 7), a bench binary:
//! `cargo bench --bench sonar_accuracy` (`SONAR_SEEDS`, default 16; `SONAR_VERBOSE=1` prints
//! every run, `SONAR_VERBOSE=2` also each vertex's nearest feature and its offset in pixels;
//! `SONAR_SCENES` lists other scene files (comma-separated) to measure instead of the two
//! example scenes; `SONAR_PARAMS` replaces the default `MeasureParams` with JSON, e.g.
//! `'{"features":{"seabed_band_px":3}}'`; `SONAR_POSE_ERROR_DEG` measures with poses turned by
//! that much in yaw and pitch, the sign alternating from view to view).
//!
//! The example scenes `examples/sonar-prism-2views` and `examples/sonar-prism-3views`, each
//! rendered by the simulator with `noise.seed` 1000, 1001, … and once noise-free (speckle and
//! background off, jitter seed 1), measured as the job measures them
//! ([`measure`] with the default parameters, on the frames as the PNGs store them). Every feature
//! is labelled with the prism vertex (top or bottom) whose projection is nearest to it, 6 px at
//! most, among the vertices the view sees (truth `visible`: a vertex behind a face has no
//! image); a correspondence is right when all its features carry one label. Printed per scene:
//! the pooled RMSE over the right correspondences of top vertices, the worst run's RMSE,
//! W = correspondences that are not right but hold a vertex's feature, S = spurious ones (no
//! feature of any vertex: seabed junctions and the like), M of seen = top vertices without a right
//! correspondence of those that two views or more see (totals over the runs).

use avrecon::core::geometry::Pose;
use avrecon::core::geometry::pose::rotation_from_ypr_deg;
use avrecon::core::sonar::evaluate::{Verdict, judge, label_views};
use avrecon::core::sonar::features::Feature;
use avrecon::core::sonar::measure::{MeasureParams, SonarView, measure};
use avrecon::spec::{Truth, TruthView};
use avrecon::synth::sonar::{SonarScene, TruthPoints, render};
use nalgebra::Point3;

/// A feature farther than this from every projected vertex is no vertex's image, pixels.
const LABEL_RADIUS_PX: f64 = 6.0;

/// What one run of one scene gave.
struct Run {
    /// Error of each right correspondence of a top vertex: (vertex, metres).
    errors: Vec<(usize, f64)>,
    /// Correspondences joining features of two vertices, or of a vertex and of none.
    wrong: usize,
    /// Correspondences none of whose features is the image of any vertex (seabed junctions…).
    spurious: usize,
    missed: usize,
    /// Top vertices two or more views see.
    seen: usize,
}

fn run(scene: &SonarScene) -> Run {
    let capture = render(scene).expect("the example scene renders");
    let truth: Truth = serde_json::from_value(capture.truth.clone()).expect("truth parses");
    let top_z = truth.points_m.iter().map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max);
    let is_top = |t: usize| truth.points_m[t][2] > top_z - 1e-6;
    // The poses the measurement is given: the rendered ones, each turned by ±e° in yaw and ∓e°
    // in pitch (the sign alternating from view to view) at SONAR_POSE_ERROR_DEG=e.
    let pose_error_deg: f64 = std::env::var("SONAR_POSE_ERROR_DEG")
        .map_or(0.0, |e| e.parse().expect("SONAR_POSE_ERROR_DEG is degrees"));
    let views: Vec<SonarView> = capture
        .frames
        .iter()
        .zip(&capture.world_from_sonar)
        .enumerate()
        .map(|(k, (image, pose))| {
            let e = if k % 2 == 0 { pose_error_deg } else { -pose_error_deg };
            let turned = pose.rotation() * rotation_from_ypr_deg([e, -e, 0.0]);
            SonarView {
                image: image.clone(),
                geometry: capture.geometry.clone(),
                pose: Pose::new(pose.position_m(), turned),
            }
        })
        .collect();
    let params: MeasureParams = match std::env::var("SONAR_PARAMS") {
        Ok(json) => serde_json::from_str(&json).expect("SONAR_PARAMS is MeasureParams JSON"),
        Err(_) => MeasureParams::default(),
    };
    let m = measure(&views, &params).expect("the measurement runs");
    let projections: Vec<Vec<Option<(f64, f64)>>> =
        truth.views.iter().map(TruthView::image_points).collect();
    let slices: Vec<&[Feature]> = m.features.iter().map(|f| f.features.as_slice()).collect();
    let labels = label_views(&slices, &projections, LABEL_RADIUS_PX);
    let mut errors = Vec::new();
    let (mut wrong, mut spurious) = (0, 0);
    for (c, p) in m.correspondences.iter().zip(&m.points) {
        match judge(c, &labels) {
            Verdict::Right(t) if is_top(t) => {
                errors.push((t, (p.position_m - Point3::from(truth.points_m[t])).norm()));
            }
            Verdict::Right(_) => {}
            verdict @ (Verdict::Spurious | Verdict::Wrong) => {
                let kind = if verdict == Verdict::Wrong {
                    wrong += 1;
                    "wrong"
                } else {
                    spurious += 1;
                    "spurious"
                };
                if std::env::var_os("SONAR_VERBOSE").is_some_and(|v| v == "2") {
                    let members: Vec<String> = c
                        .views
                        .iter()
                        .map(|&(v, f)| {
                            let x = &m.features[v].features[f];
                            let label = labels[v][f].map_or("-".to_string(), |t| format!("v{t}"));
                            format!("view {v} ({:.1},{:.1}) {label}", x.row, x.col)
                        })
                        .collect();
                    println!(
                        "    {kind}: {}; arcs {:.2} mm apart, residual {:.2} mm",
                        members.join(" + "),
                        p.arc_distance_m * 1e3,
                        p.residual_m * 1e3
                    );
                }
            }
        }
    }
    // Top vertices that two views or more see (in the fan, nothing in between): the measurable.
    let seen: Vec<usize> = (0..truth.points_m.len())
        .filter(|&t| {
            is_top(t)
                && truth.views.iter().filter(|v| v.points[t].in_fan && v.points[t].visible).count()
                    >= 2
        })
        .collect();
    let missed = seen.iter().filter(|&&t| !errors.iter().any(|(v, _)| *v == t)).count();
    if std::env::var_os("SONAR_VERBOSE").is_some_and(|v| v == "2") {
        // Where each vertex landed: the nearest feature's offset from its projection, pixels.
        for (k, (f, tv)) in m.features.iter().zip(&truth.views).enumerate() {
            let near: Vec<String> = tv
                .points
                .iter()
                .enumerate()
                .filter(|(_, p)| p.in_fan && p.visible)
                .filter_map(|(t, p)| {
                    let (d, x) = f
                        .features
                        .iter()
                        .map(|x| ((x.row - p.row).hypot(x.col - p.col), x))
                        .min_by(|a, b| a.0.total_cmp(&b.0))?;
                    (d <= LABEL_RADIUS_PX).then(|| {
                        format!(
                            "v{t}@({:.1},{:.1}) el {:.1}°: {:+.2},{:+.2}",
                            p.row,
                            p.col,
                            p.elevation_deg,
                            x.row - p.row,
                            x.col - p.col
                        )
                    })
                })
                .collect();
            println!("    view {k}: {} features; {}", f.features.len(), near.join("; "));
        }
    }
    if std::env::var_os("SONAR_VERBOSE").is_some() {
        let e: Vec<String> = errors.iter().map(|(t, e)| format!("v{t} {:.1}", e * 1e3)).collect();
        println!(
            "  seed {} jitter/noise: errors mm [{}], W {wrong}, S {spurious}, M {missed}, {} correspondences",
            scene.noise.seed,
            e.join(", "),
            m.correspondences.len()
        );
    }
    Run { errors, wrong, spurious, missed, seen: seen.len() }
}

fn rms(errors: &[(usize, f64)]) -> f64 {
    (errors.iter().map(|(_, e)| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt()
}

fn main() {
    let seeds: u64 = std::env::var("SONAR_SEEDS").ok().and_then(|v| v.parse().ok()).unwrap_or(16);
    println!("| scene | runs | pooled RMSE (worst run) | W | S | M of seen |");
    println!("|---|---|---|---|---|---|");
    let examples = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let paths: Vec<std::path::PathBuf> = match std::env::var("SONAR_SCENES") {
        Ok(list) => list.split(',').map(std::path::PathBuf::from).collect(),
        Err(_) => ["sonar-prism-2views", "sonar-prism-3views"]
            .iter()
            .map(|name| examples.join(name).join("scene.json"))
            .collect(),
    };
    for path in paths {
        let name = match path.parent().and_then(|p| p.file_name()) {
            Some(dir) if path.file_name().is_some_and(|f| f == "scene.json") => {
                dir.to_string_lossy().into_owned()
            }
            _ => path.display().to_string(),
        };
        let text = std::fs::read_to_string(&path).expect("example scene");
        let mut scene = SonarScene::from_json(&text).expect("scene parses");
        scene.truth.points = TruthPoints::Vertices;

        let runs: Vec<Run> = (0..seeds)
            .map(|k| {
                let mut s = scene.clone();
                s.noise.seed = 1000 + k;
                run(&s)
            })
            .collect();
        let pooled: Vec<(usize, f64)> = runs.iter().flat_map(|r| r.errors.clone()).collect();
        let worst = runs.iter().map(|r| rms(&r.errors)).fold(0.0, f64::max);
        println!(
            "| {name}, noisy | {seeds} | {:.1} ({:.1}) mm | {} | {} | {} of {} |",
            rms(&pooled) * 1e3,
            worst * 1e3,
            runs.iter().map(|r| r.wrong).sum::<usize>(),
            runs.iter().map(|r| r.spurious).sum::<usize>(),
            runs.iter().map(|r| r.missed).sum::<usize>(),
            runs.iter().map(|r| r.seen).sum::<usize>(),
        );

        let mut clean = scene.clone();
        clean.noise.seed = 1;
        clean.noise.speckle = false;
        clean.noise.background_level = 0.0;
        let r = run(&clean);
        let each: Vec<String> =
            r.errors.iter().map(|(t, e)| format!("v{t} {:.1}", e * 1e3)).collect();
        println!(
            "| {name}, noise-free | 1 | {:.1} mm ({}) | {} | {} | {} of {} |",
            rms(&r.errors) * 1e3,
            each.join(", "),
            r.wrong,
            r.spurious,
            r.missed,
            r.seen
        );
    }
}
