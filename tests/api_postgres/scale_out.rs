//! What a shared database adds, in one test process: several API nodes on one PostgreSQL
//! database share jobs, idempotency keys, events and cancels, and report the cluster; a lost
//! connection answers 503 with `Retry-After` and loses nothing. (The cluster of real processes
//! killed with SIGKILL is `cluster.rs`.)

use std::net::SocketAddr;
use std::time::Duration;

use avrecon::jobs::JobStatus;
use avrecon::storage::DatabaseUrl;
use futures_util::StreamExt;
use serde_json::{Value, json};

use super::support::{TestApp, assert_problem, form, test_manifest};

/// The job snapshots of `GET /v1/jobs/{id}/events` on `app`, read until the stream closes.
async fn events(app: &TestApp, id: &str) -> Vec<Value> {
    let response = app.get(&format!("/v1/jobs/{id}/events")).await;
    assert_eq!(response.status(), 200);
    let mut text = String::new();
    let mut body = response.bytes_stream();
    let read = async {
        while let Some(chunk) = body.next().await {
            text.push_str(&String::from_utf8_lossy(&chunk.expect("chunk")));
        }
    };
    tokio::time::timeout(Duration::from_secs(60), read).await.expect("the stream closes");
    text.lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .map(|d| serde_json::from_str(d).expect("job json"))
        .collect()
}

#[tokio::test]
async fn api_nodes_share_jobs_keys_events_cancels_and_the_cluster_view() {
    let a = TestApp::spawn(0).await;
    let Some(b) = a.second_node(1).await else {
        return; // No PostgreSQL here (said on stderr; a failure in CI).
    };
    let c = a.second_node(0).await.expect("third node");

    // An upload to node a with a key; the same request to node b is the same job.
    let manifest = test_manifest(6, 80, json!({}));
    let post = |app: &TestApp| {
        let request = app
            .client
            .post(app.url("/v1/jobs"))
            .header("idempotency-key", "survey-17")
            .multipart(form(&manifest, &[("data", b"scan".to_vec())]));
        async move { request.send().await.expect("request") }
    };
    let first: Value = post(&a).await.json().await.expect("json");
    let replay = post(&b).await;
    assert_eq!(replay.headers()["idempotent-replayed"], "true");
    let replay: Value = replay.json().await.expect("json");
    let id = first["id"].as_str().expect("id").to_owned();
    assert_eq!(replay["id"], first["id"]);

    // Node b's worker runs it; node c, which neither took the upload nor runs it, streams it.
    let seen = events(&c, &id).await;
    let statuses: Vec<&str> = seen.iter().filter_map(|j| j["status"].as_str()).collect();
    assert_eq!(statuses.last(), Some(&"succeeded"), "{statuses:?}");
    assert!(statuses.contains(&"running"), "changes arrive while it runs: {statuses:?}");
    assert!(seen.iter().filter(|j| j["stage"] == "compute").count() >= 2, "{statuses:?}");
    assert_eq!(a.get_json(&format!("/v1/jobs/{id}")).await["status"], "succeeded");

    // Every node sees the cluster: three API nodes, one worker thread.
    let info = a.get_json("/v1/info").await;
    assert_eq!(info["cluster"]["api_nodes_alive"], 3, "{info}");
    assert_eq!(info["cluster"]["workers_alive"], 1, "{info}");
    assert_eq!(info["workers"], 0, "node a itself runs no job");
    assert_eq!(info["jobs"]["succeeded"], 1);
    assert!(info["database"].as_str().expect("database").starts_with("postgres://"), "{info}");
    let metrics = c.get("/metrics").await.text().await.expect("metrics");
    assert!(metrics.contains("\navrecon_cluster_workers 1\n"), "{metrics}");
    assert!(metrics.contains("\navrecon_cluster_api_nodes 3\n"), "{metrics}");

    // A cancel sent to node c stops the job node b's worker runs.
    let job = a.submit(form(&test_manifest(0, 0, json!({"wait_for_cancel": true})), &[])).await;
    let waiting = job["id"].as_str().expect("id").to_owned();
    a.wait_for(&waiting, |s| s == JobStatus::Running).await;
    let cancel = c.client.post(c.url(&format!("/v1/jobs/{waiting}/cancel"))).send().await;
    assert_eq!(cancel.expect("cancel").status(), 202);
    let done = a.wait_final(&waiting).await;
    assert_eq!(done["status"], "cancelled", "{done}");
    for node in [c, b, a] {
        node.stop().await;
    }
}

