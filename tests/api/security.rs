//! Auth and isolation, CORS, hostile uploads (stalls, too many at once, client file names), the
//! low-disk watermark and job expiry (issue 8 points 1–3).

use std::sync::Arc;
use std::time::Duration;

use avrecon::http::auth::Tokens;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use super::support::{TestApp, assert_problem, assert_schema, form, test_manifest};

const ALICE: &str = "alice-secret-0123456789";
const BOB: &str = "bob-secret-9876543210";

async fn app_with_tokens(tune: impl FnOnce(&mut avrecon::config::Config)) -> TestApp {
    TestApp::spawn_config(0, |config| {
        let tokens = Tokens::parse(&format!("alice:{ALICE}\nbob:{BOB}\n")).expect("tokens");
        config.auth.tokens = Some(Arc::new(tokens));
        tune(config);
    })
    .await
}

fn with_token(request: reqwest::RequestBuilder, token: &str) -> reqwest::RequestBuilder {
    request.header("authorization", format!("Bearer {token}"))
}

#[tokio::test]
async fn with_auth_on_every_v1_call_needs_a_known_token() {
    let app = app_with_tokens(|_| {}).await;
    for path in ["/v1/jobs", "/v1/info", "/v1/jobs/0190a0a0-0000-7000-8000-000000000000"] {
        let response = app.get(path).await;
        assert_eq!(
            response.headers().get("www-authenticate").and_then(|v| v.to_str().ok()),
            Some("Bearer realm=\"avrecon\""),
            "{path}"
        );
        let body = assert_problem(response, 401, "").await;
        assert_eq!(body["type"], "/problems/unauthorized");
        let wrong = with_token(app.client.get(app.url(path)), "not-a-token").send().await;
        assert_problem(wrong.expect("request"), 401, "").await;
    }
    let upload = app.post_job(form(&test_manifest(1, 0, json!({})), &[])).await;
    assert_problem(upload, 401, "").await;
    // Open by default: health, the page and the API document; /metrics is not.
    assert_eq!(app.get("/healthz").await.status(), 200);
    assert_eq!(app.get("/readyz").await.status(), 200);
    assert_eq!(app.get("/").await.status(), 200);
    assert_eq!(app.get("/openapi.yaml").await.status(), 200);
    assert_problem(app.get("/metrics").await, 401, "").await;
    let metrics = with_token(app.client.get(app.url("/metrics")), ALICE).send().await;
    assert_eq!(metrics.expect("request").status(), 200);
    let info = with_token(app.client.get(app.url("/v1/info")), BOB).send().await;
    assert_eq!(info.expect("request").status(), 200);
    app.stop().await;
}

#[tokio::test]
async fn metrics_and_health_openness_is_configurable() {
    let app = app_with_tokens(|c| {
        c.auth.metrics_public = true;
        c.auth.health_public = false;
    })
    .await;
    assert_eq!(app.get("/metrics").await.status(), 200);
    assert_problem(app.get("/healthz").await, 401, "").await;
    assert_problem(app.get("/readyz").await, 401, "").await;
    let health = with_token(app.client.get(app.url("/healthz")), ALICE).send().await;
    assert_eq!(health.expect("request").status(), 200);
    app.stop().await;
}

