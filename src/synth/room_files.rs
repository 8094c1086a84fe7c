//! The files of a synthetic room capture (`avrecon synth room`, the demo jobs, the tests): the scene is a [`RoomAudioScene`](crate::synth::room_audio::RoomAudioScene)
//! in JSON (its format is in the module docs of [`crate::synth::room_audio`]; see
//! `examples/room-audio-*/scene.json` and `examples/room-vision-small/scene.json`). It writes
//! `rir.wav` (float32, `WAVE_FORMAT_EXTENSIBLE`, channel k = mic k), `manifest.json` and
//! `truth.json` (SPEC §5, in the frame the job's result will use).
//!
//! Without a `vision` block the manifest is audio-only: everything relative to the array centre
//! in the scene's axes (with `array_rotation` when the array is turned in the scene),
//! `time_zero: "emission"`, the truth inlined. With one, the ray tracer
//! also writes `top.png` and `bottom.png`, and the manifest has both halves in the vision room
//! frame (origin at the top camera, z up, +y the wall axis nearest the top camera's forward
//! direction): `vision.baseline_m`, and the audio block with `array_position_m`,
//! `array_rotation` and `source_position_m` in that frame; the truth is in that frame too. With
//! `vision.draw_sensors` the cameras see the array and the loudspeaker, and the manifest gives
//! them as `array_pixel` and `source_pixel` of the top image instead. For a vision-only job,
//! drop the manifest's `audio` block and upload `top` and `bottom` alone.

use nalgebra::{Rotation3, Vector3};
use serde_json::json;

use crate::core::formats::wav::{self, SampleFormat};
use crate::core::vision::equirect::Equirect;
use crate::kinds::room::manifest::{ArrayPreset, ArraySpec, DEFAULT_AUDIO_WINDOW_MS};
use crate::synth::room_audio::{RoomAudioScene, render_room_audio};
use crate::synth::room_vision::render_stereo_pair;

/// The files of `synth room`: `rir.wav`, `manifest.json`, `truth.json`, and `top.png`,
/// `bottom.png` for a scene with vision (module docs).
///
/// # Errors
/// A message naming what is wrong with the scene.
pub fn room_files(scene: &RoomAudioScene) -> Result<Vec<(String, Vec<u8>)>, String> {
    let files = audio_room_files(scene)?;
    if scene.vision.is_some() { vision_room_files(scene, files) } else { Ok(files) }
}

