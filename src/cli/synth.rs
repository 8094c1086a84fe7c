//! `avrecon synth sonar|room --scene S.json --out DIR`: render a synthetic capture with its
//! truth (SPEC §5) into a folder, ready for `avrecon reconstruct` or `curl -F`.
//!
//! `synth room`: the scene is a [`RoomAudioScene`] in JSON, rendered by
//! [`crate::synth::room_files`] (its module docs say what it writes).

use std::path::{Path, PathBuf};

use crate::synth::room_audio::RoomAudioScene;
use crate::synth::room_files;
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
    /// A shoebox room: rir.wav, manifest.json, truth.json, and top.png + bottom.png when the
    /// scene has a vision block.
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