#[tokio::test]
async fn a_token_sees_and_touches_only_its_own_jobs() {
    let app = app_with_tokens(|_| {}).await;
    let submit = |token: &'static str| {
        let request = app.client.post(app.url("/v1/jobs"));
        with_token(request, token)
            .multipart(form(&test_manifest(1, 0, json!({})), &[("data", vec![1, 2, 3])]))
            .send()
    };
    let response = submit(ALICE).await.expect("request");
    assert_eq!(response.status(), 202);
    let alices: Value = response.json().await.expect("json");
    let id = alices["id"].as_str().expect("id").to_owned();
    let response = submit(BOB).await.expect("request");
    assert_eq!(response.status(), 202);
    let bobs: Value = response.json().await.expect("json");
    app.drain().await;

    let get = |token: &'static str, path: String| {
        with_token(app.client.get(app.url(&path)), token).send()
    };
    // Alice sees her job and its outputs.
    for path in [
        format!("/v1/jobs/{id}"),
        format!("/v1/jobs/{id}/result"),
        format!("/v1/jobs/{id}/model.glb"),
        format!("/v1/jobs/{id}/artifacts"),
    ] {
        assert_eq!(get(ALICE, path.clone()).await.expect("request").status(), 200, "{path}");
    }
    // To Bob it does not exist: every read, the event stream, cancel and delete are 404.
    for path in [
        format!("/v1/jobs/{id}"),
        format!("/v1/jobs/{id}/result"),
        format!("/v1/jobs/{id}/model.glb"),
        format!("/v1/jobs/{id}/artifacts"),
        format!("/v1/jobs/{id}/artifacts/result.json"),
        format!("/v1/jobs/{id}/events"),
    ] {
        assert_problem(get(BOB, path).await.expect("request"), 404, "").await;
    }
    let cancel = with_token(app.client.post(app.url(&format!("/v1/jobs/{id}/cancel"))), BOB);
    assert_problem(cancel.send().await.expect("request"), 404, "").await;
    let delete = with_token(app.client.delete(app.url(&format!("/v1/jobs/{id}"))), BOB);
    assert_problem(delete.send().await.expect("request"), 404, "").await;
    // Lists hold only the caller's jobs.
    for (token, own) in [(ALICE, &alices), (BOB, &bobs)] {
        let page: Value =
            get(token, "/v1/jobs".into()).await.expect("request").json().await.expect("json");
        assert_schema(&page, "JobPage");
        let ids: Vec<&str> = page["items"]
            .as_array()
            .expect("items")
            .iter()
            .filter_map(|j| j["id"].as_str())
            .collect();
        assert_eq!(ids, vec![own["id"].as_str().expect("id")]);
    }
    // The same idempotency key of two tokens makes two jobs.
    let keyed = |token: &'static str| {
        with_token(app.client.post(app.url("/v1/jobs")), token)
            .header("idempotency-key", "same-key")
            .multipart(form(&test_manifest(1, 0, json!({})), &[("data", vec![9])]))
            .send()
    };
    let a: Value = keyed(ALICE).await.expect("request").json().await.expect("json");
    let b: Value = keyed(BOB).await.expect("request").json().await.expect("json");
    assert_ne!(a["id"], b["id"]);
    // Alice's job survived Bob's attempts.
    let job: Value =
        get(ALICE, format!("/v1/jobs/{id}")).await.expect("request").json().await.expect("json");
    assert_eq!(job["status"], "succeeded");
    app.stop().await;
}

#[tokio::test]
async fn cors_is_off_by_default_and_allows_only_configured_origins() {
    let app = TestApp::spawn(0).await;
    let response =
        app.client.get(app.url("/v1/info")).header("origin", "https://lab.example").send().await;
    assert!(response.expect("request").headers().get("access-control-allow-origin").is_none());
    app.stop().await;

    let app = TestApp::spawn_config(0, |c| {
        c.cors_origins = vec!["https://lab.example".parse().expect("origin")];
    })
    .await;
    let allowed = app
        .client
        .get(app.url("/v1/info"))
        .header("origin", "https://lab.example")
        .send()
        .await
        .expect("request");
    assert_eq!(
        allowed.headers().get("access-control-allow-origin").and_then(|v| v.to_str().ok()),
        Some("https://lab.example")
    );
    let preflight = app
        .client
        .request(reqwest::Method::OPTIONS, app.url("/v1/jobs"))
        .header("origin", "https://lab.example")
        .header("access-control-request-method", "POST")
        .header("access-control-request-headers", "authorization")
        .send()
        .await
        .expect("request");
    assert!(preflight.status().is_success(), "{}", preflight.status());
    assert!(preflight.headers().get("access-control-allow-methods").is_some());
    let other = app
        .client
        .get(app.url("/v1/info"))
        .header("origin", "https://elsewhere.example")
        .send()
        .await
        .expect("request");
    assert!(other.headers().get("access-control-allow-origin").is_none());
    app.stop().await;
}

/// Start a multipart upload by hand and stop sending after the first bytes of a file part.
async fn stalled_upload(app: &TestApp) -> tokio::net::TcpStream {
    let addr = app.base.trim_start_matches("http://").to_owned();
    let mut stream = tokio::net::TcpStream::connect(addr).await.expect("connect");
    let boundary = "XstallX";
    let head = format!(
        "POST /v1/jobs HTTP/1.1\r\nhost: x\r\ncontent-type: multipart/form-data; boundary={boundary}\r\n\
         content-length: 100000\r\n\r\n--{boundary}\r\ncontent-disposition: form-data; name=\"data\"; \
         filename=\"a.bin\"\r\n\r\nfirst bytes"
    );
    stream.write_all(head.as_bytes()).await.expect("write");
    stream
}

async fn read_response(stream: &mut tokio::net::TcpStream) -> String {
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(20), async {
        let mut chunk = [0u8; 4096];
        while let Ok(n) = stream.read(&mut chunk).await {
            if n == 0 {
                break;
            }
            buf.extend_from_slice(&chunk[..n]);
            if String::from_utf8_lossy(&buf).contains("}") {
                break;
            }
        }
    })
    .await;
    String::from_utf8_lossy(&buf).into_owned()
}

