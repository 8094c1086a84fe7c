//! Accuracy of the audio half of room jobs over noise realisations (issue 4 point 9), a bench
//! binary: `cargo bench --bench audio_accuracy` (`AUDIO_SEEDS`, default 6).
//!
//! The paper's four rooms (UR2, LR, MR2, S1; order 3, 30 dB SNR, diffuse tail, 0.1 s), each
//! with the planar `dual-circle-48` and `array_height_m`, and with the dual circle's rings split
//! 6 cm in height (a 3D array) without it (UR2 keeps it: its table shadows the floor echo), for
//! every seed: rendered by `synth room`, reconstructed by the job's own pipeline offline (as
//! `avrecon reconstruct` does), and read back from the result's `evaluation`. Prints one line per
//! job and the worst boundary error, phantom count and azimuth error per room and array.

use avrecon::cli::reconstruct::{ReconstructArgs, run};
use avrecon::config::Limits;
use avrecon::kinds::room::manifest::{ArrayPreset, ArraySpec};
use avrecon::synth::room_audio::{PaperRoom, paper_scene};
use avrecon::synth::room_files;
use serde_json::Value;

fn main() {
    let seeds: u64 = std::env::var("AUDIO_SEEDS").ok().and_then(|v| v.parse().ok()).unwrap_or(6);
    let planar = ArraySpec {
        preset: Some(ArrayPreset::DualCircle48),
        positions_m: None,
        frame: Default::default(),
    }
    .positions_m();
    let split: Vec<[f64; 3]> = planar
        .iter()
        .enumerate()
        .map(|(i, m)| [m[0], m[1], if i < 24 { 0.03 } else { -0.03 }])
        .collect();
    let dir = std::env::temp_dir().join(format!("avrecon-audio-accuracy-{}", std::process::id()));
    let registry = avrecon::kinds::shipped();
    println!(
        "| room | array | seeds | found (min) | worst boundary error | phantoms | worst azimuth error |"
    );
    println!("|---|---|---|---|---|---|---|");
    for room in PaperRoom::ALL {
        for (array, mics) in [("dual-circle-48 + height", &planar), ("split rings (3D)", &split)] {
            let (mut found, mut worst, mut phantoms, mut azimuth) =
                (6_u64, 0.0_f64, 0_u64, 0.0_f64);
            for seed in 1..=seeds {
                let mut scene = paper_scene(room, mics.clone());
                scene.length_s = 0.1;
                scene.noise.seed = seed;
                let files = room_files(&scene).expect("renders");
                let job = dir.join(format!("{}-{}-{seed}", room.name(), mics.len()));
                std::fs::create_dir_all(&job).expect("temp dir");
                for (name, bytes) in &files {
                    let mut bytes = bytes.clone();
                    if name == "manifest.json"
                        && array.starts_with("split")
                        && room != PaperRoom::Ur2
                    {
                        let mut m: Value = serde_json::from_slice(&bytes).expect("manifest");
                        m["audio"].as_object_mut().expect("audio").remove("array_height_m");
                        bytes = serde_json::to_vec(&m).expect("json");
                    }
                    std::fs::write(job.join(name), bytes).expect("write");
                }
                let args = ReconstructArgs {
                    manifest: job.join("manifest.json"),
                    inputs: vec![format!("rir={}", job.join("rir.wav").display())],
                    out: job.join("out"),
                    quiet: true,
                };
                run(&args, &registry, &Limits::default()).expect("the job runs");
                let result: Value = serde_json::from_slice(
                    &std::fs::read(job.join("out").join("result.json")).expect("result"),
                )
                .expect("json");
                let e = &result["evaluation"];
                found = found.min(e["found"].as_u64().unwrap_or(0));
                worst = worst.max(e["max_error_m"].as_f64().unwrap_or(f64::INFINITY));
                phantoms += e["phantoms"].as_u64().unwrap_or(0);
                azimuth = azimuth.max(e["max_azimuth_error_deg"].as_f64().unwrap_or(f64::INFINITY));
            }
            println!(
                "| {} | {array} | {seeds} | {found} | {:.1} mm | {phantoms} | {azimuth:.2}° |",
                room.name(),
                worst * 1e3
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
