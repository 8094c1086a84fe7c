//! The `avrecon` binary: `serve` configured by flags and `AVRECON_*` variables (seen in
//! `/v1/info`), `synth sonar` and `reconstruct` offline with a progress line.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_avrecon");

#[tokio::test]
async fn serve_takes_flags_and_environment() {
    let dir = tempfile::tempdir().expect("dir");
    let tokens = dir.path().join("tokens");
    std::fs::write(&tokens, "# lab\nci:ci-secret-0123456789\n").expect("tokens file");
    let mut child = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--workers", "3"])
        .env("AVRECON_DATA_DIR", dir.path())
        .env("AVRECON_TOKENS", &tokens)
        .env("AVRECON_MIN_FREE_BYTES", "1000")
        .env("AVRECON_CORS_ORIGINS", "https://lab.example,http://localhost:3000")
        .env("AVRECON_MAX_IMAGE_PIXELS", "12345")
        .env("AVRECON_MAX_QUEUE", "7")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn avrecon");
    let stderr = child.stderr.take().expect("stderr");
    let mut lines = BufReader::new(stderr).lines();
    let addr = loop {
        let line = lines.next().expect("a log line").expect("utf-8");
        if let Some((_, rest)) = line.split_once("addr=") {
            break rest.split_whitespace().next().expect("address").to_owned();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let url = format!("http://{addr}/v1/info");
    let client = reqwest::Client::new();
    let refused = client.get(&url).send().await.expect("info");
    let info: serde_json::Value = client
        .get(&url)
        .bearer_auth("ci-secret-0123456789")
        .header("origin", "http://localhost:3000")
        .send()
        .await
        .expect("info")
        .json()
        .await
        .expect("json");
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(refused.status(), 401, "the tokens file turns auth on");
    assert_eq!(info["workers"], 3);
    assert_eq!(info["limits"]["min_free_bytes"], 1000);
    assert_eq!(info["limits"]["max_image_pixels"], 12345);
    assert_eq!(info["limits"]["max_queue"], 7);
    assert_eq!(info["data_dir"], dir.path().display().to_string());
    assert!(dir.path().join("avrecon.db").exists(), "the database lives in the data folder");
}

#[test]
fn bad_configuration_is_refused_at_start() {
    let out = Command::new(BIN).args(["serve", "--workers", "0"]).output().expect("run");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--workers 0 makes an API node")
            && stderr.contains("no job would ever run"),
        "{stderr}"
    );
    let out = Command::new(BIN)
        .args(["serve", "--database-url", "mysql://lab:hunter2@db/avrecon"])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("mysql://lab:***@db/avrecon") && !stderr.contains("hunter2"),
        "{stderr}"
    );
    let out = Command::new(BIN)
        .args(["worker", "--database-url", "sqlite:///tmp/x.db"])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("avrecon worker needs a shared database"), "{stderr}");
    let out = Command::new(BIN).args(["serve", "--max-queue", "lots"]).output().expect("run");
    assert!(!out.status.success());
    let dir = tempfile::tempdir().expect("dir");
    let tokens = dir.path().join("tokens");
    std::fs::write(&tokens, "ci:short\n").expect("tokens file");
    let out = Command::new(BIN).arg("serve").arg("--tokens").arg(&tokens).output().expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 1: the secret must be at least"));
    let out =
        Command::new(BIN).args(["serve", "--cors-origins", "lab.example"]).output().expect("run");
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not an origin"));
}

