//! The job lifecycle through the API: create, get, events, result, model, artifacts (ETag,
//! Range), list with pagination and filters, idempotency, cancel, delete, failures and panics,
//! concurrency and the queue limit.

use futures_util::StreamExt;
use serde_json::{Value, json};

use super::support::{TestApp, assert_problem, assert_schema, form, test_manifest};

#[tokio::test]
async fn a_job_runs_from_upload_to_model() {
    let app = TestApp::spawn(0).await;
    let data = b"some capture bytes".to_vec();
    let response = app
        .post_job(form(&test_manifest(3, 1, json!({"name": "first"})), &[("data", data.clone())]))
        .await;
    assert_eq!(response.status(), 202);
    let location = response.headers()["location"].to_str().expect("location").to_owned();
    let job: Value = response.json().await.expect("json");
    assert_schema(&job, "Job");
    assert_eq!(location, format!("/v1/jobs/{}", job["id"].as_str().expect("id")));
    assert_eq!(
        (job["status"].as_str(), job["stage"].as_str(), job["name"].as_str()),
        (Some("queued"), Some("queued"), Some("first"))
    );
    let id = job["id"].as_str().expect("id").to_owned();

    // Not done yet: result and model are 409 problems.
    assert_problem(app.get(&format!("/v1/jobs/{id}/result")).await, 409, "").await;
    assert_eq!(app.drain().await, 1);

    let job = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_schema(&job, "Job");
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"], 1.0);
    assert_eq!(job["attempts"], 1);
    assert!(job["started_at"].is_string() && job["finished_at"].is_string());

    let result = app.get_json(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(result["steps"], 3);
    assert!(result["timings_ms"]["compute"].is_u64(), "{result}");
    let digest = avrecon::storage::hex(&<sha2::Sha256 as sha2::Digest>::digest(&data));
    assert_eq!(
        result["inputs"][0],
        format!("data[0] {digest}"),
        "the pipeline saw the uploaded bytes"
    );

    let artifacts = app.get_json(&format!("/v1/jobs/{id}/artifacts")).await;
    let names: Vec<&str> = artifacts
        .as_array()
        .expect("list")
        .iter()
        .map(|a| {
            assert_schema(a, "Artifact");
            a["name"].as_str().expect("name")
        })
        .collect();
    assert_eq!(names, ["inputs.txt", "model.glb", "result.json"]);

    // The model, with ETag revalidation and byte ranges.
    let model = app.get(&format!("/v1/jobs/{id}/model.glb")).await;
    assert_eq!(model.status(), 200);
    assert_eq!(model.headers()["content-type"], "model/gltf-binary");
    let etag = model.headers()["etag"].to_str().expect("etag").to_owned();
    let glb = model.bytes().await.expect("bytes");
    assert_eq!(&glb[0..4], b"glTF");
    let again = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/model.glb")))
        .header("if-none-match", &etag)
        .send()
        .await
        .expect("req");
    assert_eq!(again.status(), 304);
    let part = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/artifacts/model.glb")))
        .header("range", "bytes=4-11")
        .send()
        .await
        .expect("req");
    assert_eq!(part.status(), 206);
    assert_eq!(part.headers()["content-range"], format!("bytes 4-11/{}", glb.len()));
    assert_eq!(part.bytes().await.expect("bytes"), glb[4..12]);
    let tail = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/artifacts/model.glb")))
        .header("range", "bytes=-4")
        .send()
        .await
        .expect("req");
    assert_eq!(tail.bytes().await.expect("bytes"), glb[glb.len() - 4..]);
    let beyond = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/artifacts/model.glb")))
        .header("range", format!("bytes={}-", glb.len()))
        .send()
        .await
        .expect("req");
    assert_eq!(beyond.status(), 416);
    assert_eq!(beyond.headers()["content-range"], format!("bytes */{}", glb.len()));
    let stale = app
        .client
        .get(app.url(&format!("/v1/jobs/{id}/artifacts/model.glb")))
        .header("range", "bytes=0-3")
        .header("if-range", "\"other\"")
        .send()
        .await
        .expect("req");
    assert_eq!(stale.status(), 200, "a stale If-Range gets the whole body");
    assert_problem(app.get(&format!("/v1/jobs/{id}/artifacts/nothing.png")).await, 404, "").await;

    // Delete removes everything.
    let deleted = app.client.delete(app.url(&format!("/v1/jobs/{id}"))).send().await.expect("req");
    assert_eq!(deleted.status(), 204);
    assert_problem(app.get(&format!("/v1/jobs/{id}")).await, 404, "").await;
    assert_problem(app.get(&format!("/v1/jobs/{id}/artifacts/model.glb")).await, 404, "").await;
    let job_id = avrecon::jobs::JobId::parse(&id).expect("id");
    assert!(app.service.store.job_inputs(&job_id).await.expect("db").is_empty());
    assert!(app.service.store.list_artifacts(&job_id).await.expect("db").is_empty());
    app.stop().await;
}

#[tokio::test]
async fn events_stream_progress_and_close_after_the_final_state() {
    let app = TestApp::spawn(0).await;
    let job = app.submit(form(&test_manifest(5, 120, json!({})), &[])).await;
    let id = job["id"].as_str().expect("id").to_owned();
    let response = app.get(&format!("/v1/jobs/{id}/events")).await;
    assert_eq!(response.status(), 200);
    assert_eq!(response.headers()["content-type"], "text/event-stream");
    let collect = tokio::spawn(async move {
        let mut text = String::new();
        let mut body = response.bytes_stream();
        while let Some(chunk) = body.next().await {
            text.push_str(&String::from_utf8_lossy(&chunk.expect("chunk")));
        }
        text
    });
    app.drain().await;
    let text = tokio::time::timeout(std::time::Duration::from_secs(30), collect)
        .await
        .expect("stream closes")
        .expect("task");
    let jobs: Vec<Value> = text
        .lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .map(|d| serde_json::from_str(d).expect("job json"))
        .collect();
    for j in &jobs {
        assert_schema(j, "Job");
    }
    let statuses: Vec<&str> = jobs.iter().filter_map(|j| j["status"].as_str()).collect();
    assert_eq!(statuses.first(), Some(&"queued"), "{statuses:?}");
    assert_eq!(statuses.last(), Some(&"succeeded"), "{statuses:?}");
    let progress: Vec<f64> = jobs.iter().filter_map(|j| j["progress"].as_f64()).collect();
    assert!(progress.windows(2).all(|w| w[1] >= w[0] || w[1] == 0.0), "{progress:?}");
    let in_compute = jobs.iter().filter(|j| j["stage"] == "compute").count();
    assert!(in_compute >= 3, "progress inside a stage is reported: {statuses:?} {progress:?}");
    app.stop().await;
}

#[tokio::test]
async fn listing_pages_with_a_cursor_and_filters() {
    let app = TestApp::spawn(0).await;
    let mut ids = Vec::new();
    for i in 0..5 {
        let job = app.submit(form(&test_manifest(0, 0, json!({"fail": i == 1})), &[])).await;
        ids.push(job["id"].as_str().expect("id").to_owned());
    }
    app.drain().await;
    let mut seen = Vec::new();
    let mut path = "/v1/jobs?limit=2".to_owned();
    loop {
        let page = app.get_json(&path).await;
        assert_schema(&page, "JobPage");
        assert!(page["items"].as_array().expect("items").len() <= 2);
        seen.extend(
            page["items"]
                .as_array()
                .expect("items")
                .iter()
                .map(|j| j["id"].as_str().expect("id").to_owned()),
        );
        match page["next_cursor"].as_str() {
            Some(c) => path = format!("/v1/jobs?limit=2&cursor={c}"),
            None => break,
        }
    }
    ids.reverse();
    assert_eq!(seen, ids, "newest first, each job once");
    let failed = app.get_json("/v1/jobs?status=failed").await;
    assert_eq!(failed["items"].as_array().expect("items").len(), 1);
    assert_eq!(failed["items"][0]["error"]["type"], "/problems/reconstruction-failed");
    let none = app.get_json("/v1/jobs?kind=sonar").await;
    assert!(none["items"].as_array().expect("items").is_empty());
    assert_problem(app.get("/v1/jobs?status=done").await, 400, "status").await;
    assert_problem(app.get("/v1/jobs?limit=0").await, 400, "limit").await;
    assert_problem(app.get("/v1/jobs?limit=101").await, 400, "limit").await;
    assert_problem(app.get("/v1/jobs?cursor=zz").await, 400, "cursor").await;
    assert_problem(app.get("/v1/jobs?colour=red").await, 400, "query").await;
    app.stop().await;
}

#[tokio::test]
async fn idempotency_key_returns_the_same_job_for_the_same_request() {
    let app = TestApp::spawn(0).await;
    let manifest = test_manifest(1, 0, json!({}));
    let send = |bytes: Vec<u8>, key: &'static str| {
        let request = app
            .client
            .post(app.url("/v1/jobs"))
            .header("idempotency-key", key)
            .multipart(form(&manifest, &[("data", bytes)]));
        async move { request.send().await.expect("request") }
    };
    let first = send(b"abc".to_vec(), "key-1").await;
    assert_eq!(first.status(), 202);
    let first: Value = first.json().await.expect("json");
    let replay = send(b"abc".to_vec(), "key-1").await;
    assert_eq!(replay.status(), 202);
    assert_eq!(replay.headers()["idempotent-replayed"], "true");
    let replay: Value = replay.json().await.expect("json");
    assert_eq!(first["id"], replay["id"]);
    assert_problem(send(b"abd".to_vec(), "key-1").await, 422, "Idempotency-Key").await;
    let other = send(b"abc".to_vec(), "key-2").await;
    let other: Value = other.json().await.expect("json");
    assert_ne!(other["id"], first["id"]);
    let bad_key = app
        .client
        .post(app.url("/v1/jobs"))
        .header("idempotency-key", "")
        .multipart(form(&manifest, &[]))
        .send()
        .await
        .expect("req");
    assert_problem(bad_key, 400, "Idempotency-Key").await;
    let page = app.get_json("/v1/jobs").await;
    assert_eq!(page["items"].as_array().expect("items").len(), 2);
    app.stop().await;
}

