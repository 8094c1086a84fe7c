//! Every bad-input case of SPEC §2 and §3 through the API: each answers 4xx problem+json naming
//! the part or JSON pointer at fault, and leaves an earlier job untouched.

use std::io::Cursor;

use avrecon::core::formats::wav::{self, SampleFormat};
use serde_json::{Value, json};

use super::support::{TestApp, assert_problem, form, test_manifest};

fn png(width: u32, height: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(width, height, |x, y| {
        image::Rgb([(x * 7) as u8, (y * 3) as u8, 90])
    });
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).expect("png");
    out.into_inner()
}

fn grey_png(width: u32, height: u32) -> Vec<u8> {
    let img = image::GrayImage::from_fn(width, height, |x, y| image::Luma([((x + y) % 256) as u8]));
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).expect("png");
    out.into_inner()
}

/// A PNG that declares `width × height` in its IHDR and carries one tiny IDAT.
fn png_declaring(width: u32, height: u32) -> Vec<u8> {
    let mut bytes = png(8, 4);
    bytes[16..20].copy_from_slice(&width.to_be_bytes());
    bytes[20..24].copy_from_slice(&height.to_be_bytes());
    bytes
}

fn wav_bytes(channels: usize, frames: usize, format: SampleFormat) -> Vec<u8> {
    let data: Vec<Vec<f64>> = (0..channels)
        .map(|c| (0..frames).map(|i| ((i + c) as f64 * 0.01).sin() * 0.5).collect())
        .collect();
    wav::encode(&data, 48_000, format, channels > 2).expect("wav")
}

fn room_manifest(vision: bool, audio: bool) -> Value {
    let mut m = json!({"kind": "room"});
    if vision {
        m["vision"] = json!({"baseline_m": 0.2});
    }
    if audio {
        m["audio"] = json!({"array": {"positions_m": [[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, -0.05, 0.0]]},
                            "source_position_m": [1.0, 0.5, 0.0]});
    }
    m
}

fn sonar_manifest(views: usize) -> Value {
    let views: Vec<Value> = (0..views)
        .map(|i| json!({"frame": i, "pose": {"position_m": [0.0, 0.0, i as f64 * 0.1], "rotation": {"ypr_deg": [0.0, -10.0 * i as f64, 0.0]}}}))
        .collect();
    json!({"kind": "sonar", "sensor": {"range_min_m": 1.0, "range_max_m": 2.0, "azimuth_fov_deg": 30.0, "elevation_fov_deg": 14.0}, "views": views})
}

async fn expect(
    app: &TestApp,
    manifest: &Value,
    files: &[(&str, Vec<u8>)],
    status: u16,
    field: &str,
) -> Value {
    assert_problem(app.post_job(form(&manifest.to_string(), files)).await, status, field).await
}

