//! The preview page in headless Chromium: `tests/browser/page.test.mjs` (playwright-core driving
//! Debian's `chromium`) against the real app with a worker, so jobs uploaded through the page run
//! on their own. Skipped, with the reason, when node, chromium or `tests/browser/node_modules`
//! is missing — unless `AVRECON_REQUIRE_BROWSER` is set, as in CI, when that fails the test.
//! Screenshots go to `tests/output/browser/`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use avrecon::synth::sonar::{SonarScene, files, render};

use super::support::TestApp;

fn node_runs() -> bool {
    std::process::Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success())
}

/// Why the browser test cannot run here, if it cannot.
fn missing(root: &Path, chromium: &Path) -> Option<String> {
    if !node_runs() {
        return Some("node is not installed".into());
    }
    if !chromium.exists() {
        return Some(format!(
            "{} is missing (apt-get install chromium, or set AVRECON_CHROMIUM)",
            chromium.display()
        ));
    }
    if !root.join("tests/browser/node_modules/playwright-core").exists() {
        return Some(
            "tests/browser/node_modules is missing (npm ci --prefix tests/browser)".into(),
        );
    }
    None
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_preview_page_works_in_headless_chromium() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let chromium = std::env::var_os("AVRECON_CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    if let Some(why) = missing(root, &chromium) {
        assert!(std::env::var_os("AVRECON_REQUIRE_BROWSER").is_none(), "{why}");
        eprintln!("skipped the browser test: {why}");
        return;
    }
    // The capture the page uploads: the paper's prism from two views, with its truth.
    let capture = tempfile::tempdir().expect("dir");
    let scene = std::fs::read_to_string(root.join("examples/sonar-prism-2views/scene.json"))
        .expect("example scene");
    let scene = SonarScene::from_json(&scene).expect("scene parses");
    for (name, bytes) in files(&render(&scene).expect("renders")).expect("files") {
        std::fs::write(capture.path().join(name), bytes).expect("write capture");
    }
    let shots = root.join("tests/output/browser");
    let app = TestApp::spawn(1).await;
    let run = tokio::process::Command::new("node")
        .arg(root.join("tests/browser/page.test.mjs"))
        .arg(&app.base)
        .arg(&shots)
        .arg(capture.path())
        .env("AVRECON_CHROMIUM", &chromium)
        .kill_on_drop(true)
        .output();
    let out = tokio::time::timeout(Duration::from_secs(300), run)
        .await
        .expect("the browser test ends within 5 minutes")
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}{stderr}");
    assert!(out.status.success(), "the browser checks failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("all browser checks passed"), "{stdout}");
    for shot in ["sonar-1280.png", "narrow-390.png", "upload-error-1280.png"] {
        assert!(shots.join(shot).exists(), "no screenshot {shot}");
    }
    app.stop().await;
}
