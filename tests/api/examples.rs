//! The built-in examples (`/v1/examples`): listed, downloadable, and run as demo jobs through
//! the upload intake; and the preview page's files, embedded in the binary.

use std::collections::BTreeSet;

use serde_json::Value;

use super::support::{TestApp, assert_problem, assert_schema};

#[tokio::test]
async fn examples_are_listed_downloadable_and_run_as_demo_jobs() {
    let app = TestApp::spawn(0).await;
    let list = app.get_json("/v1/examples").await;
    assert_schema(&list, "ExampleList");
    let examples = list.as_array().expect("examples");
    let kinds: BTreeSet<&str> = examples.iter().filter_map(|e| e["kind"].as_str()).collect();
    assert_eq!(kinds, BTreeSet::from(["room", "sonar"]), "{list}");
    for example in examples {
        let name = example["name"].as_str().expect("name");
        let files = example["files"].as_array().expect("files");
        for file in files {
            let response = app.get(file["href"].as_str().expect("href")).await;
            assert_eq!(response.status(), 200, "{file}");
            assert_eq!(
                response.headers()["content-type"],
                file["media_type"].as_str().expect("type")
            );
            assert!(
                response.headers()["content-disposition"]
                    .to_str()
                    .is_ok_and(|d| d.starts_with("attachment")),
                "{file}"
            );
            let bytes = response.bytes().await.expect("bytes");
            assert_eq!(bytes.len() as u64, file["bytes"].as_u64().expect("bytes"), "{file}");
            if file["part"] == "manifest" {
                let manifest: Value = serde_json::from_slice(&bytes).expect("manifest is JSON");
                assert_eq!(manifest["kind"], example["kind"], "{name}");
                assert!(manifest["truth"].is_object(), "{name}: the demo carries its truth");
            }
        }
        assert!(files.iter().filter(|f| f["part"].is_string()).count() >= 2, "{example}");

        // One click: the service synthesises the capture and queues it like an upload.
        let response =
            app.client.post(app.url(example["links"]["jobs"].as_str().expect("link"))).send().await;
        let response = response.expect("request");
        assert_eq!(response.status(), 202, "{name}");
        let location = response.headers()["location"].to_str().expect("location").to_owned();
        let job: Value = response.json().await.expect("job");
        assert_schema(&job, "Job");
        assert_eq!(job["kind"], example["kind"]);
        assert_eq!(location, job["links"]["self"].as_str().expect("self"));
        app.drain().await;
        let job = app.get_json(&location).await;
        assert_eq!(job["status"], "succeeded", "{name}: {job}");
        let result = app.get_json(&format!("{location}/result")).await;
        assert!(result["evaluation"].is_object(), "{name}: {result}");
        let glb = app.get(&format!("{location}/model.glb")).await;
        assert_eq!(glb.status(), 200);
    }
    let unknown = app.client.post(app.url("/v1/examples/nope/jobs")).send().await.expect("post");
    assert_problem(unknown, 404, "").await;
    assert_problem(app.get("/v1/examples/nope/manifest.json").await, 404, "").await;
    assert_problem(app.get("/v1/examples/sonar-prism-3views/secret.txt").await, 404, "").await;
    app.stop().await;
}

/// Relative module imports (`from './x.js'`, `import … from '../y.js'`) of a script.
fn relative_imports(source: &str) -> Vec<String> {
    let mut found = Vec::new();
    for quote in ['\'', '"'] {
        for piece in source.split(&format!("from {quote}")).skip(1) {
            if let Some(spec) = piece.split(quote).next()
                && (spec.starts_with("./") || spec.starts_with("../"))
            {
                found.push(spec.to_owned());
            }
        }
    }
    found
}

/// `dir/a/b.js` + `../c.js` → `dir/c.js`.
fn resolve(from: &str, spec: &str) -> String {
    let mut parts: Vec<&str> = from.split('/').collect();
    parts.pop();
    for segment in spec.split('/') {
        match segment {
            "." => {}
            ".." => {
                parts.pop();
            }
            s => parts.push(s),
        }
    }
    parts.join("/")
}

#[tokio::test]
async fn the_page_and_its_static_files_are_served_from_the_binary() {
    let app = TestApp::spawn(0).await;
    let page = app.get("/").await;
    assert_eq!(page.status(), 200);
    let html = page.text().await.expect("html");
    assert!(html.contains(r#"<script type="importmap">"#), "{html}");
    assert!(html.contains(r#""three": "/static/vendor/three/build/three.module.js""#));
    assert!(html.contains(r#"src="/static/app.js""#));

    let served: BTreeSet<&str> = avrecon::http::assets::paths().collect();
    for needed in
        ["app.js", "style.css", "vendor/three/LICENSE", "vendor/three/build/three.module.js"]
    {
        assert!(served.contains(needed), "{needed} is not served");
    }
    for path in &served {
        let response = app.get(&format!("/static/{path}")).await;
        assert_eq!(response.status(), 200, "{path}");
        let headers = response.headers().clone();
        let etag = headers["etag"].to_str().expect("etag").to_owned();
        let expected_cache =
            if path.starts_with("vendor/") { "public, max-age=86400" } else { "no-cache" };
        assert_eq!(headers["cache-control"], expected_cache, "{path}");
        let body = response.text().await.expect("text");
        if path.ends_with(".js") {
            assert_eq!(headers["content-type"], "text/javascript; charset=utf-8", "{path}");
            // Every relative import is served too, so the browser never meets a 404.
            for spec in relative_imports(&body) {
                let target = resolve(path, &spec);
                assert!(
                    served.contains(target.as_str()),
                    "{path} imports {spec}: {target} is not served"
                );
            }
        }
        if !path.starts_with("vendor/") {
            // Our own files fetch nothing from outside the service.
            assert!(!body.contains("http://") && !body.contains("https://"), "{path} names a URL");
        }
        let again = app
            .client
            .get(app.url(&format!("/static/{path}")))
            .header("if-none-match", &etag)
            .send()
            .await
            .expect("request");
        assert_eq!(again.status(), 304, "{path}");
    }
    assert!(!html.contains("http://") && !html.contains("https://"), "index.html names a URL");
    let license = app.get("/static/vendor/three/LICENSE").await.text().await.expect("license");
    assert!(license.contains("MIT"), "{license}");
    for missing in ["/static/nope.js", "/static/../Cargo.toml", "/static/vendor/three/src/Three.js"]
    {
        assert_problem(app.get(missing).await, 404, "").await;
    }
    app.stop().await;
}
