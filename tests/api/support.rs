//! The test harness: the real app on 127.0.0.1:0 with a temporary data folder, test pipelines
//! registered beside the shipped ones, multipart helpers, a queue drain, event-driven waits (no
//! sleeping for jobs), and a small JSON-Schema checker that validates responses against the
//! schemas of `openapi.yaml`.

use std::sync::{Arc, OnceLock};
use std::time::Duration;

use avrecon::config::{Config, Limits};
use avrecon::jobs::{JobId, JobService, JobStatus, Registry};
use serde_json::Value;

use super::database::{TestDatabase, postgres_available};
use super::pipelines;

pub struct TestApp {
    pub base: String,
    pub client: reqwest::Client,
    pub service: Arc<JobService>,
    _dir: tempfile::TempDir,
    /// On PostgreSQL, the app's own database (dropped after the app stops).
    database: Option<Arc<TestDatabase>>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<()>>,
}

/// The registry of the tests: the shipped pipelines plus the test ones.
pub fn test_registry() -> Registry {
    let mut registry = avrecon::kinds::shipped();
    pipelines::register(&mut registry);
    registry
}

impl TestApp {
    /// An app with `workers` worker threads (0: jobs run only when a test drains the queue).
    pub async fn spawn(workers: usize) -> Self {
        Self::spawn_with(workers, |_| {}).await
    }

    pub async fn spawn_with(workers: usize, tune: impl FnOnce(&mut Limits)) -> Self {
        Self::spawn_config(workers, |config| tune(&mut config.limits)).await
    }

    /// An app whose whole configuration the test may change (auth, CORS, limits), on this test
    /// binary's database ([`crate::POSTGRES`]: a fresh PostgreSQL database, else SQLite).
    pub async fn spawn_config(workers: usize, tune: impl FnOnce(&mut Config)) -> Self {
        let database = if crate::POSTGRES && postgres_available().await {
            Some(Arc::new(TestDatabase::create().await))
        } else {
            None
        };
        Self::spawn_on(database, workers, tune).await
    }

    /// Another API node on this app's database (used by the PostgreSQL binary's tests) (PostgreSQL; on SQLite, `None`).
    #[allow(dead_code, reason = "api_postgres's scale-out tests; the SQLite binary has one node")]
    pub async fn second_node(&self, workers: usize) -> Option<Self> {
        self.second_node_with(workers, |_| {}).await
    }

    /// Another API node on this app's database, configured by `tune` (PostgreSQL; else `None`).
    #[allow(dead_code, reason = "api_postgres's scale-out tests; the SQLite binary has one node")]
    pub async fn second_node_with(
        &self,
        workers: usize,
        tune: impl FnOnce(&mut Config),
    ) -> Option<Self> {
        let database = self.database.clone()?;
        Some(Self::spawn_on(Some(database), workers, tune).await)
    }

    /// The PostgreSQL database of this app, if it runs on one.
    pub fn database(&self) -> Option<&TestDatabase> {
        self.database.as_deref()
    }

