//! Vision benchmark (issue 5 point 10), a bench binary: `cargo bench --bench vision`.
//!
//! For each width in `VISION_SIZES` (default `2048,3000`; height = width / 2) and each variant
//! in `VISION_VARIANTS` (default `scene,level,materials`, see [`variant_scene`]):
//! 1. renders `examples/room-vision-small` at that size (as `avrecon synth room` does) and runs
//!    the whole vision stage of a vision-only room job in this process, printing its per-stage
//!    times (`timings_ms` of the job context);
//! 2. takes the aligned pair the job's matcher saw (its `aligned_top.png`, `aligned_bottom.png`
//!    artifacts) and times our matcher on it alone (`stereo::match_vertical`, default
//!    parameters or the JSON in `STEREO_PARAMS`);
//! 3. writes the pair transposed (so that its vertical disparity becomes horizontal) and runs
//!    OpenCV's StereoSGBM on it through `tests/bench/sgbm.py` with the same disparity range
//!    (rounded up to a multiple of 16; extra script options in `SGBM_ARGS`, e.g.
//!    `--mode 3way`); skipped, saying so, when `python3` (or `PYTHON`) or `cv2` is missing
//!    (`pip install opencv-python-headless numpy`). The two matchers run alternately
//!    `VISION_REPEATS` times (default 3); each reports its best wall time and that run's CPU
//!    time (all threads);
//! 4. scores both disparity maps, turned into range by the same `depth::range_map`, against
//!    the renderer's truth ray-cast along the aligned image's rays
//!    (`synth::room_vision::apparent_range_image`): over the pixels outside the 5° polar caps,
//!    the valid fraction, and over each matcher's valid pixels the median and 90th-percentile
//!    absolute range error and the share within 2 % and 5 % of the true range (a valid pixel
//!    whose disparity gives no range counts as wrong);
//! 5. reports Mpixel·disparities per second, `width · height · disparities / seconds`.
//!
//! 6. reports how often the label and material rules are right (issue 5 point 6): each boundary
//!    plane's label and material attribute against the scene side it lies on, each truth box's
//!    best cuboid (IoU ≥ 0.3) label and attribute.
//!
//! Files go to `VISION_BENCH_DIR` (default `$TMPDIR/avrecon-vision-bench`), one folder per size
//! and variant; `VISION_REUSE=1` takes the aligned pair and truth from there instead of
//! rendering and running the job again (matchers only).
//! The machine's load is printed (`/proc/loadavg`): this is a wall-clock benchmark.
//! Not run by CI (which only compiles it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::Instant;

use avrecon::core::vision::depth::range_map;
use avrecon::core::vision::equirect::Equirect;
use avrecon::core::vision::stereo::{
    DisparityMap, PixelStatus, StereoParams, match_vertical, max_disparity_rows_at,
};
use avrecon::jobs::pipeline::{Artifact, InputFile, JobContext, JobInputs, JobSink, PipelineError};
use avrecon::synth::room_audio::RoomAudioScene;
use avrecon::synth::room_vision::{Material, SideMaterials, apparent_range_image};
use image::RgbImage;
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde_json::Value;

type BenchResult<T> = Result<T, Box<dyn std::error::Error>>;

const SCENE: &str = "examples/room-vision-small/scene.json";

/// Keeps artifacts in memory.
#[derive(Default)]
struct MemorySink {
    artifacts: Mutex<Vec<Artifact>>,
}

impl JobSink for MemorySink {
    fn report(&self, _: &str, _: f64, _: &BTreeMap<String, u64>) -> Result<(), PipelineError> {
        Ok(())
    }
    fn cancelled(&self) -> bool {
        false
    }
    fn store(&self, artifact: Artifact) -> Result<(), PipelineError> {
        self.artifacts.lock().map_err(|_| PipelineError::Storage("lock".into()))?.push(artifact);
        Ok(())
    }
}

impl MemorySink {
    fn take(&self, name: &str) -> BenchResult<Vec<u8>> {
        let artifacts = self.artifacts.lock().map_err(|_| "lock")?;
        let found = artifacts.iter().find(|a| a.name == name).ok_or(format!("no {name}"))?;
        Ok(found.data.clone())
    }
}