#[test]
fn synth_then_reconstruct_offline() {
    let dir = tempfile::tempdir().expect("dir");
    let capture = dir.path().join("capture");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/sonar-prism-2views/scene.json");
    let out = Command::new(BIN)
        .args(["synth", "sonar", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&capture)
        .output()
        .expect("synth");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["frame_0.png", "frame_1.png", "manifest.json", "truth.json"] {
        assert!(capture.join(f).exists(), "{f}");
    }
    let result_dir = dir.path().join("out");
    let out = Command::new(BIN)
        .args(["reconstruct", "--manifest"])
        .arg(capture.join("manifest.json"))
        .arg("--input")
        .arg(format!("frame={}", capture.join("frame_0.png").display()))
        .arg("--input")
        .arg(format!("frame={}", capture.join("frame_1.png").display()))
        .arg("--out")
        .arg(&result_dir)
        .output()
        .expect("reconstruct");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("% features") && stderr.contains("100% done"),
        "a progress line: {stderr}"
    );
    for f in ["result.json", "model.glb", "features_view0.png", "features_view1.png"] {
        assert!(result_dir.join(f).exists(), "{f}");
    }
    let result: serde_json::Value =
        serde_json::from_slice(&std::fs::read(result_dir.join("result.json")).expect("result"))
            .expect("json");
    // The evaluation is written (the manifest carries the truth); the accuracy itself is judged
    // here from the capture's truth.json: the prism's three top corners within 10 mm.
    assert!(result["evaluation"].is_object(), "{result}");
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(capture.join("truth.json")).expect("truth"))
            .expect("json");
    let measured = super::oracle::judge_points(&result, &truth, 0.03);
    assert_eq!(measured.matched, 3, "{measured:?}");
    assert!(measured.errors_m.iter().all(|e| e.is_some_and(|e| e <= 0.010)), "{measured:?}");

    // The same validation as the service: one frame missing is refused, naming the field.
    let out = Command::new(BIN)
        .args(["reconstruct", "--manifest"])
        .arg(capture.join("manifest.json"))
        .arg("--input")
        .arg(format!("frame={}", capture.join("frame_0.png").display()))
        .arg("--out")
        .arg(dir.path().join("bad"))
        .output()
        .expect("reconstruct");
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("/views/1/frame"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[tokio::test]
async fn check_finds_a_sound_folder_sound_and_a_changed_byte_not() {
    let app = super::support::TestApp::spawn(0).await;
    let manifest = super::support::test_manifest(1, 0, serde_json::json!({}));
    let job = app.submit(super::support::form(&manifest, &[("data", vec![5; 1000])])).await;
    app.drain().await;
    let dir = app.data_dir().to_path_buf();
    let check = || Command::new(BIN).arg("check").arg("--data-dir").arg(&dir).output();
    let out = check().expect("run check");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("integrity_check: ok"), "{text}");
    assert!(text.contains("jobs: succeeded 1"), "{text}");
    assert!(text.contains("inputs: 1 checked; artifacts: 3 checked"), "{text}");
    // Flip one byte of the model behind the service's back.
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", dir.join("avrecon.db").display()))
        .await
        .expect("open db");
    let id = job["id"].as_str().expect("id");
    sqlx::query(
        "UPDATE artifacts SET data = CAST('x' AS BLOB) || substr(data, 2) \
         WHERE job_id = ? AND name = 'model.glb'",
    )
    .bind(id)
    .execute(&pool)
    .await
    .expect("update");
    pool.close().await;
    let out = check().expect("run check");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(!out.status.success(), "{text}");
    assert!(text.contains(&format!("MISMATCH artifact model.glb of job {id}")), "{text}");
    app.stop().await;
}

#[test]
fn a_database_that_does_not_answer_stops_the_start_naming_its_url_without_the_password() {
    let dir = tempfile::tempdir().expect("dir");
    let url = "postgres://lab:hunter2@127.0.0.1:1/avrecon";
    for args in [
        vec!["serve", "--workers", "0", "--addr", "127.0.0.1:0", "--database-url", url],
        vec!["worker", "--database-url", url],
    ] {
        let out = Command::new(BIN)
            .args(&args)
            .env("AVRECON_DATA_DIR", dir.path())
            .env("NO_COLOR", "1")
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}: {stderr}");
        assert!(
            stderr.contains("cannot connect to postgres://lab:***@127.0.0.1:1/avrecon"),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("hunter2"), "{args:?}: {stderr}");
    }
}