#[tokio::test]
async fn cancel_stops_queued_and_running_jobs() {
    let app = TestApp::spawn(1).await;
    let running =
        app.submit(form(&test_manifest(1, 0, json!({"wait_for_cancel": true})), &[])).await;
    let running_id = running["id"].as_str().expect("id").to_owned();
    app.wait_for(&running_id, |s| s == avrecon::jobs::JobStatus::Running).await;
    // The only worker is busy: this one stays queued.
    let queued = app.submit(form(&test_manifest(1, 0, json!({})), &[])).await;
    let queued_id = queued["id"].as_str().expect("id").to_owned();
    let response = app
        .client
        .post(app.url(&format!("/v1/jobs/{queued_id}/cancel")))
        .send()
        .await
        .expect("req");
    assert_eq!(response.status(), 202);
    let job: Value = response.json().await.expect("json");
    assert_eq!(job["status"], "cancelled");
    let response = app
        .client
        .post(app.url(&format!("/v1/jobs/{running_id}/cancel")))
        .send()
        .await
        .expect("req");
    assert_eq!(response.status(), 202);
    let job: Value = response.json().await.expect("json");
    assert_eq!(
        (job["status"].as_str(), job["cancel_requested"].as_bool()),
        (Some("running"), Some(true))
    );
    let job = app.wait_final(&running_id).await;
    assert_eq!(job["status"], "cancelled", "{job}");
    assert_eq!(job["error"], Value::Null);
    let again = app
        .client
        .post(app.url(&format!("/v1/jobs/{running_id}/cancel")))
        .send()
        .await
        .expect("req");
    assert_problem(again, 409, "").await;
    let missing = app
        .client
        .post(app.url("/v1/jobs/00000000-0000-7000-8000-000000000000/cancel"))
        .send()
        .await
        .expect("req");
    assert_problem(missing, 404, "").await;
    app.stop().await;
}

