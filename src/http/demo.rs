//! `/v1/examples`: the built-in example scenes. The service synthesises their captures itself
//! (the scenes of `examples/` are embedded), offers each file for download, and runs a demo job
//! from one with `POST /v1/examples/{name}/jobs`, through the same intake as an upload
//! ([`crate::jobs::JobService::create`]), so a newcomer sees a model in one click.
//!
//! Rendering is deterministic (seeded), so each example is rendered once per process, on a
//! blocking thread, and kept in memory (a few hundred kilobytes to a megabyte each).

use std::sync::OnceLock;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use super::AppState;
use super::auth::Caller;
use super::error::ApiError;
use super::jobs::created_response;
use crate::core::formats::sniff_media_type;
use crate::jobs::pipeline::UploadedPart;
use crate::jobs::service::CreateRequest;
use crate::synth::room_audio::RoomAudioScene;
use crate::synth::sonar::{self, SonarScene};

/// The synthesiser an example needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Synth {
    Sonar,
    RoomAudio,
}

impl Synth {
    const fn kind(self) -> &'static str {
        match self {
            Self::Sonar => "sonar",
            Self::RoomAudio => "room",
        }
    }
}

/// One built-in example: small scenes whose jobs finish in about a second.
struct Example {
    name: &'static str,
    title: &'static str,
    synth: Synth,
    scene_json: &'static str,
}

const EXAMPLES: &[Example] = &[
    Example {
        name: "sonar-prism-3views",
        title: "Imaging sonar: the paper's triangular prism seen from three poses",
        synth: Synth::Sonar,
        scene_json: include_str!("../../examples/sonar-prism-3views/scene.json"),
    },
    Example {
        name: "room-audio-ur2",
        title: "Room from sound: impulse responses of the UR2 room on a 48-mic array",
        synth: Synth::RoomAudio,
        scene_json: include_str!("../../examples/room-audio-ur2/scene.json"),
    },
];

/// A rendered capture: `(file name, bytes)`, manifest and truth included.
type Capture = Result<Vec<(String, Vec<u8>)>, String>;

fn render(example: &Example) -> Capture {
    match example.synth {
        Synth::Sonar => {
            let scene = SonarScene::from_json(example.scene_json).map_err(|e| e.to_string())?;
            let capture = sonar::render(&scene).map_err(|e| e.to_string())?;
            sonar::files(&capture).map_err(|e| e.to_string())
        }
        Synth::RoomAudio => {
            let scene: RoomAudioScene =
                serde_json::from_str(example.scene_json).map_err(|e| e.to_string())?;
            crate::synth::room_files(&scene)
        }
    }
}

/// The capture of example `index`, rendered on first use on a blocking thread.
async fn capture(index: usize) -> Result<&'static [(String, Vec<u8>)], ApiError> {
    static CAPTURES: [OnceLock<Capture>; EXAMPLES.len()] = [const { OnceLock::new() }; 2];
    let cell = &CAPTURES[index];
    if cell.get().is_none() {
        let rendered = tokio::task::spawn_blocking(move || render(&EXAMPLES[index]))
            .await
            .unwrap_or_else(|e| Err(format!("the renderer stopped: {e}")));
        let _ = cell.set(rendered);
    }
    match cell.get() {
        Some(Ok(files)) => Ok(files),
        Some(Err(e)) => {
            tracing::error!(example = EXAMPLES[index].name, error = %e, "cannot render example");
            Err(internal("the example could not be rendered"))
        }
        None => Err(internal("the example is not rendered")),
    }
}

fn internal(detail: &str) -> ApiError {
    ApiError::new(500, "internal", "Internal error", detail)
}

fn find(name: &str) -> Result<usize, ApiError> {
    EXAMPLES
        .iter()
        .position(|e| e.name == name)
        .ok_or_else(|| ApiError::not_found(&format!("example {name:?}")))
}

/// The multipart part a synthesised file is uploaded as (`None`: not uploaded, e.g. truth.json,
/// whose content the manifest already carries).
fn part_of(file: &str) -> Option<&'static str> {
    if file == "manifest.json" {
        Some("manifest")
    } else if file.starts_with("frame_") {
        Some("frame")
    } else if file.starts_with("rir") {
        Some("rir")
    } else if file.starts_with("top") {
        Some("top")
    } else if file.starts_with("bottom") {
        Some("bottom")
    } else {
        None
    }
}

/// `frame_10.png` after `frame_9.png`: part order is view order.
fn file_order(name: &str) -> (String, u64) {
    let stem = name.split('.').next().unwrap_or(name);
    match stem.rsplit_once('_') {
        Some((base, n)) if n.chars().all(|c| c.is_ascii_digit()) => {
            (base.to_owned(), n.parse().unwrap_or(u64::MAX))
        }
        _ => (stem.to_owned(), 0),
    }
}

