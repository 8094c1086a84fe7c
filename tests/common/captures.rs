//! The captures the scale-out test (`tests/api_postgres/cluster.rs`) and bench
//! (`tests/bench/cluster.rs`) upload: the sonar prism from two views and a room from its impulse
//! responses, rendered by our simulators from `examples/`. Included by both with `#[path]`.

use std::path::Path;

/// A manifest and the file parts to upload with it.
pub type Capture = (String, Vec<(&'static str, Vec<u8>)>);

/// `sonar-prism-2views` and the audio-only room example `room_example` (e.g. `room-audio-s1`).
pub fn sonar_and_room(room_example: &str) -> Vec<Capture> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let read =
        |name: &str| std::fs::read_to_string(root.join(name).join("scene.json")).expect("scene");
    let file = |files: &[(String, Vec<u8>)], name: &str| {
        files.iter().find(|(n, _)| n == name).map(|(_, b)| b.clone()).expect(name)
    };
    let manifest = |files: &[(String, Vec<u8>)]| {
        String::from_utf8(file(files, "manifest.json")).expect("utf-8 manifest")
    };
    let sonar =
        avrecon::synth::sonar::SonarScene::from_json(&read("sonar-prism-2views")).expect("scene");
    let sonar =
        avrecon::synth::sonar::files(&avrecon::synth::sonar::render(&sonar).expect("renders"))
            .expect("files");
    let frames = sonar
        .iter()
        .filter(|(n, _)| n.starts_with("frame_"))
        .map(|(_, b)| ("frame", b.clone()))
        .collect();
    let room: avrecon::synth::room_audio::RoomAudioScene =
        serde_json::from_str(&read(room_example)).expect("scene");
    let room = avrecon::synth::room_files(&room).expect("renders");
    vec![(manifest(&sonar), frames), (manifest(&room), vec![("rir", file(&room, "rir.wav"))])]
}