fn env_or(name: &str, default: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| default.to_owned())
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Accuracy of one matcher's range map against the truth.
struct Score {
    valid_fraction: f64,
    valid: usize,
    median_mm: f64,
    p90_mm: f64,
    within_2pct: f64,
    within_5pct: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Scores the pixels outside the polar caps with a known true range.
fn score(map: &DisparityMap, baseline_m: f64, truth: &[f32]) -> Score {
    let (w, h) = (map.width, map.height);
    let range = range_map(map, baseline_m).range_m;
    let image = Equirect::new(w, h);
    let crop = StereoParams::default().pole_crop_deg.to_radians();
    let (mut considered, mut abs, mut rel) = (0usize, Vec::new(), Vec::new());
    for v in 0..h {
        let polar = image.polar(v as f64);
        if polar < crop || polar > std::f64::consts::PI - crop {
            continue;
        }
        for u in 0..w {
            let i = v * w + u;
            let t = truth[i] as f64;
            if !t.is_finite() {
                continue;
            }
            considered += 1;
            if !map.is_valid(i) {
                continue;
            }
            let e = (range[i] as f64 - t).abs();
            let e = if e.is_finite() { e } else { f64::INFINITY };
            abs.push(e);
            rel.push(e / t);
        }
    }
    abs.sort_by(f64::total_cmp);
    let share = |limit: f64| rel.iter().filter(|&&r| r <= limit).count() as f64 / rel.len() as f64;
    Score {
        valid_fraction: abs.len() as f64 / considered.max(1) as f64,
        valid: abs.len(),
        median_mm: 1e3 * quantile(&abs, 0.5),
        p90_mm: 1e3 * quantile(&abs, 0.9),
        within_2pct: share(0.02),
        within_5pct: share(0.05),
    }
}

fn transposed(image: &RgbImage) -> RgbImage {
    RgbImage::from_fn(image.height(), image.width(), |x, y| *image.get_pixel(y, x))
}

/// The `frame.room_from_camera_rotation` rows of a room result.
fn room_from_camera(result: &Value) -> BenchResult<Rotation3<f64>> {
    let rows = &result["frame"]["room_from_camera_rotation"];
    let at = |r: usize, c: usize| rows[r][c].as_f64().ok_or("no frame rotation in the result");
    let mut m = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = at(r, c)?;
        }
    }
    Ok(Rotation3::from_matrix(&m))
}