fn media_type_of(file: &str, bytes: &[u8]) -> &'static str {
    if file.ends_with(".json") {
        "application/json"
    } else if file.ends_with(".wav") {
        "audio/wav"
    } else {
        sniff_media_type(&bytes[..bytes.len().min(64)])
    }
}

#[derive(Debug, Serialize)]
pub struct ExampleFile {
    pub name: String,
    pub part: Option<&'static str>,
    pub media_type: &'static str,
    pub bytes: u64,
    pub href: String,
}

#[derive(Debug, Serialize)]
pub struct ExampleLinks {
    pub jobs: String,
}

#[derive(Debug, Serialize)]
pub struct ExampleView {
    pub name: &'static str,
    pub kind: &'static str,
    pub title: &'static str,
    pub files: Vec<ExampleFile>,
    pub links: ExampleLinks,
}

fn sorted(files: &[(String, Vec<u8>)]) -> Vec<&(String, Vec<u8>)> {
    let mut files: Vec<_> = files.iter().collect();
    files.sort_by_key(|(name, _)| file_order(name));
    files
}

pub async fn list() -> Result<Json<Vec<ExampleView>>, ApiError> {
    let mut views = Vec::with_capacity(EXAMPLES.len());
    for (index, example) in EXAMPLES.iter().enumerate() {
        let files = sorted(capture(index).await?)
            .into_iter()
            .map(|(name, bytes)| ExampleFile {
                name: name.clone(),
                part: part_of(name),
                media_type: media_type_of(name, bytes),
                bytes: bytes.len() as u64,
                href: format!("/v1/examples/{}/{name}", example.name),
            })
            .collect();
        views.push(ExampleView {
            name: example.name,
            kind: example.synth.kind(),
            title: example.title,
            files,
            links: ExampleLinks { jobs: format!("/v1/examples/{}/jobs", example.name) },
        });
    }
    Ok(Json(views))
}

pub async fn file(Path((name, file)): Path<(String, String)>) -> Result<Response, ApiError> {
    let index = find(&name)?;
    let files = capture(index).await?;
    let Some((_, bytes)) = files.iter().find(|(n, _)| *n == file) else {
        return Err(ApiError::not_found(&format!("file {file:?} of example {name:?}")));
    };
    let mut response = bytes.clone().into_response();
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(media_type_of(&file, bytes)));
    // `file` is one of our own names (checked above), so it is safe in the header.
    if let Ok(disposition) = HeaderValue::from_str(&format!("attachment; filename=\"{file}\"")) {
        headers.insert(header::CONTENT_DISPOSITION, disposition);
    }
    Ok(response)
}

/// Run a job from example `name`: its synthesised capture goes through the upload intake.
pub async fn run(
    State(state): State<AppState>,
    caller: Caller,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    let index = find(&name)?;
    super::jobs::refuse_when_disk_is_low(&state)?;
    let files = capture(index).await?;
    let io = |e: std::io::Error| {
        tracing::error!(error = %e, "cannot stage the example capture");
        internal("the example could not be staged")
    };
    tokio::fs::create_dir_all(&state.upload_dir).await.map_err(io)?;
    let dir =
        tempfile::Builder::new().prefix("example-").tempdir_in(&state.upload_dir).map_err(io)?;
    let mut manifest = None;
    let mut parts: Vec<UploadedPart> = Vec::new();
    for (file, bytes) in sorted(files) {
        match part_of(file) {
            Some("manifest") => manifest = Some(bytes.clone()),
            Some(part) => {
                let path = dir.path().join(format!("part-{}", parts.len()));
                tokio::fs::write(&path, bytes).await.map_err(io)?;
                let index = parts.iter().filter(|p| p.part == part).count() as u32;
                parts.push(UploadedPart {
                    part: part.to_owned(),
                    index,
                    path,
                    bytes: bytes.len() as u64,
                    media_type: sniff_media_type(&bytes[..bytes.len().min(64)]).to_owned(),
                });
            }
            None => {}
        }
    }
    let manifest = manifest.ok_or_else(|| internal("the example has no manifest"))?;
    let request =
        CreateRequest { owner: &caller.0, manifest: &manifest, parts: &parts, idempotency: None };
    let outcome = state.service.create(request).await;
    drop(dir);
    created_response(&state, outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_example_renders_with_a_manifest_and_parts() {
        for example in EXAMPLES {
            let files = render(example).expect("renders");
            let parts: Vec<_> = files.iter().filter_map(|(n, _)| part_of(n)).collect();
            assert!(parts.contains(&"manifest"), "{}", example.name);
            assert!(parts.len() >= 2, "{}: {parts:?}", example.name);
        }
    }

    #[test]
    fn frames_sort_by_number() {
        let names = ["frame_10.png", "frame_2.png", "manifest.json", "frame_0.png"];
        let mut sorted: Vec<_> = names.to_vec();
        sorted.sort_by_key(|n| file_order(n));
        assert_eq!(sorted, ["frame_0.png", "frame_2.png", "frame_10.png", "manifest.json"]);
    }
}
