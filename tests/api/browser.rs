//! The preview page in headless Chromium: `tests/browser/page.test.mjs` (playwright-core driving
//! Debian's `chromium`) against the real app with a worker, so jobs uploaded through the page run
//! on their own. Skipped, with the reason, when node, chromium or `tests/browser/node_modules`
//! is missing — unless `AVRECON_REQUIRE_BROWSER` is set, as in CI, when that fails the test.
//! Screenshots go to `tests/output/browser/`, emptied before each run so that a screenshot left
//! by an earlier run cannot pass a check of this one. A second run does the same against an app with
//! bearer tokens configured (`AVRECON_TEST_TOKENS` tells the script the secrets): the page
//! prompts for a token, works with alice's, shows bob an empty list, and refuses a wrong one.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use avrecon::http::auth::Tokens;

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

/// The two browser runs share two cores: one at a time.
static BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const ALICE: &str = "alice-secret-0123456789";
const BOB: &str = "bob-secret-9876543210";

/// Run `page.test.mjs` against `app` with the extra environment `env`; panics on a failed check
/// and returns its output. `None` when the browser test is skipped here.
async fn run_page(app: &TestApp, env: &[(&str, &str)]) -> Option<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let chromium = std::env::var_os("AVRECON_CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    if let Some(why) = missing(root, &chromium) {
        assert!(std::env::var_os("AVRECON_REQUIRE_BROWSER").is_none(), "{why}");
        eprintln!("skipped the browser test: {why}");
        return None;
    }
    // No screenshot of an earlier run may stand for one of this run.
    let _ = std::fs::remove_dir_all(shots());
    std::fs::create_dir_all(shots()).expect("the screenshot folder");
    // The capture the page uploads: the paper's prism from two views, with its truth.
    let capture = tempfile::tempdir().expect("dir");
    let scene = std::fs::read_to_string(root.join("examples/sonar-prism-2views/scene.json"))
        .expect("example scene");
    let scene = SonarScene::from_json(&scene).expect("scene parses");
    for (name, bytes) in files(&render(&scene).expect("renders")).expect("files") {
        std::fs::write(capture.path().join(name), bytes).expect("write capture");
    }
    let mut command = tokio::process::Command::new("node");
    command
        .arg(root.join("tests/browser/page.test.mjs"))
        .arg(&app.base)
        .arg(shots())
        .arg(capture.path())
        .env("AVRECON_CHROMIUM", &chromium)
        .env_remove("AVRECON_TEST_TOKENS")
        .kill_on_drop(true);
    for (key, value) in env {
        command.env(key, value);
    }
    let out = tokio::time::timeout(Duration::from_secs(300), command.output())
        .await
        .expect("the browser test ends within 5 minutes")
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}{stderr}");
    assert!(out.status.success(), "the browser checks failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("all browser checks passed"), "{stdout}");
    Some(stdout)
}

fn shots() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/output/browser")
}

/// The screenshot `name` of this run: a PNG of at least 390 × 100 pixels whose pixels are not
/// all one colour.
fn assert_screenshot(name: &str) {
    let path = shots().join(name);
    let img = image::open(&path).unwrap_or_else(|e| panic!("screenshot {name}: {e}")).to_rgb8();
    assert!(img.width() >= 390 && img.height() >= 100, "{name}: {}×{}", img.width(), img.height());
    let first = img.get_pixel(0, 0);
    assert!(img.pixels().any(|p| p != first), "{name} is one flat colour");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_preview_page_works_in_headless_chromium() {
    let _one = BROWSER.lock().await;
    let app = TestApp::spawn(1).await;
    if run_page(&app, &[]).await.is_some() {
        for shot in ["sonar-1280.png", "narrow-390.png", "upload-error-1280.png"] {
            assert_screenshot(shot);
        }
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_preview_page_works_with_auth_on_in_headless_chromium() {
    let _one = BROWSER.lock().await;
    let tokens = Tokens::parse(&format!("alice:{ALICE}\nbob:{BOB}")).expect("tokens");
    let app = TestApp::spawn_config(1, |c| c.auth.tokens = Some(Arc::new(tokens))).await;
    let secrets = format!("{ALICE},{BOB}");
    if let Some(stdout) = run_page(&app, &[("AVRECON_TEST_TOKENS", &secrets)]).await {
        assert!(stdout.contains("bob sees no jobs"), "{stdout}");
        for shot in ["token-prompt-1280.png", "auth-sonar-1280.png"] {
            assert_screenshot(shot);
        }
    }
    app.stop().await;
}