#[tokio::test]
async fn malformed_requests_are_refused_and_other_jobs_survive() {
    let app = TestApp::spawn_with(0, |l| {
        l.max_part_bytes = 300_000;
        l.max_upload_bytes = 500_000;
        l.max_image_pixels = 2_000_000;
    })
    .await;
    let earlier =
        app.submit(form(&test_manifest(1, 0, json!({})), &[("data", b"keep me".to_vec())])).await;
    let earlier_id = earlier["id"].as_str().expect("id").to_owned();

    // Broken JSON, a manifest that is no object, unknown kinds and fields.
    let broken = app.post_job(form("{\"kind\": \"test\",", &[])).await;
    let body = assert_problem(broken, 400, "manifest").await;
    assert!(body["detail"].as_str().expect("detail").contains("line 1"), "{body}");
    assert_problem(app.post_job(form("[1, 2]", &[])).await, 422, "manifest").await;
    expect(&app, &json!({"steps": 1}), &[], 422, "/kind").await;
    expect(&app, &json!({"kind": "lidar"}), &[], 422, "/kind").await;
    expect(
        &app,
        &json!({"kind": "test", "steps": 1, "step_ms": 0, "colour": "red"}),
        &[],
        422,
        "/colour",
    )
    .await;
    expect(&app, &json!({"kind": "test", "steps": "many", "step_ms": 0}), &[], 422, "/steps").await;
    expect(&app, &json!({"kind": "test", "steps": 1, "step_ms": 0, "name": 5}), &[], 422, "/name")
        .await;
    expect(
        &app,
        &json!({"kind": "test", "steps": 1, "step_ms": 0}),
        &[("data", Vec::new())],
        422,
        "data",
    )
    .await;

    // No manifest, not multipart, a part without a sane name.
    let no_manifest = reqwest::multipart::Form::new()
        .part("data", reqwest::multipart::Part::bytes(b"x".to_vec()));
    assert_problem(app.post_job(no_manifest).await, 422, "manifest").await;
    let json_body = app
        .client
        .post(app.url("/v1/jobs"))
        .json(&json!({"kind": "test"}))
        .send()
        .await
        .expect("req");
    assert_problem(json_body, 415, "").await;
    let raw = app
        .client
        .post(app.url("/v1/jobs"))
        .header("content-type", "multipart/form-data; boundary=XYZ")
        .body("--XYZ\r\nContent-Disposition: form-data; name=\"manifest\"\r\n\r\n{}\r\n--XY")
        .send()
        .await
        .expect("req");
    assert_problem(raw, 400, "").await;

    // Size limits: one part, the whole request.
    let manifest = test_manifest(1, 0, json!({}));
    let big = app.post_job(form(&manifest, &[("data", vec![0u8; 300_001])])).await;
    assert_problem(big, 413, "data").await;
    let many = app
        .post_job(form(&manifest, &[("data", vec![0u8; 250_000]), ("data", vec![0u8; 250_000])]))
        .await;
    assert_eq!(many.status(), 413);

    // Room: images people get wrong.
    let room = room_manifest(true, false);
    expect(&app, &room, &[("top", png(64, 32))], 422, "bottom").await;
    expect(&app, &room, &[("top", png(64, 32)), ("bottom", png(128, 64))], 422, "bottom").await;
    expect(&app, &room, &[("top", png(60, 32)), ("bottom", png(60, 32))], 422, "top").await;
    let huge = expect(
        &app,
        &room,
        &[("top", png_declaring(40_000, 20_000)), ("bottom", png(64, 32))],
        422,
        "top",
    )
    .await;
    assert!(
        huge["detail"].as_str().unwrap_or_default().contains("limit")
            || huge.to_string().contains("over the limit"),
        "{huge}"
    );
    expect(
        &app,
        &room,
        &[("top", b"GIF89a\x01\x00\x01\x00".to_vec()), ("bottom", png(64, 32))],
        422,
        "top",
    )
    .await;
    expect(
        &app,
        &room,
        &[("top", b"definitely not an image".to_vec()), ("bottom", png(64, 32))],
        422,
        "top",
    )
    .await;
    let truncated_png = {
        let p = png(64, 32);
        p[..20].to_vec()
    };
    expect(&app, &room, &[("top", truncated_png), ("bottom", png(64, 32))], 422, "top").await;
    expect(
        &app,
        &json!({"kind": "room", "vision": {"baseline_m": -0.2}}),
        &[("top", png(64, 32)), ("bottom", png(64, 32))],
        422,
        "/vision/baseline_m",
    )
    .await;
    expect(
        &app,
        &json!({"kind": "room", "vision": {"baselin_m": 0.2}}),
        &[],
        422,
        "/vision/baselin_m",
    )
    .await;
    expect(&app, &json!({"kind": "room"}), &[], 422, "/").await;
    expect(
        &app,
        &room_manifest(false, true),
        &[("top", png(64, 32)), ("rir", wav_bytes(4, 4800, SampleFormat::F32))],
        422,
        "top",
    )
    .await;
    expect(
        &app,
        &room,
        &[("top", png(64, 32)), ("bottom", png(64, 32)), ("depth", png(64, 32))],
        422,
        "depth",
    )
    .await;

    // Room: impulse responses people get wrong.
    let audio = room_manifest(false, true);
    expect(&app, &audio, &[], 422, "rir").await;
    let wav4 = wav_bytes(4, 4800, SampleFormat::I24);
    let mut truncated = wav4.clone();
    truncated.truncate(wav4.len() / 2);
    let body = expect(&app, &audio, &[("rir", truncated)], 422, "rir").await;
    assert!(body.to_string().contains("truncated"), "{body}");
    let body =
        expect(&app, &audio, &[("rir", wav_bytes(3, 4800, SampleFormat::I16))], 422, "rir").await;
    assert!(body.to_string().contains("3 channels for an array of 4"), "{body}");
    let mono = wav_bytes(1, 4800, SampleFormat::F64);
    let stereo = wav_bytes(2, 4800, SampleFormat::F64);
    expect(
        &app,
        &audio,
        &[("rir", mono.clone()), ("rir", mono.clone()), ("rir", stereo), ("rir", mono.clone())],
        422,
        "rir[2]",
    )
    .await;
    let mut other_rate = mono.clone();
    other_rate[24..28].copy_from_slice(&44_100u32.to_le_bytes());
    other_rate[28..32].copy_from_slice(&(44_100u32 * 8).to_le_bytes());
    expect(
        &app,
        &audio,
        &[("rir", mono.clone()), ("rir", mono.clone()), ("rir", mono.clone()), ("rir", other_rate)],
        422,
        "rir[3]",
    )
    .await;
    expect(&app, &audio, &[("rir", png(64, 32))], 422, "rir").await;
    let low_rate =
        wav::encode(&vec![vec![0.1; 800]; 4], 8_000, SampleFormat::I16, true).expect("wav");
    let body = expect(&app, &audio, &[("rir", low_rate)], 422, "rir").await;
    assert!(body.to_string().contains("16 kHz"), "{body}");
    let mut absurd = wav_bytes(1, 10, SampleFormat::I16);
    absurd[22..24].copy_from_slice(&u16::MAX.to_le_bytes());
    expect(&app, &audio, &[("rir", absurd)], 422, "rir").await;
    let mut a = audio.clone();
    a["audio"]["array"] = json!({"preset": "dual-circle-49"});
    expect(&app, &a, &[("rir", wav4.clone())], 422, "/audio/array/preset").await;
    let mut a = audio.clone();
    a["audio"]["speed_of_sound_mps"] = json!(1500.0);
    expect(&app, &a, &[("rir", wav4.clone())], 422, "/audio/speed_of_sound_mps").await;
    let mut a = audio.clone();
    a["audio"]["array_rotation"] = json!({"quaternion_wxyz": [0.0, 0.0, 0.0, 0.0]});
    expect(&app, &a, &[("rir", wav4.clone())], 422, "/audio/array/rotation/quaternion_wxyz").await;
    let mut a = audio.clone();
    a["audio"]["source_pixel"] = json!([10, 10]);
    expect(&app, &a, &[("rir", wav4.clone())], 422, "/audio/source_pixel").await;
    // A correct audio upload passes, in every accepted format.
    for format in SampleFormat::ALL.into_iter().filter(|f| *f != SampleFormat::U8) {
        let good =
            app.post_job(form(&audio.to_string(), &[("rir", wav_bytes(4, 4800, format))])).await;
        assert_eq!(good.status(), 202, "{format:?}");
    }

    // Sonar: views and frames people get wrong.
    let two = [("frame", grey_png(32, 100)), ("frame", grey_png(32, 100))];
    expect(&app, &sonar_manifest(1), &two[..1], 422, "/views").await;
    let mut m = sonar_manifest(2);
    m["views"][1]["frame"] = json!(5);
    expect(&app, &m, &two, 422, "/views/1/frame").await;
    expect(
        &app,
        &sonar_manifest(2),
        &[("frame", grey_png(32, 100)), ("frame", png(32, 100))],
        422,
        "frame[1]",
    )
    .await;
    expect(
        &app,
        &sonar_manifest(2),
        &[("frame", grey_png(32, 100)), ("frame", grey_png(16, 100))],
        422,
        "frame[1]",
    )
    .await;
    let mut m = sonar_manifest(2);
    m["views"][0]["pose"]["rotation"] = json!({"quaternion_wxyz": [0.0, 0.0, 0.0, 0.0]});
    expect(&app, &m, &two, 422, "/views/0/pose/rotation/quaternion_wxyz").await;
    let mut m = sonar_manifest(2);
    m["views"][1]["pose"] = m["views"][0]["pose"].clone();
    expect(&app, &m, &two, 422, "/views/1/pose").await;
    let mut m = sonar_manifest(2);
    m["sensor"]["beam_azimuths_deg"] = json!([0.0, 1.0, 2.0]);
    expect(&app, &m, &two, 422, "frame[0]").await;
    let mut m = sonar_manifest(2);
    m["sensor"]["range_max_m"] = json!(0.5);
    expect(&app, &m, &two, 422, "/sensor/range_max_m").await;
    let mut m = sonar_manifest(2);
    m["views"][0]["aris_frame_index"] = json!(0);
    expect(&app, &m, &two, 422, "/views/0/aris_frame_index").await;
    for sigma in [json!(0.0), json!(-0.01), json!(5.0), json!("wide")] {
        let mut m = sonar_manifest(2);
        m["options"] = json!({ "sigma_m": sigma });
        expect(&app, &m, &two, 422, "/options/sigma_m").await;
    }
    let ok = app.post_job(form(&sonar_manifest(2).to_string(), &two)).await;
    assert_eq!(ok.status(), 202);

    // The earlier job is untouched by all of this, and still runs.
    app.drain().await;
    let job = app.get_json(&format!("/v1/jobs/{earlier_id}")).await;
    assert_eq!(job["status"], "succeeded");
    let result = app.get_json(&format!("/v1/jobs/{earlier_id}/result")).await;
    let digest = avrecon::storage::hex(&<sha2::Sha256 as sha2::Digest>::digest(b"keep me"));
    assert_eq!(result["inputs"][0], format!("data[0] {digest}"));
    let integrity = app.service.store.integrity_check().await.expect("db");
    assert_eq!(integrity, "ok");
    app.stop().await;
}

