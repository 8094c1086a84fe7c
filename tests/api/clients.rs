//! Clients generated from `openapi.yaml`, as a lab integrating over OpenAPI would make them:
//!
//! - openapi-python-client (with `tests/clients/openapi-python-client.yaml`, which reads the
//!   binary media types as bytes) generates without a warning, keeping every object schema as a
//!   model and every documented response of every operation; then
//!   `tests/clients/python_client_jobs.py`, using that client alone, submits a sonar job and a
//!   room job (multipart, from the capture files of the service's examples), follows them to
//!   the end, reads the typed results and downloads the models and artifacts;
//! - openapi-typescript (pinned in `tests/clients/package.json`) generates without a warning,
//!   with every schema and operation, and the output type-checks with `tsc --strict`.
//!
//! Skipped, saying so, when the tools are missing (`tests/clients/.venv` with
//! `requirements.txt`, `tests/clients/node_modules`) — unless `AVRECON_REQUIRE_CLIENTS` is set,
//! as in CI, when that fails the test.

use std::path::{Path, PathBuf};
use std::process::Output;

use super::support::{TestApp, openapi};

fn clients_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/clients")
}

/// A program of the tests' Python tools: in `tests/clients/.venv/bin`, else on the PATH.
pub fn tool(name: &str) -> Option<PathBuf> {
    let local = clients_dir().join(".venv/bin").join(name);
    if local.exists() {
        return Some(local);
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file())
}

/// Skip (or, with `AVRECON_REQUIRE_CLIENTS`, fail) for `why`.
fn skip(why: &str) {
    assert!(std::env::var_os("AVRECON_REQUIRE_CLIENTS").is_none(), "{why}");
    eprintln!("skipped the generated-client test: {why}");
}

fn text(output: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// `CamelCase` → `snake_case`, as openapi-python-client names modules.
fn snake(name: &str) -> String {
    let mut out = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// Every `(operationId, tag, status codes)` of the spec.
fn operations() -> Vec<(String, String, Vec<String>)> {
    let mut ops = Vec::new();
    for item in openapi()["paths"].as_object().expect("paths").values() {
        for (method, op) in item.as_object().expect("path item") {
            if !["get", "post", "delete"].contains(&method.as_str()) {
                continue;
            }
            let id = op["operationId"].as_str().expect("operationId").to_owned();
            let tag = op["tags"][0].as_str().expect("a tag").to_owned();
            let codes = op["responses"].as_object().expect("responses").keys().cloned().collect();
            ops.push((id, tag, codes));
        }
    }
    ops
}

/// The component schemas a generator makes a type of: objects and enumerations.
fn typed_schemas() -> Vec<String> {
    let schemas = openapi()["components"]["schemas"].as_object().expect("schemas");
    schemas
        .iter()
        .filter(|(_, s)| s["type"] == "object" || s["enum"].is_array())
        .map(|(name, _)| name.clone())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_generated_python_client_runs_a_sonar_and_a_room_job() {
    let (Some(generator), Some(python)) = (tool("openapi-python-client"), tool("python3")) else {
        return skip("openapi-python-client is not installed (tests/clients/.venv, see .ci/run)");
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = tempfile::tempdir().expect("dir");
    let package = out.path().join("avrecon_client");
    // The venv's own programs (ruff, which the generator runs on its output) come first.
    let path = std::env::join_paths(generator.parent().into_iter().map(Path::to_path_buf).chain(
        std::env::var_os("PATH").iter().flat_map(std::env::split_paths).collect::<Vec<_>>(),
    ))
    .expect("PATH");
    let generated = tokio::process::Command::new(&generator)
        .arg("generate")
        .arg("--path")
        .arg(root.join("openapi.yaml"))
        .arg("--config")
        .arg(clients_dir().join("openapi-python-client.yaml"))
        .args(["--meta", "none", "--output-path"])
        .arg(&package)
        .env("PATH", &path)
        .output()
        .await
        .expect("openapi-python-client runs");
    let log = text(&generated);
    eprintln!("{log}");
    assert!(generated.status.success(), "openapi-python-client failed");
    for word in ["warning", "error", "unable", "cannot", "skipping"] {
        assert!(!log.to_lowercase().contains(word), "openapi-python-client says {word:?}");
    }
    for name in typed_schemas() {
        let model = package.join("models").join(format!("{}.py", snake(&name)));
        assert!(model.exists(), "schema {name} has no model ({})", model.display());
    }
    for (id, tag, codes) in operations() {
        let module = package.join("api").join(&tag).join(format!("{}.py", snake(&id)));
        let code = std::fs::read_to_string(&module)
            .unwrap_or_else(|e| panic!("operation {id}: {}: {e}", module.display()));
        for status in codes {
            let handled = format!("response.status_code == {status}");
            assert!(code.contains(&handled), "{id} dropped its {status} response");
        }
    }

    let app = TestApp::spawn(1).await;
    let run = tokio::process::Command::new(&python)
        .arg(clients_dir().join("python_client_jobs.py"))
        .arg(&app.base)
        .env("PYTHONPATH", out.path())
        .output()
        .await
        .expect("python runs");
    let log = text(&run);
    eprintln!("{log}");
    assert!(run.status.success(), "the client script failed");
    for kind in ["sonar", "room"] {
        let line = log.lines().find(|l| l.starts_with(&format!("{kind} ")));
        assert!(line.is_some_and(|l| l.contains("model")), "no finished {kind} job");
    }
    app.stop().await;
}

#[tokio::test]
async fn openapi_typescript_generates_every_schema_and_operation() {
    let bin = clients_dir().join("node_modules/.bin");
    let (generator, tsc) = (bin.join("openapi-typescript"), bin.join("tsc"));
    if !generator.exists() || !tsc.exists() {
        return skip("tests/clients/node_modules is missing (npm ci --prefix tests/clients)");
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = tempfile::tempdir().expect("dir");
    let types = out.path().join("avrecon.d.ts");
    let generated = tokio::process::Command::new(&generator)
        .arg(root.join("openapi.yaml"))
        .arg("--output")
        .arg(&types)
        .env("NO_COLOR", "1")
        .output()
        .await
        .expect("openapi-typescript runs");
    let log = text(&generated);
    eprintln!("{log}");
    assert!(generated.status.success(), "openapi-typescript failed");
    for word in ["warn", "error", "⚠"] {
        assert!(!log.to_lowercase().contains(word), "openapi-typescript says {word:?}");
    }
    let ts = std::fs::read_to_string(&types).expect("types");
    for name in openapi()["components"]["schemas"].as_object().expect("schemas").keys() {
        assert!(ts.contains(&format!("        {name}: ")), "schema {name} missing from the types");
    }
    for (id, _, codes) in operations() {
        let start = ts.find(&format!("\n    {id}: {{")).unwrap_or_else(|| panic!("no {id}"));
        let end = ts[start + 1..].find("\n    }").map_or(ts.len(), |e| start + 1 + e);
        for status in codes {
            assert!(ts[start..end].contains(&format!(" {status}: ")), "{id} lost {status}");
        }
    }
    let checked = tokio::process::Command::new(&tsc)
        .args(["--noEmit", "--strict"])
        .arg(&types)
        .output()
        .await
        .expect("tsc runs");
    assert!(checked.status.success(), "the generated types do not compile: {}", text(&checked));
}

#[test]
fn snake_case_follows_the_generator() {
    assert_eq!(snake("RoomResult"), "room_result");
    assert_eq!(snake("createJob"), "create_job");
    assert_eq!(snake("healthz"), "healthz");
}