    async fn spawn_on(
        database: Option<Arc<TestDatabase>>,
        workers: usize,
        tune: impl FnOnce(&mut Config),
    ) -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut config = Config::for_tests(dir.path(), workers);
        if let Some(database) = &database {
            config.database = database.url.clone();
        }
        tune(&mut config);
        let app = avrecon::app::build(config, test_registry()).await.expect("app builds");
        let base = format!("http://127.0.0.1:{}", app.port());
        let service = app.service();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            app.run_until_stopped(async {
                let _ = stopped.await;
            })
            .await
            .expect("server runs");
        });
        Self {
            base,
            client: reqwest::Client::new(),
            service,
            _dir: dir,
            database,
            stop: Some(stop),
            server: Some(server),
        }
    }

    /// The data folder of this app.
    pub fn data_dir(&self) -> &std::path::Path {
        self._dir.path()
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.expect("request")
    }

    pub async fn post_job(&self, form: reqwest::multipart::Form) -> reqwest::Response {
        self.client.post(self.url("/v1/jobs")).multipart(form).send().await.expect("request")
    }

    /// Submit and expect 202; returns the Job JSON.
    pub async fn submit(&self, form: reqwest::multipart::Form) -> Value {
        let response = self.post_job(form).await;
        let status = response.status();
        let body: Value = response.json().await.expect("json");
        assert_eq!(status, 202, "{body}");
        assert_schema(&body, "Job");
        body
    }

    /// Submit, run the queue, expect the job to have succeeded; returns its id and its result
    /// (checked against the `schema` component).
    pub async fn succeeded_result(
        &self,
        form: reqwest::multipart::Form,
        schema: &str,
    ) -> (String, Value) {
        let job = self.submit(form).await;
        let id = job["id"].as_str().expect("id").to_owned();
        self.drain().await;
        let job = self.get_json(&format!("/v1/jobs/{id}")).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        let result = self.get_json(&format!("/v1/jobs/{id}/result")).await;
        assert_schema(&result, schema);
        (id, result)
    }

    /// Run queued jobs to their end (for apps with 0 workers).
    pub async fn drain(&self) -> usize {
        avrecon::app::drain_queue(self.service.clone()).await
    }

    /// Wait, by the event hub, until job `id` is in a final state; returns its Job JSON.
    pub async fn wait_final(&self, id: &str) -> Value {
        self.wait_for(id, |s| s.is_final()).await
    }

    /// Wait, by the event hub, until job `id` has a status satisfying `done`.
    pub async fn wait_for(&self, id: &str, done: impl Fn(JobStatus) -> bool) -> Value {
        let job_id = JobId::parse(id).expect("job id");
        let mut rx = self.service.hub.subscribe();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
        loop {
            let job =
                self.service.store.get_job(&job_id, "").await.expect("db").expect("job exists");
            if done(job.status) {
                return self.get_json(&format!("/v1/jobs/{id}")).await;
            }
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            assert!(!left.is_zero(), "job {id} still {:?} after 60 s", job.status);
            // Any event (or a lag) means: look again.
            let _ = tokio::time::timeout(left, rx.recv()).await;
        }
    }

    pub async fn get_json(&self, path: &str) -> Value {
        let response = self.get(path).await;
        assert_eq!(response.status(), 200, "GET {path}");
        response.json().await.expect("json")
    }

    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(server) = self.server.take() {
            let _ = server.await;
        }
    }
}

/// A form with a manifest part and file parts `(name, bytes)`.
pub fn form(manifest: &str, files: &[(&str, Vec<u8>)]) -> reqwest::multipart::Form {
    let mut form = reqwest::multipart::Form::new().part(
        "manifest",
        reqwest::multipart::Part::text(manifest.to_owned())
            .mime_str("application/json")
            .expect("mime"),
    );
    for (i, (name, bytes)) in files.iter().enumerate() {
        form = form.part(
            (*name).to_owned(),
            reqwest::multipart::Part::bytes(bytes.clone())
                .file_name(format!("../../etc/evil-{i}.bin")),
        );
    }
    form
}

/// The manifest of the `test` pipeline.
pub fn test_manifest(steps: u32, step_ms: u64, extra: Value) -> String {
    let mut m = serde_json::json!({"kind": "test", "steps": steps, "step_ms": step_ms});
    if let (Some(m), Some(extra)) = (m.as_object_mut(), extra.as_object()) {
        for (k, v) in extra {
            m.insert(k.clone(), v.clone());
        }
    }
    m.to_string()
}

/// A response's `Content-Type`, empty when it has none.
pub fn content_type(response: &reqwest::Response) -> String {
    let value = response.headers().get("content-type").and_then(|v| v.to_str().ok());
    value.unwrap_or("").to_owned()
}

/// Assert a response is problem+json with `status`, naming `field` among its errors (any field
/// when `field` is empty); returns it.
pub async fn assert_problem(response: reqwest::Response, status: u16, field: &str) -> Value {
    let got = response.status().as_u16();
    let content_type = content_type(&response);
    let body: Value = response.json().await.expect("problem json");
    assert_eq!(got, status, "{body}");
    assert_eq!(content_type, "application/problem+json", "{body}");
    assert_schema(&body, "Problem");
    assert_eq!(body["status"], status, "{body}");
    if field.is_empty() {
        return body;
    }
    let fields: Vec<&str> = body["errors"]
        .as_array()
        .expect("errors")
        .iter()
        .filter_map(|e| e["field"].as_str())
        .collect();
    assert!(fields.contains(&field), "expected an error for {field:?}, got {fields:?}: {body}");
    body
}