#[tokio::test]
async fn aris_recordings_are_checked_at_upload() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/aris/sample.aris");
    let Ok(aris) = std::fs::read(&path) else {
        eprintln!("skipped: {} not found", path.display());
        return;
    };
    let app = TestApp::spawn(0).await;
    let manifest = |k0: u32, k1: u32| {
        json!({"kind": "sonar", "views": [
            {"frame": 0, "aris_frame_index": k0, "pose": {"position_m": [0, 0, 0], "rotation": {"ypr_deg": [0, 0, 0]}}},
            {"frame": 0, "aris_frame_index": k1, "pose": {"position_m": [0.1, 0, 0], "rotation": {"ypr_deg": [5, 0, 0]}}}]})
    };
    let ok = app.post_job(form(&manifest(0, 5).to_string(), &[("frame", aris.clone())])).await;
    assert_eq!(ok.status(), 202);
    let body =
        expect(&app, &manifest(0, 6), &[("frame", aris.clone())], 422, "/views/1/aris_frame_index")
            .await;
    assert!(body.to_string().contains("6 frames"), "{body}");
    let cut = aris[..aris.len() - 5000].to_vec();
    expect(&app, &manifest(0, 1), &[("frame", cut)], 422, "frame[0]").await;
    let mut no_index = manifest(0, 1);
    no_index["views"][0].as_object_mut().expect("view").remove("aris_frame_index");
    expect(&app, &no_index, &[("frame", aris)], 422, "/views/0/aris_frame_index").await;
    app.stop().await;
}