/// SGBM through the Python script on `top_t.png`, `bottom_t.png` in `dir` (one timed
/// compute): its info and disparity map in our layout, or why not.
fn run_sgbm(
    dir: &Path,
    (w, h): (usize, usize),
    disparities: usize,
) -> BenchResult<Result<(Value, DisparityMap), String>> {
    let (left, right, out) =
        (dir.join("top_t.png"), dir.join("bottom_t.png"), dir.join("sgbm.i16"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bench/sgbm.py");
    let python = env_or("PYTHON", "python3");
    let output = Command::new(&python)
        .arg(&script)
        .args(["--left", &left.to_string_lossy(), "--right", &right.to_string_lossy()])
        .args(["--num-disparities", &disparities.to_string()])
        .args(["--repeats", "1", "--out", &out.to_string_lossy()])
        .args(std::env::var("SGBM_ARGS").unwrap_or_default().split_whitespace())
        .output();
    let output = match output {
        Ok(o) => o,
        Err(e) => return Ok(Err(format!("cannot start {python}: {e}"))),
    };
    if !output.status.success() {
        return Ok(Err(String::from_utf8_lossy(&output.stderr).trim().to_owned()));
    }
    let info: Value = serde_json::from_slice(&output.stdout)?;
    let raw = std::fs::read(&out)?;
    if raw.len() != 2 * w * h {
        return Err(format!("sgbm.py wrote {} bytes, want {}", raw.len(), 2 * w * h).into());
    }
    // Transposed layout: row u (our column), column v (our row).
    let (mut disparity_rows, mut status) =
        (vec![f32::NAN; w * h], vec![PixelStatus::LowScore; w * h]);
    for (j, pair) in raw.chunks_exact(2).enumerate() {
        let d = i16::from_le_bytes([pair[0], pair[1]]);
        let (u, v) = (j / h, j % h);
        if d >= 0 {
            disparity_rows[v * w + u] = -(d as f32) / 16.0;
            status[v * w + u] = PixelStatus::Valid;
        }
    }
    let max = info["num_disparities"].as_u64().unwrap_or(0) as usize;
    let map = DisparityMap {
        width: w,
        height: h,
        disparity_rows,
        status,
        confidence: vec![0.0; w * h],
        score: vec![0.0; w * h],
        max_disparity_rows: max,
    };
    Ok(Ok((info, map)))
}

/// CPU seconds (user + system, all threads) this process has used so far (Linux, 10 ms steps).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (ticks(11) + ticks(12)) / 100.0
}

/// Candidate disparities our matcher actually evaluates (its per-row range) over the image.
fn searched_candidates(w: usize, h: usize, baseline_m: f64, p: &StereoParams) -> f64 {
    let image = Equirect::new(w, h);
    let crop = p.pole_crop_deg.to_radians();
    (p.window_radius_v..h - p.window_radius_v)
        .filter(|&v| {
            let polar = image.polar(v as f64);
            polar >= crop && polar <= std::f64::consts::PI - crop
        })
        .map(|v| {
            let k = max_disparity_rows_at(h, v, baseline_m, p.min_range_m).ceil() as usize + 1;
            let k = k.min(p.max_disparity_rows.unwrap_or(usize::MAX));
            (k.min(v - p.window_radius_v) + 1) as f64 * w as f64
        })
        .sum()
}

fn print_score(name: &str, (seconds, cpu): (f64, f64), pixels: f64, disparities: usize, s: &Score) {
    println!(
        "| {name} | {:.2} s ({:.2} CPU-s) | {disparities} | {:.0} | {:.3} ({}) | {:.1} mm | {:.1} mm | {:.3} | {:.3} |",
        seconds,
        cpu,
        pixels * disparities as f64 / seconds / 1e6,
        s.valid_fraction,
        s.valid,
        s.median_mm,
        s.p90_mm,
        s.within_2pct,
        s.within_5pct
    );
}

/// The example scene at `width`, as `variant`: `scene` as it is (rig yawed 20°, pitched 2°,
/// rolled −1°), `level` with pitch and roll zeroed (the aligned pair is then truly rectified,
/// so the matchers' errors are their own), `materials` level with the +y wall featureless and
/// the cabinet glass (for the label and material rules).
fn variant_scene(width: usize, variant: &str) -> BenchResult<RoomAudioScene> {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(SCENE))?;
    let mut scene: RoomAudioScene = serde_json::from_str(&text)?;
    let vision = scene.vision.as_mut().ok_or("the scene has no vision block")?;
    (vision.camera.width, vision.camera.height) = (width, width / 2);
    match variant {
        "scene" => {}
        "level" | "materials" => {
            vision.camera.ypr_deg[1] = 0.0;
            vision.camera.ypr_deg[2] = 0.0;
        }
        other => return Err(format!("unknown variant {other:?}").into()),
    }
    if variant == "materials" {
        let mut materials =
            scene.room.materials.unwrap_or(SideMaterials::uniform(Material::Textured));
        materials.pos_y = Material::Featureless;
        scene.room.materials = Some(materials);
        for b in scene.boxes.iter_mut().filter(|b| b.label.as_deref() == Some("cabinet")) {
            b.material = Some(Material::Glass);
        }
    }
    Ok(scene)
}

/// The scene side `(axis, +1/−1)` a side of the job's room frame looks at.
fn scene_side(scene_from_room: &Rotation3<f64>, name: &str) -> BenchResult<(usize, f64)> {
    let sign = if name.starts_with('-') { -1.0 } else { 1.0 };
    let axis = ["x", "y", "z"].iter().position(|a| name.ends_with(a)).ok_or("side name")?;
    let mut e = Vector3::zeros();
    e[axis] = sign;
    let d = scene_from_room * e;
    let a = d.iamax();
    Ok((a, d[a].signum()))
}

fn side_material(m: &SideMaterials, (axis, sign): (usize, f64)) -> Material {
    match (axis, sign > 0.0) {
        (0, false) => m.neg_x,
        (0, true) => m.pos_x,
        (1, false) => m.neg_y,
        (1, true) => m.pos_y,
        (2, false) => m.neg_z,
        _ => m.pos_z,
    }
}