#[tokio::test]
async fn a_panicking_pipeline_fails_its_job_and_the_worker_goes_on() {
    let app = TestApp::spawn(1).await;
    let bad = app.submit(form(&test_manifest(2, 0, json!({"panic": true})), &[])).await;
    let silent = app.submit(form(&test_manifest(1, 0, json!({"no_result": true})), &[])).await;
    let good = app.submit(form(&test_manifest(2, 0, json!({})), &[])).await;
    let bad = app.wait_final(bad["id"].as_str().expect("id")).await;
    assert_eq!(bad["status"], "failed");
    assert_schema(&bad["error"], "Problem");
    assert_eq!(bad["error"]["type"], "/problems/pipeline-panic");
    assert!(bad["error"]["detail"].as_str().expect("detail").contains("compute"), "{bad}");
    let silent = app.wait_final(silent["id"].as_str().expect("id")).await;
    assert_eq!(silent["error"]["type"], "/problems/no-result");
    let good = app.wait_final(good["id"].as_str().expect("id")).await;
    assert_eq!(good["status"], "succeeded", "the same worker took the next job");
    assert_problem(
        app.get(&format!("/v1/jobs/{}/result", bad["id"].as_str().expect("id"))).await,
        409,
        "",
    )
    .await;
    app.stop().await;
}