/// The OpenAPI document as JSON.
pub fn openapi() -> &'static Value {
    static DOC: OnceLock<Value> = OnceLock::new();
    DOC.get_or_init(|| {
        let yaml: serde_yaml_ng::Value =
            serde_yaml_ng::from_str(avrecon::http::ops::OPENAPI_YAML).expect("openapi.yaml parses");
        serde_json::to_value(yaml).expect("openapi as json")
    })
}

/// Assert `value` matches `components/schemas/{name}` of openapi.yaml.
pub fn assert_schema(value: &Value, name: &str) {
    let errors = schema_errors(value, name);
    assert!(errors.is_empty(), "{name} does not match openapi.yaml: {errors:?}\n{value:#}");
}

/// Where `value` departs from `components/schemas/{name}` of openapi.yaml (empty: it matches).
pub fn schema_errors(value: &Value, name: &str) -> Vec<String> {
    let schema = &openapi()["components"]["schemas"][name];
    assert!(!schema.is_null(), "no schema {name} in openapi.yaml");
    let mut errors = Vec::new();
    check(value, schema, "", &mut errors);
    errors
}

fn resolve(schema: &Value) -> &Value {
    match schema.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.strip_prefix("#/components/schemas/").expect("local $ref");
            resolve(&openapi()["components"]["schemas"][name])
        }
        None => schema,
    }
}

fn type_matches(value: &Value, ty: &str) -> bool {
    match ty {
        "null" => value.is_null(),
        "boolean" => value.is_boolean(),
        "integer" => value.is_i64() || value.is_u64(),
        "number" => value.is_number(),
        "string" => value.is_string(),
        "array" => value.is_array(),
        "object" => value.is_object(),
        other => panic!("schema type {other} unknown to the checker"),
    }
}

/// The subset of JSON Schema 2020-12 that openapi.yaml uses.
fn check(value: &Value, schema: &Value, at: &str, errors: &mut Vec<String>) {
    let schema = resolve(schema);
    if let Some(ty) = schema.get("type") {
        let ok = match ty {
            Value::String(t) => type_matches(value, t),
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).any(|t| type_matches(value, t)),
            _ => true,
        };
        if !ok {
            errors.push(format!("{at}: {value} is not of type {ty}"));
            return;
        }
    }
    if let Some(c) = schema.get("const")
        && value != c
    {
        errors.push(format!("{at}: {value} is not {c}"));
    }
    if let Some(values) = schema.get("enum").and_then(Value::as_array)
        && !values.contains(value)
    {
        errors.push(format!("{at}: {value} not in {values:?}"));
    }
    if let (Some(min), Some(v)) = (schema.get("minimum").and_then(Value::as_f64), value.as_f64())
        && v < min
    {
        errors.push(format!("{at}: {v} < minimum {min}"));
    }
    if let (Some(max), Some(v)) = (schema.get("maximum").and_then(Value::as_f64), value.as_f64())
        && v > max
    {
        errors.push(format!("{at}: {v} > maximum {max}"));
    }
    if let (Some(p), Some(s)) = (schema.get("pattern").and_then(Value::as_str), value.as_str()) {
        // The only pattern used is a lower-case hex digest.
        if p == "^[0-9a-f]{64}$"
            && !(s.len() == 64
                && s.chars().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()))
        {
            errors.push(format!("{at}: {s:?} does not match {p}"));
        }
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(options) = schema.get(key).and_then(Value::as_array) {
            let matching = options
                .iter()
                .filter(|o| {
                    let mut e = Vec::new();
                    check(value, o, at, &mut e);
                    e.is_empty()
                })
                .count();
            let ok = if key == "oneOf" { matching == 1 } else { matching >= 1 };
            if !ok {
                errors.push(format!("{at}: {matching} of the {key} options match"));
            }
        }
    }
    if let Some(obj) = value.as_object() {
        let props = schema.get("properties").and_then(Value::as_object);
        for req in schema.get("required").and_then(Value::as_array).into_iter().flatten() {
            let req = req.as_str().unwrap_or_default();
            if !obj.contains_key(req) {
                errors.push(format!("{at}: missing required {req}"));
            }
        }
        for (k, v) in obj {
            match props.and_then(|p| p.get(k)) {
                Some(s) => check(v, s, &format!("{at}/{k}"), errors),
                None => match schema.get("additionalProperties") {
                    Some(Value::Bool(false)) => {
                        errors.push(format!("{at}: unexpected property {k}"))
                    }
                    Some(s @ Value::Object(_)) => check(v, s, &format!("{at}/{k}"), errors),
                    _ => {}
                },
            }
        }
    }
    if let (Some(items), Some(arr)) = (schema.get("items"), value.as_array()) {
        for (i, v) in arr.iter().enumerate() {
            check(v, items, &format!("{at}/{i}"), errors);
        }
    }
}