#[tokio::test]
async fn owners_and_the_queue_limit_hold_across_nodes() {
    use avrecon::http::auth::Tokens;
    let tokens = std::sync::Arc::new(
        Tokens::parse("alice:alice-secret-0123456789\nbob:bob-secret-9876543210\n")
            .expect("tokens"),
    );
    let auth = |tokens: std::sync::Arc<Tokens>| {
        move |config: &mut avrecon::config::Config| {
            config.auth.tokens = Some(tokens);
            config.limits.max_queue = 2;
        }
    };
    let a = TestApp::spawn_config(0, auth(tokens.clone())).await;
    let Some(b) = a.second_node_with(0, auth(tokens)).await else {
        return; // No PostgreSQL here (said on stderr; a failure in CI).
    };
    let post = |app: &TestApp, token: &str| {
        app.client
            .post(app.url("/v1/jobs"))
            .bearer_auth(token)
            .multipart(form(&test_manifest(1, 0, json!({})), &[]))
            .send()
    };
    let job: Value =
        post(&a, "alice-secret-0123456789").await.expect("post").json().await.expect("json");
    let id = job["id"].as_str().expect("id");
    // Alice's job, created on node a, is hers on node b and nobody else's.
    let as_alice =
        b.client.get(b.url(&format!("/v1/jobs/{id}"))).bearer_auth("alice-secret-0123456789");
    assert_eq!(as_alice.send().await.expect("get").status(), 200);
    let as_bob =
        b.client.get(b.url(&format!("/v1/jobs/{id}"))).bearer_auth("bob-secret-9876543210");
    assert_eq!(as_bob.send().await.expect("get").status(), 404);
    // The queue limit counts the database's queue: a second job on node b fills it, a third on
    // node a is refused.
    assert_eq!(post(&b, "bob-secret-9876543210").await.expect("post").status(), 202);
    let full = post(&a, "bob-secret-9876543210").await.expect("post");
    assert_problem(full, 429, "").await;
    b.stop().await;
    a.stop().await;
}

/// A TCP relay to the PostgreSQL server that a test can cut (every connection dropped, the port
/// refusing) and restore on the same port.
struct Relay {
    port: u16,
    target: SocketAddr,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Relay {
    async fn start(target: SocketAddr) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let port = listener.local_addr().expect("addr").port();
        Self { port, target, task: Some(tokio::spawn(relay(listener, target))) }
    }

    fn cut(&mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }

    async fn restore(&mut self) {
        let listener =
            tokio::net::TcpListener::bind(("127.0.0.1", self.port)).await.expect("rebind");
        self.task = Some(tokio::spawn(relay(listener, self.target)));
    }
}

async fn relay(listener: tokio::net::TcpListener, target: SocketAddr) {
    // Aborting this task drops the set, which aborts every connection with it.
    let mut connections = tokio::task::JoinSet::new();
    while let Ok((mut inbound, _)) = listener.accept().await {
        connections.spawn(async move {
            if let Ok(mut outbound) = tokio::net::TcpStream::connect(target).await {
                let _ = tokio::io::copy_bidirectional(&mut inbound, &mut outbound).await;
            }
        });
    }
}

#[tokio::test]
async fn a_lost_database_answers_503_with_retry_after_and_nothing_is_lost() {
    let target: SocketAddr = "127.0.0.1:5432".parse().expect("addr");
    let mut relay = Relay::start(target).await;
    let port = relay.port;
    let app = TestApp::spawn_config(1, |config| {
        if let DatabaseUrl::Postgres(url) = &config.database {
            config.database = DatabaseUrl::Postgres(url.replace(":5432/", &format!(":{port}/")));
        }
    })
    .await;
    if app.database().is_none() {
        return; // No PostgreSQL here (said on stderr; a failure in CI).
    }
    assert!(app.service.store.url().to_string().contains(&format!(":{port}/")));
    let job = app.submit(form(&test_manifest(30, 100, json!({})), &[])).await;
    let id = job["id"].as_str().expect("id").to_owned();
    app.wait_for(&id, |s| s == JobStatus::Running).await;

    relay.cut();
    let listing = app.get("/v1/jobs").await;
    assert!(listing.headers().get("retry-after").is_some(), "{:?}", listing.headers());
    let body = assert_problem(listing, 503, "").await;
    assert_eq!(body["type"].as_str().map(|t| t.ends_with("database-unavailable")), Some(true));
    assert_problem(app.post_job(form(&test_manifest(1, 0, json!({})), &[])).await, 503, "").await;
    assert_eq!(app.get("/readyz").await.status(), 503);
    tokio::time::sleep(Duration::from_secs(1)).await;
    relay.restore().await;

    // The API answers again, and the job that was running when the database went away ends.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while app.get("/v1/jobs").await.status() != 200 {
        assert!(tokio::time::Instant::now() < deadline, "the API never recovered");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let done = app.wait_final(&id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let after = app.submit(form(&test_manifest(1, 0, json!({})), &[])).await;
    let after = after["id"].as_str().expect("id").to_owned();
    assert_eq!(app.wait_final(&after).await["status"], "succeeded");
    app.stop().await;
}