#[tokio::test]
async fn twenty_concurrent_uploads_all_land_and_run() {
    let app = TestApp::spawn(2).await;
    let uploads = (0..20u8).map(|i| {
        let request = app.client.post(app.url("/v1/jobs")).multipart(form(
            &test_manifest(2, 5, json!({})),
            &[("data", vec![i; 200_000 + usize::from(i)])],
        ));
        async move { request.send().await.expect("request") }
    });
    let responses = futures_util::future::join_all(uploads).await;
    let mut ids = Vec::new();
    for r in responses {
        assert_eq!(r.status(), 202);
        let job: Value = r.json().await.expect("json");
        ids.push(job["id"].as_str().expect("id").to_owned());
    }
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 20);
    for (i, id) in ids.iter().enumerate() {
        let job = app.wait_final(id).await;
        assert_eq!(job["status"], "succeeded", "job {i}: {job}");
        let result = app.get_json(&format!("/v1/jobs/{id}/result")).await;
        assert!(result["inputs"][0].as_str().expect("digest").starts_with("data[0] "));
    }
    let info = app.get_json("/v1/info").await;
    assert_eq!(info["jobs"]["succeeded"], 20);
    app.stop().await;
}

#[tokio::test]
async fn a_full_queue_answers_429_with_retry_after() {
    let app = TestApp::spawn_with(0, |l| l.max_queue = 3).await;
    for _ in 0..3 {
        app.submit(form(&test_manifest(0, 0, json!({})), &[])).await;
    }
    let response = app.post_job(form(&test_manifest(0, 0, json!({})), &[])).await;
    let retry: u64 =
        response.headers()["retry-after"].to_str().expect("header").parse().expect("seconds");
    assert!(retry >= 1);
    assert_problem(response, 429, "").await;
    app.drain().await;
    app.submit(form(&test_manifest(0, 0, json!({})), &[])).await;
    app.stop().await;
}