/// Overwrite bytes at `offset` into the `data` chunk of a WAV file.
fn poke(wav: &mut [u8], offset: usize, bytes: &[u8]) {
    let data = wav.windows(4).position(|w| w == b"data").expect("data chunk") + 8;
    wav[data + offset..data + offset + bytes.len()].copy_from_slice(bytes);
}

#[tokio::test]
async fn room_audio_content_is_checked_at_upload() {
    let app = TestApp::spawn(0).await;
    let audio = room_manifest(false, true);
    let good = wav_bytes(4, 4800, SampleFormat::F32);
    // An earlier, valid job.
    let earlier = app.submit(form(&audio.to_string(), &[("rir", good.clone())])).await;

    // NaN and infinite samples in float files, named down to the sample.
    // (Our encoder refuses such samples, so they are written into the bytes afterwards.)
    for bad in [f64::NAN, f64::INFINITY] {
        let mut wav = wav_bytes(4, 4800, SampleFormat::F64);
        poke(&mut wav, (1234 * 4 + 2) * 8, &bad.to_le_bytes());
        let body = expect(&app, &audio, &[("rir", wav)], 422, "rir").await;
        assert!(body.to_string().contains("channel 2"), "{body}");
        assert!(body.to_string().contains("1234"), "{body}");
    }
    let mut mono_bad = wav_bytes(1, 4800, SampleFormat::F32);
    poke(&mut mono_bad, 7 * 4, &f32::NEG_INFINITY.to_le_bytes());
    let mono = wav_bytes(1, 4800, SampleFormat::F32);
    let files = [("rir", mono.clone()), ("rir", mono.clone()), ("rir", mono_bad), ("rir", mono)];
    expect(&app, &audio, &files, 422, "rir[2]").await;

    // Responses shorter than the direct sound plus the 25 ms window after it.
    let short = wav_bytes(4, 600, SampleFormat::I16);
    let body = expect(&app, &audio, &[("rir", short)], 422, "rir").await;
    assert!(body.to_string().contains("shorter than the analysis needs"), "{body}");

    // Positions outside any plausible room, or a loudspeaker inside the array.
    let mut far = audio.clone();
    far["audio"]["source_position_m"] = json!([1000.0, 0.0, 0.0]);
    expect(&app, &far, &[("rir", good.clone())], 422, "/audio/source_position_m").await;
    let mut inside = audio.clone();
    inside["audio"]["source_position_m"] = json!([0.02, 0.0, 0.0]);
    expect(&app, &inside, &[("rir", good.clone())], 422, "/audio/source_position_m").await;
    let mut array_far = audio.clone();
    array_far["audio"]["array_position_m"] = json!([0.0, -500.0, 0.0]);
    expect(&app, &array_far, &[("rir", good.clone())], 422, "/audio/array_position_m").await;

    // A sweep that is not shorter than the recording it was played into.
    let recording = wav_bytes(4, 4800, SampleFormat::F32);
    let sweep = wav_bytes(1, 4800, SampleFormat::F32);
    let body =
        expect(&app, &audio, &[("recording", recording.clone()), ("sweep", sweep)], 422, "sweep")
            .await;
    assert!(body.to_string().contains("not shorter than the recording"), "{body}");
    let mut nan_sweep = wav_bytes(1, 2400, SampleFormat::F32);
    poke(&mut nan_sweep, 5 * 4, &f32::NAN.to_le_bytes());
    expect(&app, &audio, &[("recording", recording), ("sweep", nan_sweep)], 422, "sweep").await;

    // A sweep band outside the sweep's Nyquist frequency, or given for impulse responses.
    let recording = wav_bytes(4, 4800, SampleFormat::F32);
    let sweep = wav_bytes(1, 2400, SampleFormat::F32);
    let mut band = audio.clone();
    band["audio"]["sweep_band_hz"] = json!([20.0, 96_000.0]);
    let parts = [("recording", recording), ("sweep", sweep)];
    expect(&app, &band, &parts, 422, "/audio/sweep_band_hz").await;
    band["audio"]["sweep_band_hz"] = json!([20.0, 20_000.0]);
    expect(&app, &band, &[("rir", good.clone())], 422, "/audio/sweep_band_hz").await;

    // Options out of range, and a planar array tilted out of its plane.
    for (key, value) in [("audio_window_ms", json!(1.0)), ("min_amplitude", json!(0.0))] {
        let mut bad = audio.clone();
        bad["options"] = json!({ key: value });
        expect(&app, &bad, &[("rir", good.clone())], 422, &format!("/options/{key}")).await;
    }
    let mut tilted = room_manifest(false, true);
    tilted["audio"]["array"] = json!({"preset": "dual-circle-48"});
    tilted["audio"]["array_rotation"] = json!({"ypr_deg": [0.0, 10.0, 0.0]});
    let wide = wav_bytes(48, 4800, SampleFormat::F32);
    expect(&app, &tilted, &[("rir", wide)], 422, "/audio/array_rotation").await;

    // The earlier job is untouched and still runs.
    app.drain().await;
    let id = earlier["id"].as_str().expect("id");
    let job = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert!(matches!(job["status"].as_str(), Some("succeeded" | "failed")), "{job}");
    assert_eq!(app.service.store.integrity_check().await.expect("db"), "ok");
    app.stop().await;
}