fn audio_room_files(scene: &RoomAudioScene) -> Result<Vec<(String, Vec<u8>)>, String> {
    let audio = render_room_audio(scene).map_err(|e| e.to_string())?;
    let rir = wav::encode(&audio.channels, audio.sample_rate_hz, SampleFormat::F32, true)
        .map_err(|e| e.to_string())?;
    let room_from_array =
        scene.array.rotation.rotation().map_err(|e| format!("array rotation: {e}"))?;
    let centre = scene.array.centre_m;
    // The job's room frame: the scene's axes, origin at the array centre (SPEC §3).
    let to_array = |p: [f64; 3]| [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
    let aabb = |min_m: [f64; 3], max_m: [f64; 3]| (to_array(min_m), to_array(max_m));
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
    let preset = ArraySpec {
        preset: Some(ArrayPreset::DualCircle48),
        positions_m: None,
        frame: Default::default(),
    };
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
    if room_from_array.angle() > 1e-12 {
        audio_block["array_rotation"] =
            serde_json::to_value(scene.array.rotation).map_err(|e| e.to_string())?;
    }
    // The floor is below the array only when the array is upright.
    let upright = (room_from_array * Vector3::z() - Vector3::z()).norm() < 1e-9;
    let height = centre[2] - scene.room.min_m[2];
    if upright && height > 0.0 {
        audio_block["array_height_m"] = json!(height);
    }
    let mut manifest = json!({"kind": "room", "audio": audio_block, "truth": truth});
    if let Some(ms) = audio_window_for(&room_min, &room_max, &source_m, scene.speed_of_sound_mps) {
        manifest["options"] = json!({"audio_window_ms": ms});
    }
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

/// The analysis window a room needs when the default 25 ms after the direct sound would miss
/// a wall's first-order echo (a hall): the latest wall echo's delay after the direct sound plus
/// 5 ms, rounded up to 5 ms; `None` when the default suffices. Positions relative to the array
/// centre, in the room's axes.
fn audio_window_for(
    min_m: &[f64; 3],
    max_m: &[f64; 3],
    source_m: &[f64; 3],
    c: f64,
) -> Option<f64> {
    let norm = |p: [f64; 3]| p.iter().map(|v| v * v).sum::<f64>().sqrt();
    let latest_s = (0..3)
        .flat_map(|a| [min_m[a], max_m[a]].map(move |wall| (a, wall)))
        .map(|(a, wall)| {
            let mut image = *source_m;
            image[a] = 2.0 * wall - source_m[a];
            (norm(image) - norm(*source_m)) / c
        })
        .fold(0.0, f64::max);
    let needed_ms = (latest_s * 1e3 + 5.0) / 5.0;
    let needed_ms = needed_ms.ceil() * 5.0;
    (needed_ms > DEFAULT_AUDIO_WINDOW_MS).then_some(needed_ms)
}

/// The rotation from the scene's room frame to the job's (SPEC §1): +y the wall axis nearest
/// the camera's forward direction, z kept, x = y × z.
fn aligned_from_scene(camera_forward: Vector3<f64>) -> Rotation3<f64> {
    let candidates = [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y()];
    let forward = candidates
        .into_iter()
        .max_by(|a, b| a.dot(&camera_forward).total_cmp(&b.dot(&camera_forward)))
        .unwrap_or(Vector3::y());
    let x = forward.cross(&Vector3::z());
    let m = nalgebra::Matrix3::from_rows(&[
        x.transpose(),
        forward.transpose(),
        Vector3::z().transpose(),
    ]);
    Rotation3::from_matrix_unchecked(m)
}

/// Adds `top.png` and `bottom.png` and rewrites `manifest.json` and `truth.json` in the
/// vision room frame (module docs).
fn vision_room_files(
    scene: &RoomAudioScene,
    mut files: Vec<(String, Vec<u8>)>,
) -> Result<Vec<(String, Vec<u8>)>, String> {
    let vision_scene = scene.vision_scene().ok_or("the scene has no vision block")?;
    let render = render_stereo_pair(&vision_scene).map_err(|e| e.to_string())?;
    let camera = &vision_scene.rig.camera;
    let room_from_camera = camera.rotation();
    let aligned = aligned_from_scene(room_from_camera * Vector3::y());
    let origin = Vector3::from(camera.position_m);
    let to_job = |p: [f64; 3]| {
        let q = aligned * (Vector3::from(p) - origin);
        [q.x, q.y, q.z]
    };
    let aabb = |min_m: [f64; 3], max_m: [f64; 3]| {
        let (a, b) = (to_job(min_m), to_job(max_m));
        ([0, 1, 2].map(|i| a[i].min(b[i])), [0, 1, 2].map(|i| a[i].max(b[i])))
    };
    let (room_min, room_max) = aabb(scene.room.min_m, scene.room.max_m);
    let boxes: Vec<serde_json::Value> = vision_scene
        .boxes
        .iter()
        .map(|b| {
            let (min_m, max_m) = aabb(b.min_m, b.max_m);
            json!({"min_m": min_m, "max_m": max_m, "label": b.label, "material": b.material})
        })
        .collect();
    let array_m = to_job(scene.array.centre_m);
    let source_m = to_job(scene.source_m);
    let truth = json!({
        "room": {"min_m": room_min, "max_m": room_max},
        "boxes": boxes,
        "array_centre_m": array_m,
        "source_m": source_m,
    });
    // The audio block of the audio-only manifest, placed in the job frame.
    let audio_only: serde_json::Value = files
        .iter()
        .find(|(n, _)| n == "manifest.json")
        .and_then(|(_, bytes)| serde_json::from_slice(bytes).ok())
        .ok_or("the audio manifest is missing")?;
    let mut audio = audio_only["audio"].clone();
    let room_from_array =
        scene.array.rotation.rotation().map_err(|e| format!("array rotation: {e}"))?;
    let job_from_array = aligned * room_from_array;
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&job_from_array);
    audio["array_position_m"] = json!(array_m);
    audio["array_rotation"] = json!({"quaternion_wxyz": [q.w, q.i, q.j, q.k]});
    audio["source_position_m"] = json!(source_m);
    if let Some(obj) = audio.as_object_mut() {
        obj.remove("array_height_m");
    }
    // Sensors drawn for the cameras: the job finds them from their pixels in the top image.
    if scene.vision.as_ref().is_some_and(|v| v.draw_sensors) {
        let image = Equirect::new(camera.width, camera.height);
        let pixel = |p: [f64; 3]| {
            let d = room_from_camera.inverse() * (Vector3::from(p) - origin);
            image.pixel(&d).map(|(u, v)| json!([u, v])).ok_or("a sensor at the camera")
        };
        audio["array_pixel"] = pixel(scene.array.centre_m)?;
        audio["source_pixel"] = pixel(scene.source_m)?;
        if let Some(obj) = audio.as_object_mut() {
            obj.remove("array_position_m");
            obj.remove("source_position_m");
        }
    }
    let mut manifest = json!({
        "kind": "room",
        "vision": {"baseline_m": camera.baseline_m},
        "audio": audio,
        "truth": truth,
    });
    if let Some(name) = &scene.name {
        manifest["name"] = json!(name);
    }
    let pretty = |v: &serde_json::Value| serde_json::to_vec_pretty(v).map_err(|e| e.to_string());
    let encode = |image: &image::RgbImage| {
        let mut out = std::io::Cursor::new(Vec::new());
        image.write_to(&mut out, image::ImageFormat::Png).map_err(|e| e.to_string())?;
        Ok::<_, String>(out.into_inner())
    };
    files.retain(|(n, _)| n != "manifest.json" && n != "truth.json");
    files.push(("top.png".to_owned(), encode(&render.top)?));
    files.push(("bottom.png".to_owned(), encode(&render.bottom)?));
    files.push(("manifest.json".to_owned(), pretty(&manifest)?));
    files.push(("truth.json".to_owned(), pretty(&truth)?));
    Ok(files)
}
