//! Restart recovery with a real child process: the child is this test binary re-run as a
//! server (`child_server`), killed with SIGKILL while a job runs; a new child on the same data
//! folder finishes the job with `attempts` 2 and its inputs intact.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use serde_json::{Value, json};

use super::support::{form, test_manifest, test_registry};

const CHILD_DIR: &str = "AVRECON_TEST_CHILD_DIR";

/// Not a test: the server a parent test starts as a child process. Without the variable it
/// returns at once; it is `#[ignore]`d so normal runs skip it.
#[test]
#[ignore = "harness entry point for child_process_killed_mid_job_recovers"]
fn child_server() {
    let Ok(dir) = std::env::var(CHILD_DIR) else { return };
    let runtime = tokio::runtime::Runtime::new().expect("runtime");
    runtime.block_on(async {
        let mut config = avrecon::config::Config::for_tests(&dir, 1);
        config.limits.lease_seconds = 2;
        let app = avrecon::app::build(config, test_registry()).await.expect("child app");
        println!("\nPORT={}", app.port());
        app.run_until_stopped(std::future::pending()).await.expect("child serves");
    });
}

struct ChildServer {
    child: Child,
    base: String,
}

impl ChildServer {
    fn start(dir: &std::path::Path) -> Self {
        let mut child = Command::new(std::env::current_exe().expect("test binary"))
            .args([
                "restart::child_server",
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_DIR, dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn child");
        let stdout = child.stdout.take().expect("stdout");
        let mut lines = BufReader::new(stdout).lines();
        let port = loop {
            let line = lines.next().expect("child printed its port").expect("line");
            // libtest prints `test restart::child_server ... ` on the same line first.
            if let Some((_, p)) = line.split_once("PORT=") {
                break p.trim().to_owned();
            }
        };
        // Keep draining the child's stdout so it never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        Self { child, base: format!("http://127.0.0.1:{port}") }
    }

    fn kill(mut self) {
        self.child.kill().expect("SIGKILL");
        let _ = self.child.wait();
    }
}

impl Drop for ChildServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn job(client: &reqwest::Client, base: &str, id: &str) -> Value {
    client
        .get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .expect("get")
        .json()
        .await
        .expect("json")
}

/// Follow the job's SSE stream until `done` holds for a snapshot (no sleeping).
async fn follow(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    done: impl Fn(&Value) -> bool,
) -> Value {
    use futures_util::StreamExt;
    let response = client.get(format!("{base}/v1/jobs/{id}/events")).send().await.expect("events");
    let mut stream = response.bytes_stream();
    let mut buffer = String::new();
    let deadline = std::time::Duration::from_secs(60);
    tokio::time::timeout(deadline, async {
        while let Some(chunk) = stream.next().await {
            buffer.push_str(&String::from_utf8_lossy(&chunk.expect("chunk")));
            while let Some(end) = buffer.find("\n\n") {
                let event: String = buffer.drain(..end + 2).collect();
                if let Some(data) = event.lines().find_map(|l| l.strip_prefix("data: ")) {
                    let job: Value = serde_json::from_str(data).expect("job");
                    if done(&job) {
                        return job;
                    }
                }
            }
        }
        panic!("event stream of {id} ended before the awaited state");
    })
    .await
    .expect("awaited state within 60 s")
}

#[tokio::test]
async fn child_process_killed_mid_job_recovers() {
    let dir = tempfile::tempdir().expect("dir");
    let client = reqwest::Client::new();
    let first = ChildServer::start(dir.path());
    let data = vec![7u8; 100_000];
    let manifest = test_manifest(30, 100, json!({"name": "survivor"}));
    let created: Value = client
        .post(format!("{}/v1/jobs", first.base))
        .multipart(form(&manifest, &[("data", data.clone())]))
        .send()
        .await
        .expect("create")
        .json()
        .await
        .expect("json");
    let id = created["id"].as_str().expect("id").to_owned();
    let running = follow(&client, &first.base, &id, |j| {
        j["stage"] == "compute" && j["progress"].as_f64().unwrap_or(0.0) > 0.2
    })
    .await;
    assert_eq!(running["status"], "running");
    assert_eq!(running["attempts"], 1);
    first.kill();

    let second = ChildServer::start(dir.path());
    let done =
        follow(&client, &second.base, &id, |j| j["status"] != "queued" && j["status"] != "running")
            .await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2, "the restart counted a second attempt");
    let result: Value = client
        .get(format!("{}/v1/jobs/{id}/result", second.base))
        .send()
        .await
        .expect("result")
        .json()
        .await
        .expect("json");
    let digest = avrecon::storage::hex(&<sha2::Sha256 as sha2::Digest>::digest(&data));
    assert_eq!(result["inputs"][0], format!("data[0] {digest}"), "inputs intact after the crash");
    let again = job(&client, &second.base, &id).await;
    assert_eq!(again["name"], "survivor");
    drop(second);
}