#[tokio::test]
async fn operations_endpoints_report_the_service() {
    let app = TestApp::spawn_with(0, |l| l.max_image_pixels = 1234).await;
    let job = app.submit(form(&test_manifest(1, 0, json!({})), &[])).await;
    app.drain().await;
    let info = app.get_json("/v1/info").await;
    assert_schema(&info, "Info");
    assert_eq!(info["limits"]["max_image_pixels"], 1234);
    assert_eq!(info["workers"], 0);
    assert!(info["kinds"].as_array().expect("kinds").contains(&json!("test")));
    assert!(info["database_bytes"].as_i64().expect("size") > 0);
    assert_schema(&app.get_json("/healthz").await, "Health");
    assert_schema(&app.get_json("/readyz").await, "Health");
    let metrics = app.get("/metrics").await;
    assert!(metrics.headers()["content-type"].to_str().expect("ct").starts_with("text/plain"));
    let text = metrics.text().await.expect("text");
    assert!(text.contains("avrecon_jobs{status=\"succeeded\"} 1"), "{text}");
    assert!(text.contains("avrecon_queue_depth 0"), "{text}");
    assert!(
        text.contains("avrecon_stage_duration_seconds_count{kind=\"test\",stage=\"compute\"} 1"),
        "{text}"
    );
    assert!(text.contains("avrecon_http_request_duration_seconds_count{method=\"POST\",route=\"/v1/jobs\",status=\"202\"} 1"), "{text}");
    let page = app.get("/").await;
    assert!(page.text().await.expect("html").contains("<title>avrecon</title>"));
    assert!(
        app.get("/openapi.yaml").await.text().await.expect("yaml").starts_with("openapi: 3.1.0")
    );
    assert_problem(app.get("/v1/nothing").await, 404, "").await;
    let wrong = app.client.put(app.url("/v1/info")).send().await.expect("req");
    assert_problem(wrong, 405, "").await;
    assert_problem(app.get("/v1/jobs/not-a-uuid").await, 404, "").await;
    let _ = job;
    app.stop().await;
}

#[tokio::test]
async fn a_job_whose_lease_expires_is_requeued_and_finishes() {
    let app = TestApp::spawn_with(0, |l| l.lease_seconds = 1).await;
    let created = app.submit(form(&test_manifest(1, 0, json!({})), &[])).await;
    let id = created["id"].as_str().expect("id").to_owned();
    // A worker of a dead process claims the job and is never heard of again.
    let ghost =
        app.service.store.claim_next("ghost/0", avrecon::domain::now_ms() + 200).await.expect("db");
    assert_eq!(ghost.map(|j| j.attempts), Some(1));
    let requeued = app.wait_for(&id, |s| s == avrecon::jobs::JobStatus::Queued).await;
    assert_eq!(requeued["attempts"], 1);
    app.drain().await;
    let done = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2, "{done}");
    let job = avrecon::jobs::JobId::parse(&id).expect("id");
    let transitions = app.service.store.job_transitions(&job).await.expect("db");
    let statuses: Vec<&str> = transitions.iter().map(|(_, s, _)| s.as_str()).collect();
    assert_eq!(
        statuses,
        ["queued", "running", "queued", "running", "succeeded"],
        "{transitions:?}"
    );
    app.stop().await;
}

#[tokio::test]
async fn a_job_whose_workers_keep_dying_fails_with_worker_lost() {
    let app = TestApp::spawn_with(0, |l| {
        l.lease_seconds = 1;
        l.max_attempts = 1;
    })
    .await;
    let created = app.submit(form(&test_manifest(1, 0, json!({})), &[])).await;
    let id = created["id"].as_str().expect("id").to_owned();
    let ghost =
        app.service.store.claim_next("ghost/0", avrecon::domain::now_ms() + 100).await.expect("db");
    assert!(ghost.is_some());
    let done = app.wait_final(&id).await;
    assert_eq!(done["status"], "failed", "{done}");
    assert_eq!(done["error"]["type"], "/problems/worker-lost", "{done}");
    assert_eq!(app.drain().await, 0, "a failed job is not run again");
    app.stop().await;
}

#[tokio::test]
async fn the_shipped_build_refuses_kinds_it_cannot_run() {
    let registry = avrecon::kinds::shipped();
    assert!(registry.kinds().contains(&"sonar"));
    let limits = avrecon::config::Limits::default();
    assert!(registry.kinds().contains(&"room"));
    for kind in ["test", "lidar"] {
        let manifest = json!({"kind": kind}).to_string();
        let problem = avrecon::jobs::intake::accept(&registry, manifest.as_bytes(), &[], &limits)
            .expect_err("refused");
        assert_eq!(problem.status, 422);
        assert_eq!(problem.errors[0].field, "/kind", "{problem:?}");
        assert!(problem.detail.contains("this service runs: room, sonar"), "{problem:?}");
    }
}