/// The node names of a binary glTF (its JSON chunk).
pub fn glb_node_names(glb: &[u8]) -> Vec<String> {
    let json_len = u32::from_le_bytes([glb[12], glb[13], glb[14], glb[15]]) as usize;
    let doc: Value = serde_json::from_slice(&glb[20..20 + json_len]).expect("glTF JSON");
    doc["nodes"]
        .as_array()
        .expect("nodes")
        .iter()
        .filter_map(|n| n["name"].as_str().map(str::to_owned))
        .collect()
}

/// Run the Khronos glTF validator on `glb`: `Some(report)` (numErrors, messages…), or `None`
/// with a message when node or `tests/js/node_modules` is missing — unless
/// `AVRECON_REQUIRE_GLTF_VALIDATOR` is set, as in CI, when that fails the test.
pub fn validate_glb(glb: &[u8]) -> Option<Value> {
    let js = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js");
    if !js.join("node_modules/gltf-validator").exists() {
        let why = "tests/js/node_modules is missing (npm ci --prefix tests/js)";
        assert!(std::env::var_os("AVRECON_REQUIRE_GLTF_VALIDATOR").is_none(), "{why}");
        eprintln!("skipped the glTF validator: {why}");
        return None;
    }
    let dir = tempfile::tempdir().expect("dir");
    let file = dir.path().join("model.glb");
    std::fs::write(&file, glb).expect("write glb");
    let out = std::process::Command::new("node")
        .arg(js.join("validate-gltf.mjs"))
        .arg(&file)
        .output()
        .expect("node runs");
    let line = String::from_utf8_lossy(&out.stdout);
    Some(serde_json::from_str(line.lines().next().unwrap_or("{}")).expect("validator report"))
}

/// The entry of side `side` (`-x`, `+x`…) in a room result's `room.boundaries` list, or null
/// when the side is not listed.
pub fn room_boundary<'a>(result: &'a Value, side: &str) -> &'a Value {
    static NULL: Value = Value::Null;
    let boundaries = result["room"]["boundaries"].as_array();
    boundaries.and_then(|b| b.iter().find(|b| b["side"] == side)).unwrap_or(&NULL)
}

/// Fetch job `id`'s `floor_plan.png`, check it decodes, and count its pixels of the wall colour
/// `rgb` (vision green, sound orange or both purple, src/kinds/room/floor_plan.rs).
pub async fn floor_plan_pixels(app: &TestApp, id: &str, rgb: [u8; 3]) -> usize {
    let response = app.get(&format!("/v1/jobs/{id}/artifacts/floor_plan.png")).await;
    assert_eq!(response.status(), 200, "floor_plan.png of {id}");
    assert_eq!(content_type(&response), "image/png");
    let png = response.bytes().await.expect("bytes");
    let img = image::load_from_memory(&png).expect("floor plan decodes").to_rgb8();
    assert!(img.width() >= 100 && img.height() >= 100, "{:?}", img.dimensions());
    img.pixels().filter(|p| p.0 == rgb).count()
}