/// The material attribute the rules should give a truth material (`None`: not one they can
/// tell, e.g. glass and mirror, reported but not counted).
fn expected_attribute(m: Material) -> Option<&'static str> {
    match m {
        Material::Textured => Some("textured"),
        Material::Featureless => Some("flat"),
        _ => None,
    }
}

/// Issue 5 point 6: how often the label and material rules are right on this render. Prints
/// one line per judged face and the counts; returns (right, judged) for labels and materials
/// and (found, truth) for the boxes.
fn label_report(
    result: &Value,
    scene: &RoomAudioScene,
    scene_from_room: &Rotation3<f64>,
) -> BenchResult<[(usize, usize); 3]> {
    let materials = scene.room.materials.unwrap_or(SideMaterials::uniform(Material::Textured));
    let (mut labels, mut attributes, mut boxes) = ((0, 0), (0, 0), (0, 0));
    let judge = |counts: &mut (usize, usize), right: bool| {
        counts.0 += usize::from(right);
        counts.1 += 1;
    };
    let names = |v: &Value| -> Vec<String> {
        v.as_array()
            .map(|a| a.iter().filter_map(|m| m.as_str().map(str::to_owned)).collect())
            .unwrap_or_default()
    };
    println!("\nlabels and materials (truth → rules):");
    let planes = result["planes"].as_array().cloned().unwrap_or_default();
    for p in planes.iter().filter(|p| p["role"] == "boundary") {
        let name = p["boundary"].as_str().ok_or("boundary name")?;
        let side = scene_side(scene_from_room, name)?;
        let want = match side {
            (2, s) if s < 0.0 => "floor",
            (2, _) => "ceiling",
            _ => "wall",
        };
        let got = p["label"].as_str().unwrap_or("?");
        judge(&mut labels, got == want);
        let truth = side_material(&materials, side);
        let got_m = names(&p["materials"]);
        let verdict = match expected_attribute(truth) {
            Some(a) => {
                judge(&mut attributes, got_m.iter().any(|g| g == a));
                if got_m.iter().any(|g| g == a) { "right" } else { "wrong" }
            }
            None => "not judged",
        };
        println!("- boundary plane {name}: {want} → {got}; {truth:?} → {got_m:?} ({verdict})");
    }
    let cuboids = result["cuboids"].as_array().cloned().unwrap_or_default();
    let truth_boxes = result["evaluation"]["cuboids"].as_array().cloned().unwrap_or_default();
    for (b, spec) in truth_boxes.iter().zip(&scene.boxes) {
        let want = b["label"].as_str().unwrap_or("?");
        let iou = b["iou"].as_f64().unwrap_or(0.0);
        let found = b["cuboid"]
            .as_u64()
            .filter(|_| iou >= 0.3)
            .and_then(|id| cuboids.iter().find(|c| c["id"].as_u64() == Some(id)));
        let got = found.and_then(|c| c["label"].as_str()).unwrap_or("not found");
        // A box with no cuboid is a failure of the geometry, not of the rules: counted apart.
        boxes.1 += 1;
        if found.is_some() {
            boxes.0 += 1;
            judge(&mut labels, got == want);
        }
        let truth = spec.material.unwrap_or(Material::Textured);
        let got_m = found.map(|c| names(&c["materials"])).unwrap_or_default();
        let verdict = match (expected_attribute(truth), found) {
            (Some(a), Some(_)) => {
                let right = got_m.iter().any(|g| g == a);
                judge(&mut attributes, right);
                if right { "right" } else { "wrong" }
            }
            (Some(_), None) => "not found",
            (None, _) => "not judged",
        };
        println!("- box {want} (IoU {iou:.2}): {want} → {got}; {truth:?} → {got_m:?} ({verdict})");
    }
    println!(
        "labels right: {} of {}; material attributes right: {} of {}; truth boxes found as a \
         cuboid: {} of {}",
        labels.0, labels.1, attributes.0, attributes.1, boxes.0, boxes.1
    );
    Ok([labels, attributes, boxes])
}

/// The aligned pair of one render, the truth along its rays and (when the job ran) the result.
struct Pair {
    top: RgbImage,
    bottom: RgbImage,
    truth: Vec<f32>,
    result: Option<Value>,
    scene_from_image: Rotation3<f64>,
}