#[tokio::test]
async fn a_stalled_upload_times_out_with_408_and_frees_its_slot() {
    let app = TestApp::spawn_with(0, |l| {
        l.upload_stall_seconds = 1;
        l.max_concurrent_uploads = 1;
    })
    .await;
    let mut stalled = stalled_upload(&app).await;
    // While it holds the only upload slot, another upload is turned away with 429.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let busy = app.post_job(form(&test_manifest(1, 0, json!({})), &[("data", vec![1])])).await;
    assert!(busy.headers().get("retry-after").is_some());
    let body = assert_problem(busy, 429, "").await;
    assert_eq!(body["type"], "/problems/too-many-uploads");
    // The stalled one is answered 408, naming the part it stalled in.
    let response = read_response(&mut stalled).await;
    assert!(response.starts_with("HTTP/1.1 408"), "{response}");
    assert!(response.contains("application/problem+json"), "{response}");
    assert!(response.contains("\"field\":\"data\""), "{response}");
    // And the slot is free again.
    let job = app.submit(form(&test_manifest(1, 0, json!({})), &[("data", vec![1])])).await;
    assert_eq!(job["status"], "queued");
    app.stop().await;
}

#[tokio::test]
async fn an_upload_slower_than_the_total_timeout_gets_408() {
    let app = TestApp::spawn_with(0, |l| {
        l.upload_stall_seconds = 30;
        l.upload_timeout_seconds = 2;
    })
    .await;
    let mut slow = stalled_upload(&app).await;
    // Trickle a byte every 300 ms: never stalled, but too slow in all.
    let trickle = async {
        for _ in 0..20 {
            tokio::time::sleep(Duration::from_millis(300)).await;
            if slow.write_all(b"x").await.is_err() {
                break;
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(3), trickle).await.ok();
    let response = read_response(&mut slow).await;
    assert!(response.starts_with("HTTP/1.1 408"), "{response}");
    assert!(response.contains("longer than 2 s"), "{response}");
    app.stop().await;
}

#[tokio::test]
async fn low_disk_refuses_new_jobs_with_507_and_keeps_earlier_ones() {
    let app = TestApp::spawn_with(0, |l| l.min_free_bytes = u64::MAX).await;
    let response = app.post_job(form(&test_manifest(1, 0, json!({})), &[("data", vec![1])])).await;
    assert!(response.headers().get("retry-after").is_some());
    let body = assert_problem(response, 507, "").await;
    assert_eq!(body["type"], "/problems/insufficient-storage");
    let info = app.get_json("/v1/info").await;
    assert_schema(&info, "Info");
    assert_eq!(info["limits"]["min_free_bytes"], u64::MAX);
    app.stop().await;
}

#[tokio::test]
async fn client_file_names_never_reach_the_file_system() {
    let app = TestApp::spawn(0).await;
    // `form` names every file part `../../etc/evil-{i}.bin`.
    let job = app.submit(form(&test_manifest(1, 0, json!({})), &[("data", vec![7; 1000])])).await;
    app.drain().await;
    let id = job["id"].as_str().expect("id");
    assert_eq!(app.get_json(&format!("/v1/jobs/{id}")).await["status"], "succeeded");
    let mut names = Vec::new();
    let mut stack = vec![app.data_dir().to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("read dir").flatten() {
            names.push(entry.file_name().to_string_lossy().into_owned());
            if entry.path().is_dir() {
                stack.push(entry.path());
            }
        }
    }
    assert!(names.iter().all(|n| !n.contains("evil")), "{names:?}");
    assert!(!std::path::Path::new("/etc/evil-0.bin").exists());
    if let Some(parent) = app.data_dir().parent() {
        assert!(!parent.join("etc").join("evil-0.bin").exists());
    }
    app.stop().await;
}

#[tokio::test]
async fn finished_jobs_expire_and_their_space_is_reclaimed() {
    let app = TestApp::spawn_with(0, |l| l.job_ttl_seconds = 1).await;
    let job =
        app.submit(form(&test_manifest(1, 0, json!({})), &[("data", vec![3; 2_000_000])])).await;
    let id = job["id"].as_str().expect("id").to_owned();
    app.drain().await;
    let grown = app.service.store.size_bytes().await.expect("size");
    // Expiry runs every quarter of the TTL; give it a few periods.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let status = app.get(&format!("/v1/jobs/{id}")).await.status();
        if status == 404 {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "job {id} did not expire");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let id = avrecon::domain::JobId::parse(&id).expect("job id");
    assert!(app.service.store.job_inputs(&id).await.expect("db").is_empty(), "its bytes are gone");
    if app.database().is_some() {
        // PostgreSQL keeps the freed pages for reuse (autovacuum); it gives no file back.
        app.stop().await;
        return;
    }
    // SQLite gives the space back right after the delete.
    let shrunk = loop {
        let after = app.service.store.size_bytes().await.expect("size");
        if after < grown - 1_000_000 {
            break after;
        }
        assert!(tokio::time::Instant::now() < deadline, "database stayed at {after} bytes");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let info = app.get_json("/v1/info").await;
    assert!(info["database_bytes"].as_i64().expect("bytes") <= shrunk);
    assert_eq!(app.service.store.integrity_check().await.expect("check"), "ok");
    app.stop().await;
}
