//! The contract is exact: schemathesis (pinned in `tests/clients/requirements.txt`) runs
//! against the real app and the spec it serves, for at least a minute, with the checks
//! not_a_server_error, status_code_conformance, content_type_conformance and
//! response_schema_conformance, through all its phases (examples, coverage, fuzzing, and the
//! stateful phase that follows the spec's links: a job created from an example, then its events,
//! result, model and artifacts). Any failure fails the test, with schemathesis' report.
//!
//! Skipped, saying so, when schemathesis is not installed (neither `tests/clients/.venv/bin/st`
//! nor `st` on the PATH) — unless `AVRECON_REQUIRE_CONTRACT` is set, as in CI, when that fails
//! the test.

use std::time::Duration;

use super::clients::tool;
use super::support::TestApp;

/// schemathesis' time budget: fuzzing and stateful testing repeat until it is spent.
const BUDGET_S: u64 = 60;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn schemathesis_finds_nothing_against_the_served_spec() {
    let Some(st) = tool("st") else {
        let why = "schemathesis is not installed (tests/clients/.venv, see .ci/run)";
        assert!(std::env::var_os("AVRECON_REQUIRE_CONTRACT").is_none(), "{why}");
        eprintln!("skipped the schemathesis contract test: {why}");
        return;
    };
    // One worker, so the jobs it creates from the examples run to their end; a short queue, so
    // the jobs it piles up are done soon (a full queue answers 429, which the spec documents).
    let app = TestApp::spawn_config(1, |c| c.limits.max_queue = 8).await;
    let reports = tempfile::tempdir().expect("dir");
    let budget = BUDGET_S.to_string();
    let mut schemathesis = tokio::process::Command::new(&st);
    schemathesis
        .args(["run", &app.url("/openapi.yaml"), "--url", &app.base])
        .args([
            "--checks",
            "not_a_server_error,status_code_conformance,content_type_conformance,\
             response_schema_conformance",
        ])
        .args(["--phases", "examples,coverage,fuzzing,stateful"])
        .args(["--max-time", &budget, "--workers", "2", "--request-timeout", "30"])
        .args(["--report", "junit", "--report-dir"])
        .arg(reports.path())
        .env("NO_COLOR", "1")
        // Its cache folder (.schemathesis) goes beside the reports, not into the checkout.
        .current_dir(reports.path())
        .kill_on_drop(true);
    let output = tokio::time::timeout(Duration::from_secs(BUDGET_S * 10), schemathesis.output())
        .await
        .expect("schemathesis ends")
        .expect("schemathesis runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    eprintln!("{stdout}\n{stderr}");
    assert!(output.status.success(), "schemathesis found failures (report above)");
    // It did test: every phase ran, and the stateful one followed links.
    for phase in ["Examples", "Coverage", "Fuzzing", "Stateful"] {
        assert!(stdout.contains(phase), "no {phase} phase in the report");
    }
    assert!(!stdout.contains("No links found"), "the stateful phase found no link");
    let junit = std::fs::read_dir(reports.path()).expect("reports").count();
    assert!(junit > 0, "schemathesis wrote no report");
    app.stop().await;
}