/// Renders the variant, runs the whole vision stage and prints its stage times; with
/// `VISION_REUSE=1` loads the pair and truth a previous run left in `dir` instead.
fn prepare(scene: &RoomAudioScene, dir: &Path) -> BenchResult<Pair> {
    let (top_png, bottom_png, truth_f32) =
        (dir.join("aligned_top.png"), dir.join("aligned_bottom.png"), dir.join("truth.f32"));
    if std::env::var("VISION_REUSE").is_ok_and(|v| v == "1") && truth_f32.exists() {
        println!("(reusing the pair and truth in {})", dir.display());
        let truth = std::fs::read(&truth_f32)?
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        return Ok(Pair {
            top: image::open(&top_png)?.to_rgb8(),
            bottom: image::open(&bottom_png)?.to_rgb8(),
            truth,
            result: None,
            scene_from_image: Rotation3::identity(),
        });
    }
    let started = Instant::now();
    let files = avrecon::synth::room_files(scene)?;
    println!("render (pair, truth, audio): {:.1} s", started.elapsed().as_secs_f64());
    let file = |name: &str| -> BenchResult<Vec<u8>> {
        Ok(files.iter().find(|(n, _)| n == name).ok_or(format!("no {name}"))?.1.clone())
    };
    let mut manifest: Value = serde_json::from_slice(&file("manifest.json")?)?;
    manifest.as_object_mut().ok_or("manifest")?.remove("audio");
    let input = |part: &str| -> BenchResult<InputFile> {
        Ok(InputFile {
            part: part.into(),
            index: 0,
            media_type: "image/png".into(),
            data: file(&format!("{part}.png"))?,
        })
    };
    let inputs = JobInputs { manifest, files: vec![input("top")?, input("bottom")?] };

    // The whole vision stage, as a job runs it.
    let registry = avrecon::kinds::shipped();
    let pipeline = registry.get("room").ok_or("no room pipeline")?;
    let sink = MemorySink::default();
    let ctx = JobContext::new(&sink);
    let (started, cpu) = (Instant::now(), cpu_seconds());
    pipeline.run(&inputs, &ctx).map_err(|e| format!("the job failed: {e}"))?;
    let (wall, cpu) = (started.elapsed().as_secs_f64(), cpu_seconds() - cpu);
    let timings = ctx.finish_timings();
    let result: Value = serde_json::from_slice(&sink.take("result.json")?)?;
    std::fs::write(dir.join("result.json"), serde_json::to_vec_pretty(&result)?)?;
    println!("whole vision stage: {wall:.2} s wall, {cpu:.2} CPU-s; stage times (ms):");
    println!("| {} | total |", timings.keys().cloned().collect::<Vec<_>>().join(" | "));
    println!("|{}---|", "---|".repeat(timings.len()));
    let values: Vec<String> = timings.values().map(|t| t.to_string()).collect();
    println!("| {} | {} |", values.join(" | "), timings.values().sum::<u64>());

    // The pair the matcher saw, and the truth along its rays.
    let (top, bottom) = (sink.take("aligned_top.png")?, sink.take("aligned_bottom.png")?);
    std::fs::write(&top_png, &top)?;
    std::fs::write(&bottom_png, &bottom)?;
    let vision_scene = scene.vision_scene().ok_or("no vision scene")?;
    let scene_from_image =
        vision_scene.rig.camera.rotation() * room_from_camera(&result)?.inverse();
    let truth = apparent_range_image(&vision_scene, &scene_from_image)?;
    let bytes: Vec<u8> = truth.iter().flat_map(|t| t.to_le_bytes()).collect();
    std::fs::write(&truth_f32, bytes)?;
    Ok(Pair {
        top: image::load_from_memory(&top)?.to_rgb8(),
        bottom: image::load_from_memory(&bottom)?.to_rgb8(),
        truth,
        result: Some(result),
        scene_from_image,
    })
}

