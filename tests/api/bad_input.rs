//! Every bad-input case of SPEC §2 and §3 through the API: each answers 4xx problem+json naming
//! the part or JSON pointer at fault, and leaves an earlier job untouched.

use std::io::Cursor;

use avrecon::core::formats::wav::{self, SampleFormat};
use serde_json::{Value, json};

use super::support::{TestApp, form, schema_errors, test_manifest};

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

/// How a case's request is sent.
enum Request {
    /// Multipart: a manifest part (as text) and file parts.
    Form(String, Vec<(&'static str, Vec<u8>)>),
    /// Multipart built by hand (parts a [`form`] cannot make).
    Multipart(fn() -> reqwest::multipart::Form),
    /// A JSON body, not multipart.
    Json(Value),
    /// Raw bytes with a content type.
    Raw(&'static str, &'static str),
}

/// A condition on a problem, with what it means.
type ProblemCheck = (&'static str, fn(&Value) -> bool);

/// What must come back.
enum Expect {
    /// problem+json with this status, naming `field` among its errors (any field when empty),
    /// and, when given, a condition on the problem.
    Problem(u16, String, Option<ProblemCheck>),
    /// Only this status (the body may come from the transport's limit).
    Status(u16),
}

/// One bad-input case, named.
struct Case {
    name: String,
    request: Request,
    expect: Expect,
}

fn case(
    name: impl Into<String>,
    manifest: &Value,
    files: &[(&'static str, Vec<u8>)],
    status: u16,
    field: &str,
) -> Case {
    Case {
        name: name.into(),
        request: Request::Form(manifest.to_string(), files.to_vec()),
        expect: Expect::Problem(status, field.to_owned(), None),
    }
}

impl Case {
    /// The same case whose problem must also satisfy `check` (described by `what`).
    fn and(mut self, what: &'static str, check: fn(&Value) -> bool) -> Self {
        if let Expect::Problem(_, _, extra) = &mut self.expect {
            *extra = Some((what, check));
        }
        self
    }
}

/// The body's whole text contains `needle`.
fn says(body: &Value, needle: &str) -> bool {
    body.to_string().contains(needle)
}

/// Send `case`; `Err` says how the answer differs from what it expects.
async fn outcome(app: &TestApp, case: Case) -> Result<(), String> {
    let url = app.url("/v1/jobs");
    let request = match case.request {
        Request::Form(manifest, files) => app.client.post(&url).multipart(form(&manifest, &files)),
        Request::Multipart(make) => app.client.post(&url).multipart(make()),
        Request::Json(body) => app.client.post(&url).json(&body),
        Request::Raw(content_type, body) => {
            app.client.post(&url).header("content-type", content_type).body(body)
        }
    };
    let response = request.send().await.map_err(|e| format!("request failed: {e}"))?;
    let got = response.status().as_u16();
    let (status, field, extra) = match case.expect {
        Expect::Status(status) if got == status => return Ok(()),
        Expect::Status(status) => return Err(format!("status {got}, want {status}")),
        Expect::Problem(status, field, extra) => (status, field, extra),
    };
    let content_type = super::support::content_type(&response);
    let text = response.text().await.map_err(|e| format!("no body: {e}"))?;
    let mut why = Vec::new();
    if got != status {
        why.push(format!("status {got}, want {status}"));
    }
    if content_type != "application/problem+json" {
        why.push(format!("content type {content_type:?}"));
    }
    match serde_json::from_str::<Value>(&text) {
        Err(e) => why.push(format!("not JSON ({e}): {text:.200}")),
        Ok(body) => {
            let schema = schema_errors(&body, "Problem");
            if !schema.is_empty() {
                why.push(format!("not a Problem: {schema:?}"));
            }
            if body["status"] != status {
                why.push(format!("body status {}", body["status"]));
            }
            let fields: Vec<&str> = body["errors"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|e| e["field"].as_str())
                .collect();
            if !field.is_empty() && !fields.contains(&field.as_str()) {
                why.push(format!("no error for {field:?} (fields {fields:?})"));
            }
            if let Some((what, check)) = extra
                && !check(&body)
            {
                why.push(format!("the problem does not say {what}"));
            }
            if !why.is_empty() {
                why.push(format!("body {body}"));
            }
        }
    }
    if why.is_empty() { Ok(()) } else { Err(why.join("; ")) }
}

/// Send every case (all of them, whatever fails); the failure names each failing case and why.
async fn run_cases(app: &TestApp, cases: Vec<Case>) {
    let mut names = std::collections::BTreeSet::new();
    for c in &cases {
        assert!(names.insert(c.name.clone()), "two cases named {:?}", c.name);
    }
    let total = cases.len();
    let mut failed = Vec::new();
    for c in cases {
        let name = c.name.clone();
        match outcome(app, c).await {
            Ok(()) => eprintln!("ok - {name}"),
            Err(why) => {
                eprintln!("FAILED - {name}: {why}");
                failed.push(format!("{name}: {why}"));
            }
        }
    }
    assert!(failed.is_empty(), "{} of {total} cases failed:\n{}", failed.len(), failed.join("\n"));
}

/// Multipart with a file part and no manifest part.
fn no_manifest() -> reqwest::multipart::Form {
    reqwest::multipart::Form::new().part("data", reqwest::multipart::Part::bytes(b"x".to_vec()))
}

/// The cases of SPEC §2 (the request) and §3 (manifests and files) for `malformed_requests…`.
fn malformed_cases() -> Vec<Case> {
    let mut cases = Vec::new();
    let test = |extra: Value| -> Value {
        serde_json::from_str(&test_manifest(1, 0, extra)).expect("json")
    };

    // Broken JSON, a manifest that is no object, unknown kinds and fields.
    cases.push(
        Case {
            name: "broken JSON manifest".into(),
            request: Request::Form("{\"kind\": \"test\",".into(), Vec::new()),
            expect: Expect::Problem(400, "manifest".into(), None),
        }
        .and("where (line 1)", |b| b["detail"].as_str().is_some_and(|d| d.contains("line 1"))),
    );
    cases.push(Case {
        name: "manifest is an array".into(),
        request: Request::Form("[1, 2]".into(), Vec::new()),
        expect: Expect::Problem(422, "manifest".into(), None),
    });
    cases.push(case("no kind", &json!({"steps": 1}), &[], 422, "/kind"));
    cases.push(case("unknown kind", &json!({"kind": "lidar"}), &[], 422, "/kind"));
    cases.push(case("unknown field", &test(json!({"colour": "red"})), &[], 422, "/colour"));
    cases.push(case(
        "steps of the wrong type",
        &json!({"kind": "test", "steps": "many", "step_ms": 0}),
        &[],
        422,
        "/steps",
    ));
    cases.push(case("name of the wrong type", &test(json!({"name": 5})), &[], 422, "/name"));
    cases.push(case("empty file part", &test(json!({})), &[("data", Vec::new())], 422, "data"));

    // No manifest, not multipart, a part without a sane name.
    cases.push(Case {
        name: "no manifest part".into(),
        request: Request::Multipart(no_manifest),
        expect: Expect::Problem(422, "manifest".into(), None),
    });
    cases.push(Case {
        name: "JSON body, not multipart".into(),
        request: Request::Json(json!({"kind": "test"})),
        expect: Expect::Problem(415, String::new(), None),
    });
    cases.push(Case {
        name: "multipart cut short".into(),
        request: Request::Raw(
            "multipart/form-data; boundary=XYZ",
            "--XYZ\r\nContent-Disposition: form-data; name=\"manifest\"\r\n\r\n{}\r\n--XY",
        ),
        expect: Expect::Problem(400, String::new(), None),
    });

    // Size limits: one part, the whole request.
    let manifest = test(json!({}));
    cases.push(case(
        "part over max_part_bytes",
        &manifest,
        &[("data", vec![0u8; 300_001])],
        413,
        "data",
    ));
    cases.push(Case {
        name: "request over max_upload_bytes".into(),
        request: Request::Form(
            manifest.to_string(),
            vec![("data", vec![0u8; 250_000]), ("data", vec![0u8; 250_000])],
        ),
        expect: Expect::Status(413),
    });

    // Room: images people get wrong.
    let room = room_manifest(true, false);
    cases.push(case("room: bottom image missing", &room, &[("top", png(64, 32))], 422, "bottom"));
    cases.push(case(
        "room: images of different sizes",
        &room,
        &[("top", png(64, 32)), ("bottom", png(128, 64))],
        422,
        "bottom",
    ));
    cases.push(case(
        "room: image not 2:1",
        &room,
        &[("top", png(60, 32)), ("bottom", png(60, 32))],
        422,
        "top",
    ));
    cases.push(
        case(
            "room: image over max_image_pixels",
            &room,
            &[("top", png_declaring(40_000, 20_000)), ("bottom", png(64, 32))],
            422,
            "top",
        )
        .and("the limit", |b| {
            b["detail"].as_str().unwrap_or_default().contains("limit") || says(b, "over the limit")
        }),
    );
    cases.push(case(
        "room: a GIF",
        &room,
        &[("top", b"GIF89a\x01\x00\x01\x00".to_vec()), ("bottom", png(64, 32))],
        422,
        "top",
    ));
    cases.push(case(
        "room: not an image",
        &room,
        &[("top", b"definitely not an image".to_vec()), ("bottom", png(64, 32))],
        422,
        "top",
    ));
    cases.push(case(
        "room: truncated PNG",
        &room,
        &[("top", png(64, 32)[..20].to_vec()), ("bottom", png(64, 32))],
        422,
        "top",
    ));
    cases.push(case(
        "room: negative baseline",
        &json!({"kind": "room", "vision": {"baseline_m": -0.2}}),
        &[("top", png(64, 32)), ("bottom", png(64, 32))],
        422,
        "/vision/baseline_m",
    ));
    cases.push(case(
        "room: misspelt vision field",
        &json!({"kind": "room", "vision": {"baselin_m": 0.2}}),
        &[],
        422,
        "/vision/baselin_m",
    ));
    cases.push(case("room: neither vision nor audio", &json!({"kind": "room"}), &[], 422, "/"));
    cases.push(case(
        "room: image part for an audio-only manifest",
        &room_manifest(false, true),
        &[("top", png(64, 32)), ("rir", wav_bytes(4, 4800, SampleFormat::F32))],
        422,
        "top",
    ));
    cases.push(case(
        "room: unknown part",
        &room,
        &[("top", png(64, 32)), ("bottom", png(64, 32)), ("depth", png(64, 32))],
        422,
        "depth",
    ));

    // Room: impulse responses people get wrong.
    let audio = room_manifest(false, true);
    cases.push(case("audio: no impulse response", &audio, &[], 422, "rir"));
    let wav4 = wav_bytes(4, 4800, SampleFormat::I24);
    let mut truncated = wav4.clone();
    truncated.truncate(wav4.len() / 2);
    cases.push(
        case("audio: truncated WAV", &audio, &[("rir", truncated)], 422, "rir")
            .and("truncated", |b| says(b, "truncated")),
    );
    cases.push(
        case(
            "audio: channels do not match the array",
            &audio,
            &[("rir", wav_bytes(3, 4800, SampleFormat::I16))],
            422,
            "rir",
        )
        .and("3 channels for an array of 4", |b| says(b, "3 channels for an array of 4")),
    );
    let mono = wav_bytes(1, 4800, SampleFormat::F64);
    let stereo = wav_bytes(2, 4800, SampleFormat::F64);
    cases.push(case(
        "audio: a stereo file among mono ones",
        &audio,
        &[("rir", mono.clone()), ("rir", mono.clone()), ("rir", stereo), ("rir", mono.clone())],
        422,
        "rir[2]",
    ));
    let mut other_rate = mono.clone();
    other_rate[24..28].copy_from_slice(&44_100u32.to_le_bytes());
    other_rate[28..32].copy_from_slice(&(44_100u32 * 8).to_le_bytes());
    cases.push(case(
        "audio: mono files at different rates",
        &audio,
        &[("rir", mono.clone()), ("rir", mono.clone()), ("rir", mono.clone()), ("rir", other_rate)],
        422,
        "rir[3]",
    ));
    cases.push(case(
        "audio: a PNG as impulse response",
        &audio,
        &[("rir", png(64, 32))],
        422,
        "rir",
    ));
    let low_rate =
        wav::encode(&vec![vec![0.1; 800]; 4], 8_000, SampleFormat::I16, true).expect("wav");
    cases.push(
        case("audio: sample rate under 16 kHz", &audio, &[("rir", low_rate)], 422, "rir")
            .and("16 kHz", |b| says(b, "16 kHz")),
    );
    let mut absurd = wav_bytes(1, 10, SampleFormat::I16);
    absurd[22..24].copy_from_slice(&u16::MAX.to_le_bytes());
    cases.push(case("audio: 65535 channels declared", &audio, &[("rir", absurd)], 422, "rir"));
    let with = |key: &str, value: Value| {
        let mut a = audio.clone();
        a["audio"][key] = value;
        a
    };
    cases.push(case(
        "audio: unknown array preset",
        &with("array", json!({"preset": "dual-circle-49"})),
        &[("rir", wav4.clone())],
        422,
        "/audio/array/preset",
    ));
    cases.push(case(
        "audio: speed of sound of water",
        &with("speed_of_sound_mps", json!(1500.0)),
        &[("rir", wav4.clone())],
        422,
        "/audio/speed_of_sound_mps",
    ));
    cases.push(case(
        "audio: zero quaternion",
        &with("array_rotation", json!({"quaternion_wxyz": [0.0, 0.0, 0.0, 0.0]})),
        &[("rir", wav4.clone())],
        422,
        "/audio/array/rotation/quaternion_wxyz",
    ));
    cases.push(case(
        "audio: source pixel without vision",
        &with("source_pixel", json!([10, 10])),
        &[("rir", wav4.clone())],
        422,
        "/audio/source_pixel",
    ));

    // Microphones spread over a room (the echo-labelling method): layouts it cannot use.
    let stands = |n: usize| -> Vec<[f64; 3]> {
        (0..n)
            .map(|k| [1.0 + 1.3 * k as f64, 1.0 + 0.7 * (k % 2) as f64, 1.0 + 0.1 * k as f64])
            .collect()
    };
    let spread = |mics: Vec<[f64; 3]>, source: [f64; 3]| {
        json!({"kind": "room", "audio": {"array": {"positions_m": mics, "frame": "room"},
                                         "source_position_m": source}})
    };
    let wav_n = |n: usize| wav_bytes(n, 4800, SampleFormat::F32);
    cases.push(case(
        "spread: microphones at three places",
        &spread(stands(3), [2.0, 3.0, 1.5]),
        &[("rir", wav_n(3))],
        422,
        "/audio/array/positions_m",
    ));
    let mut twice = stands(5);
    twice[3] = twice[1];
    cases.push(case(
        "spread: two microphones at one point",
        &spread(twice, [2.0, 3.0, 1.5]),
        &[("rir", wav_n(5))],
        422,
        "/audio/array/positions_m/3",
    ));
    cases.push(case(
        "spread: the loudspeaker on a microphone",
        &spread(stands(5), [2.3, 1.71, 1.1]),
        &[("rir", wav_n(5))],
        422,
        "/audio/source_position_m",
    ));
    cases.push(case(
        "spread: the loudspeaker 80 m from the microphones",
        &spread(stands(5), [82.0, 3.0, 1.5]),
        &[("rir", wav_n(5))],
        422,
        "/audio/source_position_m",
    ));
    cases.push(case(
        "spread: positions for five, responses of four",
        &spread(stands(5), [2.0, 3.0, 1.5]),
        &[("rir", wav_n(4))],
        422,
        "rir",
    ));
    let mut placed_twice = spread(stands(5), [2.0, 3.0, 1.5]);
    placed_twice["audio"]["array_position_m"] = json!([1.0, 1.0, 1.0]);
    cases.push(case(
        "spread: room-frame positions placed again",
        &placed_twice,
        &[("rir", wav_n(5))],
        422,
        "/audio/array_position_m",
    ));
    let mut preset_in_room = spread(stands(5), [2.0, 3.0, 1.5]);
    preset_in_room["audio"]["array"] = json!({"preset": "dual-circle-48", "frame": "room"});
    cases.push(case(
        "spread: a preset in the room frame",
        &preset_in_room,
        &[("rir", wav_bytes(48, 1000, SampleFormat::F32))],
        422,
        "/audio/array/frame",
    ));

    // Sonar: views and frames people get wrong.
    let two = [("frame", grey_png(32, 100)), ("frame", grey_png(32, 100))];
    cases.push(case("sonar: one view", &sonar_manifest(1), &two[..1], 422, "/views"));
    let mut m = sonar_manifest(2);
    m["views"][1]["frame"] = json!(5);
    cases.push(case("sonar: view names a missing frame", &m, &two, 422, "/views/1/frame"));
    cases.push(case(
        "sonar: a colour frame",
        &sonar_manifest(2),
        &[("frame", grey_png(32, 100)), ("frame", png(32, 100))],
        422,
        "frame[1]",
    ));
    cases.push(case(
        "sonar: frames of different sizes",
        &sonar_manifest(2),
        &[("frame", grey_png(32, 100)), ("frame", grey_png(16, 100))],
        422,
        "frame[1]",
    ));
    let mut m = sonar_manifest(2);
    m["views"][0]["pose"]["rotation"] = json!({"quaternion_wxyz": [0.0, 0.0, 0.0, 0.0]});
    cases.push(case(
        "sonar: zero quaternion",
        &m,
        &two,
        422,
        "/views/0/pose/rotation/quaternion_wxyz",
    ));
    let mut m = sonar_manifest(2);
    m["views"][1]["pose"] = m["views"][0]["pose"].clone();
    cases.push(case("sonar: two views at one pose", &m, &two, 422, "/views/1/pose"));
    let mut m = sonar_manifest(2);
    m["sensor"]["beam_azimuths_deg"] = json!([0.0, 1.0, 2.0]);
    cases.push(case("sonar: beam table does not fit the frame", &m, &two, 422, "frame[0]"));
    let mut m = sonar_manifest(2);
    m["sensor"]["range_max_m"] = json!(0.5);
    cases.push(case("sonar: range_max_m below range_min_m", &m, &two, 422, "/sensor/range_max_m"));
    let mut m = sonar_manifest(2);
    m["views"][0]["aris_frame_index"] = json!(0);
    cases.push(case(
        "sonar: aris_frame_index for a PNG",
        &m,
        &two,
        422,
        "/views/0/aris_frame_index",
    ));
    for sigma in [json!(0.0), json!(-0.01), json!(5.0), json!("wide")] {
        let mut m = sonar_manifest(2);
        m["options"] = json!({ "sigma_m": sigma });
        cases.push(case(format!("sonar: sigma_m {sigma}"), &m, &two, 422, "/options/sigma_m"));
    }
    cases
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

    let mut cases = malformed_cases();
    // Correct uploads pass: audio in every accepted format, and sonar.
    let audio = room_manifest(false, true);
    for format in SampleFormat::ALL.into_iter().filter(|f| *f != SampleFormat::U8) {
        cases.push(Case {
            name: format!("audio: a good {format:?} upload is accepted"),
            request: Request::Form(audio.to_string(), vec![("rir", wav_bytes(4, 4800, format))]),
            expect: Expect::Status(202),
        });
    }
    let two = vec![("frame", grey_png(32, 100)), ("frame", grey_png(32, 100))];
    cases.push(Case {
        name: "sonar: a good upload is accepted".into(),
        request: Request::Form(sonar_manifest(2).to_string(), two),
        expect: Expect::Status(202),
    });
    run_cases(&app, cases).await;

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
    let cut = aris[..aris.len() - 5000].to_vec();
    let mut no_index = manifest(0, 1);
    no_index["views"][0].as_object_mut().expect("view").remove("aris_frame_index");
    let cases = vec![
        Case {
            name: "aris: frames 0 and 5 of 6 are accepted".into(),
            request: Request::Form(manifest(0, 5).to_string(), vec![("frame", aris.clone())]),
            expect: Expect::Status(202),
        },
        case(
            "aris: frame index past the recording",
            &manifest(0, 6),
            &[("frame", aris.clone())],
            422,
            "/views/1/aris_frame_index",
        )
        .and("6 frames", |b| says(b, "6 frames")),
        case("aris: truncated recording", &manifest(0, 1), &[("frame", cut)], 422, "frame[0]"),
        case(
            "aris: no frame index",
            &no_index,
            &[("frame", aris)],
            422,
            "/views/0/aris_frame_index",
        ),
    ];
    run_cases(&app, cases).await;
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

    let mut cases = Vec::new();
    // NaN and infinite samples in float files, named down to the sample.
    // (Our encoder refuses such samples, so they are written into the bytes afterwards.)
    for bad in [f64::NAN, f64::INFINITY] {
        let mut wav = wav_bytes(4, 4800, SampleFormat::F64);
        poke(&mut wav, (1234 * 4 + 2) * 8, &bad.to_le_bytes());
        cases.push(
            case(format!("{bad} sample in channel 2"), &audio, &[("rir", wav)], 422, "rir")
                .and("channel 2, sample 1234", |b| says(b, "channel 2") && says(b, "1234")),
        );
    }
    let mut mono_bad = wav_bytes(1, 4800, SampleFormat::F32);
    poke(&mut mono_bad, 7 * 4, &f32::NEG_INFINITY.to_le_bytes());
    let mono = wav_bytes(1, 4800, SampleFormat::F32);
    let files = [("rir", mono.clone()), ("rir", mono.clone()), ("rir", mono_bad), ("rir", mono)];
    cases.push(case("-inf sample in the third mono file", &audio, &files, 422, "rir[2]"));

    // Responses shorter than the direct sound plus the 25 ms window after it.
    let short = wav_bytes(4, 600, SampleFormat::I16);
    cases.push(
        case("responses too short", &audio, &[("rir", short)], 422, "rir")
            .and("shorter than the analysis needs", |b| says(b, "shorter than the analysis needs")),
    );

    // Positions outside any plausible room, or a loudspeaker inside the array.
    let mut far = audio.clone();
    far["audio"]["source_position_m"] = json!([1000.0, 0.0, 0.0]);
    cases.push(case(
        "loudspeaker 1 km away",
        &far,
        &[("rir", good.clone())],
        422,
        "/audio/source_position_m",
    ));
    let mut inside = audio.clone();
    inside["audio"]["source_position_m"] = json!([0.02, 0.0, 0.0]);
    cases.push(case(
        "loudspeaker inside the array",
        &inside,
        &[("rir", good.clone())],
        422,
        "/audio/source_position_m",
    ));
    let mut array_far = audio.clone();
    array_far["audio"]["array_position_m"] = json!([0.0, -500.0, 0.0]);
    cases.push(case(
        "array 500 m away",
        &array_far,
        &[("rir", good.clone())],
        422,
        "/audio/array_position_m",
    ));

    // A sweep that is not shorter than the recording it was played into.
    let recording = wav_bytes(4, 4800, SampleFormat::F32);
    let sweep = wav_bytes(1, 4800, SampleFormat::F32);
    cases.push(
        case(
            "sweep as long as the recording",
            &audio,
            &[("recording", recording.clone()), ("sweep", sweep)],
            422,
            "sweep",
        )
        .and("not shorter than the recording", |b| says(b, "not shorter than the recording")),
    );
    let mut nan_sweep = wav_bytes(1, 2400, SampleFormat::F32);
    poke(&mut nan_sweep, 5 * 4, &f32::NAN.to_le_bytes());
    cases.push(case(
        "NaN in the sweep",
        &audio,
        &[("recording", recording), ("sweep", nan_sweep)],
        422,
        "sweep",
    ));

    // A sweep band outside the sweep's Nyquist frequency, or given for impulse responses.
    let recording = wav_bytes(4, 4800, SampleFormat::F32);
    let sweep = wav_bytes(1, 2400, SampleFormat::F32);
    let mut band = audio.clone();
    band["audio"]["sweep_band_hz"] = json!([20.0, 96_000.0]);
    let parts = [("recording", recording), ("sweep", sweep)];
    cases.push(case("sweep band past Nyquist", &band, &parts, 422, "/audio/sweep_band_hz"));
    band["audio"]["sweep_band_hz"] = json!([20.0, 20_000.0]);
    cases.push(case(
        "sweep band for impulse responses",
        &band,
        &[("rir", good.clone())],
        422,
        "/audio/sweep_band_hz",
    ));

    // Options out of range, and a planar array tilted out of its plane.
    for (key, value) in [("audio_window_ms", json!(1.0)), ("min_amplitude", json!(0.0))] {
        let mut bad = audio.clone();
        bad["options"] = json!({ key: value });
        cases.push(case(
            format!("option {key} {value}"),
            &bad,
            &[("rir", good.clone())],
            422,
            &format!("/options/{key}"),
        ));
    }
    let mut tilted = room_manifest(false, true);
    tilted["audio"]["array"] = json!({"preset": "dual-circle-48"});
    tilted["audio"]["array_rotation"] = json!({"ypr_deg": [0.0, 10.0, 0.0]});
    let wide = wav_bytes(48, 4800, SampleFormat::F32);
    cases.push(case(
        "planar array tilted 10°",
        &tilted,
        &[("rir", wide)],
        422,
        "/audio/array_rotation",
    ));
    run_cases(&app, cases).await;

    // The earlier job is untouched and still runs.
    app.drain().await;
    let id = earlier["id"].as_str().expect("id");
    let job = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert!(matches!(job["status"].as_str(), Some("succeeded" | "failed")), "{job}");
    assert_eq!(app.service.store.integrity_check().await.expect("db"), "ok");
    app.stop().await;
}
