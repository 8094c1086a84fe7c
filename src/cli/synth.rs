//! `avrecon synth sonar|room --scene S.json --out DIR`: render a synthetic capture with its
//! truth (SPEC §5) into a folder, ready for `avrecon reconstruct` or `curl -F`.
//!
//! `synth room` renders the audio half only: the scene is a
//! [`RoomAudioScene`](crate::synth::room_audio::RoomAudioScene) in JSON (its format is in the
//! module docs of [`crate::synth::room_audio`]; see `examples/room-audio-*/scene.json`). It
//! writes `rir.wav` (float32, `WAVE_FORMAT_EXTENSIBLE`, channel k = mic k), `manifest.json`
//! (an audio-only room manifest, everything relative to the array centre in the array's axes,
//! `time_zero: "emission"`, the truth inlined) and `truth.json` (SPEC §5, same frame).

use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Vector3};
use serde_json::json;

use crate::core::formats::wav::{self, SampleFormat};
use crate::jobs::manifest::room::{ArrayPreset, ArraySpec};
use crate::synth::room_audio::{RoomAudioScene, render_room_audio};
use crate::synth::sonar::{self, SonarScene};

#[derive(Debug, Clone, clap::Args)]
pub struct SynthArgs {
    #[command(subcommand)]
    pub kind: SynthKind,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum SynthKind {
    /// Imaging-sonar frames of meshes and primitives: frame_K.png, manifest.json, truth.json.
    Sonar {
        /// Scene description (JSON; see examples/sonar-*/scene.json).
        #[arg(long)]
        scene: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Room impulse responses of a shoebox room (audio only): rir.wav, manifest.json, truth.json.
    Room {
        /// Scene description (JSON; see examples/room-audio-*/scene.json).
        #[arg(long)]
        scene: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Render the scene and write its files. Returns the names written.
///
/// # Errors
/// A message naming what is wrong with the scene or the output folder.
pub fn run(args: &SynthArgs) -> Result<Vec<String>, String> {
    match &args.kind {
        SynthKind::Sonar { scene, out } => {
            let text = std::fs::read_to_string(scene)
                .map_err(|e| format!("reading {}: {e}", scene.display()))?;
            let scene =
                SonarScene::from_json(&text).map_err(|e| format!("{}: {e}", scene.display()))?;
            let capture = sonar::render(&scene).map_err(|e| e.to_string())?;
            let files = sonar::files(&capture).map_err(|e| e.to_string())?;
            write_files(out, files)
        }
        SynthKind::Room { scene, out } => {
            let text = std::fs::read_to_string(scene)
                .map_err(|e| format!("reading {}: {e}", scene.display()))?;
            let scene: RoomAudioScene =
                serde_json::from_str(&text).map_err(|e| format!("{}: {e}", scene.display()))?;
            write_files(out, room_files(&scene)?)
        }
    }
}

fn write_files(out: &Path, files: Vec<(String, Vec<u8>)>) -> Result<Vec<String>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    let mut names = Vec::with_capacity(files.len());
    for (name, bytes) in files {
        std::fs::write(out.join(&name), bytes).map_err(|e| format!("writing {name}: {e}"))?;
        names.push(name);
    }
    Ok(names)
}

/// The files of `synth room`: `rir.wav`, `manifest.json`, `truth.json` (module docs).
///
/// # Errors
/// A message naming what is wrong with the scene.
pub fn room_files(scene: &RoomAudioScene) -> Result<Vec<(String, Vec<u8>)>, String> {
    let audio = render_room_audio(scene).map_err(|e| e.to_string())?;
    let rir = wav::encode(&audio.channels, audio.sample_rate_hz, SampleFormat::F32, true)
        .map_err(|e| e.to_string())?;
    let room_from_array =
        scene.array.rotation.rotation().map_err(|e| format!("array rotation: {e}"))?;
    let centre = scene.array.centre_m;
    let to_array = |p: [f64; 3]| array_from_room(&room_from_array, centre, p);
    let aabb =
        |min_m: [f64; 3], max_m: [f64; 3]| box_in_array(&room_from_array, centre, min_m, max_m);
    let (room_min, room_max) = aabb(scene.room.min_m, scene.room.max_m);
    let boxes: Vec<serde_json::Value> = scene
        .boxes
        .iter()
        .map(|b| {
            let (min_m, max_m) = aabb(b.min_m, b.max_m);
            json!({"min_m": min_m, "max_m": max_m, "label": null, "material": null})
        })
        .collect();
    let source_m = to_array(scene.source_m);
    let truth = json!({
        "room": {"min_m": room_min, "max_m": room_max},
        "boxes": boxes,
        "array_centre_m": [0.0, 0.0, 0.0],
        "source_m": source_m,
    });
    let preset = ArraySpec { preset: Some(ArrayPreset::DualCircle48), positions_m: None };
    let is_preset = preset.positions_m().len() == scene.array.mics_m.len()
        && preset
            .positions_m()
            .iter()
            .zip(&scene.array.mics_m)
            .all(|(a, b)| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9));
    let array = if is_preset {
        json!({"preset": "dual-circle-48"})
    } else {
        json!({"positions_m": scene.array.mics_m})
    };
    let mut audio_block = json!({
        "array": array,
        "source_position_m": source_m,
        "speed_of_sound_mps": scene.speed_of_sound_mps,
        "time_zero": "emission",
    });
    // The floor is below the array only when the array is upright.
    let upright = (room_from_array * Vector3::z() - Vector3::z()).norm() < 1e-9;
    let height = centre[2] - scene.room.min_m[2];
    if upright && height > 0.0 {
        audio_block["array_height_m"] = json!(height);
    }
    let mut manifest = json!({"kind": "room", "audio": audio_block, "truth": truth});
    if let Some(name) = &scene.name {
        manifest["name"] = json!(name);
    }
    let pretty = |v: &serde_json::Value| serde_json::to_vec_pretty(v).map_err(|e| e.to_string());
    Ok(vec![
        ("rir.wav".to_owned(), rir),
        ("manifest.json".to_owned(), pretty(&manifest)?),
        ("truth.json".to_owned(), pretty(&truth)?),
    ])
}

/// `p_in_array = Rᵀ (p_in_room − centre)`.
fn array_from_room(room_from_array: &Rotation3<f64>, centre: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let v = room_from_array.inverse() * (Vector3::from(p) - Vector3::from(centre));
    [v.x, v.y, v.z]
}

/// The axis-aligned bounds, in the array frame, of a room-frame box (exact when the array's
/// axes are the room's, as SPEC §3 asks of audio-only jobs).
fn box_in_array(
    room_from_array: &Rotation3<f64>,
    centre: [f64; 3],
    min_m: [f64; 3],
    max_m: [f64; 3],
) -> ([f64; 3], [f64; 3]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for k in 0..8 {
        let corner = [
            if k & 1 == 0 { min_m[0] } else { max_m[0] },
            if k & 2 == 0 { min_m[1] } else { max_m[1] },
            if k & 4 == 0 { min_m[2] } else { max_m[2] },
        ];
        let p = array_from_room(room_from_array, centre, corner);
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}