fn bench_size(width: usize, variant: &str, repeats: usize, root: &Path) -> BenchResult<()> {
    let height = width / 2;
    let dir = root.join(format!("{width}x{height}-{variant}"));
    std::fs::create_dir_all(&dir)?;
    let scene = variant_scene(width, variant)?;
    let baseline_m = scene.vision.as_ref().ok_or("no vision")?.camera.baseline_m;
    println!(
        "\n## {width}×{height}, {variant} (ypr {:?}°; load average before: {})",
        scene.vision.as_ref().ok_or("no vision")?.camera.ypr_deg,
        load_average()
    );
    let pair = prepare(&scene, &dir)?;
    let (top, bottom) = (&pair.top, &pair.bottom);
    transposed(top).save(dir.join("top_t.png"))?;
    transposed(bottom).save(dir.join("bottom_t.png"))?;

    // Our matcher and SGBM alternately, so that both see the same load; the best wall time of
    // each, with the CPU time of that run.
    let params: StereoParams = match std::env::var("STEREO_PARAMS") {
        Ok(json) => serde_json::from_str(&json)?,
        Err(_) => StereoParams::default(),
    };
    let (mut ours, mut ours_time) = (None, (f64::INFINITY, f64::NAN));
    let (mut sgbm, mut sgbm_time) = (None, (f64::INFINITY, f64::NAN));
    let mut sgbm_skipped = None;
    for _ in 0..repeats.max(1) {
        let (started, cpu) = (Instant::now(), cpu_seconds());
        let map = match_vertical(top, bottom, baseline_m, &params)?;
        let t = (started.elapsed().as_secs_f64(), cpu_seconds() - cpu);
        let disparities = map.max_disparity_rows + 1;
        if t.0 < ours_time.0 {
            ours_time = t;
        }
        ours = Some(map);
        if sgbm_skipped.is_some() {
            continue;
        }
        match run_sgbm(&dir, (width, height), disparities)? {
            Ok((info, map)) => {
                let seconds = info["seconds"].as_f64().unwrap_or(f64::NAN);
                if seconds < sgbm_time.0 {
                    sgbm_time = (seconds, info["cpu_seconds"].as_f64().unwrap_or(f64::NAN));
                }
                sgbm = Some((info, map));
            }
            Err(why) => sgbm_skipped = Some(why),
        }
    }
    let ours = ours.ok_or("no run")?;
    let disparities = ours.max_disparity_rows + 1;
    let pixels = (width * height) as f64;
    let searched = searched_candidates(width, height, baseline_m, &params);

    println!("\nmatchers on the aligned pair (load average after: {}):", load_average());
    println!(
        "| matcher | time | disparities | Mpx·disp/s | valid fraction (pixels) | median error | p90 error | within 2 % | within 5 % |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let ours_score = score(&ours, baseline_m, &pair.truth);
    print_score("ours (ZNCC WTA)", ours_time, pixels, disparities, &ours_score);
    match (sgbm, sgbm_skipped) {
        (Some((info, map)), _) => {
            let name = format!(
                "OpenCV {} StereoSGBM ({}, block {})",
                info["opencv"].as_str().unwrap_or("?"),
                info["mode"].as_str().unwrap_or("?"),
                info["block_size"]
            );
            let sgbm_score = score(&map, baseline_m, &pair.truth);
            print_score(&name, sgbm_time, pixels, map.max_disparity_rows, &sgbm_score);
            println!(
                "\nours / SGBM wall time: {:.2}, CPU time: {:.2}; ours searched {:.0} % of \
                 width·height·disparities (per-row range, polar caps skipped)",
                ours_time.0 / sgbm_time.0,
                ours_time.1 / sgbm_time.1,
                100.0 * searched / (pixels * disparities as f64)
            );
        }
        (None, why) => println!("| OpenCV StereoSGBM | skipped: {} |", why.unwrap_or_default()),
    }
    if let Some(result) = &pair.result {
        label_report(result, &scene, &pair.scene_from_image)?;
    }
    Ok(())
}

fn main() -> BenchResult<()> {
    let sizes: Vec<usize> = env_or("VISION_SIZES", "2048,3000")
        .split(',')
        .map(|s| s.trim().parse())
        .collect::<Result<_, _>>()?;
    let repeats: usize = env_or("VISION_REPEATS", "3").parse()?;
    let root = std::env::var_os("VISION_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("avrecon-vision-bench"));
    println!(
        "# vision benchmark: {SCENE}, {} threads, {} CPUs",
        rayon::current_num_threads(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    for width in sizes {
        if width % 2 != 0 {
            return Err(format!("width {width} must be even").into());
        }
        for variant in env_or("VISION_VARIANTS", "scene,level,materials").split(',') {
            bench_size(width, variant.trim(), repeats, &root)?;
        }
    }
    Ok(())
}
