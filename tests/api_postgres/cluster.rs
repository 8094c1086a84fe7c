//! The cluster, as a lab would run it: 2 API nodes (`avrecon serve --workers 0`) and 3 worker
//! processes (`avrecon worker`) of the real binary on one PostgreSQL database. 40 jobs (sonar
//! and room-audio captures) are uploaded to the two nodes in turn; while they run, a worker is
//! SIGKILLed twice while it holds a job (a kill that came just after its job ended is repeated
//! until one lands) and one API node once, and each is started again. Every job must end `succeeded` exactly once (one `succeeded` transition, no
//! other final state), every artifact's bytes must match the SHA-256 the listing gives, and the
//! event stream of each job, read from the node that did not take its upload, must reach the
//! final state (re-opened when that node was the one killed).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use futures_util::StreamExt;
use serde_json::Value;
use sha2::Digest;
use sqlx::Connection;

#[path = "../common/captures.rs"]
mod captures;

use super::database::{TestDatabase, postgres_available};
use super::support::form;

const BIN: &str = env!("CARGO_BIN_EXE_avrecon");
const JOBS: usize = 40;
/// Short leases, so a killed worker's job is taken back within seconds.
const LEASE_SECONDS: &str = "2";

/// A free port on loopback (bound, then released for the child to take).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

struct Process {
    args: Vec<String>,
    log: std::path::PathBuf,
    child: Child,
}

impl Process {
    fn start(args: Vec<String>, log: &Path) -> Self {
        let child = spawn(&args, log);
        Self { args, log: log.to_owned(), child }
    }

    /// SIGKILL, then start the same command again.
    fn kill_and_restart(&mut self) {
        self.child.kill().expect("SIGKILL");
        let _ = self.child.wait();
        self.child = spawn(&self.args, &self.log);
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spawn(args: &[String], log: &Path) -> Child {
    let log = std::fs::OpenOptions::new().create(true).append(true).open(log).expect("log file");
    Command::new(BIN)
        .args(args)
        .env("NO_COLOR", "1")
        .env("RUST_LOG", "info,sqlx=warn")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn avrecon")
}

fn api_args(url: &str, port: u16, dir: &Path) -> Vec<String> {
    [
        "serve",
        "--workers",
        "0",
        "--addr",
        &format!("127.0.0.1:{port}"),
        "--data-dir",
        &dir.display().to_string(),
        "--database-url",
        url,
        "--lease-seconds",
        LEASE_SECONDS,
        "--max-attempts",
        "5",
        "--max-queue",
        "200",
    ]
    .map(str::to_owned)
    .to_vec()
}

fn worker_args(url: &str) -> Vec<String> {
    ["worker", "--database-url", url, "--workers", "1", "--lease-seconds", LEASE_SECONDS]
        .map(str::to_owned)
        .to_vec()
}

/// Wait until `GET base/readyz` answers 200.
async fn ready(client: &reqwest::Client, base: &str) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    loop {
        if client.get(format!("{base}/readyz")).send().await.is_ok_and(|r| r.status() == 200) {
            return;
        }
        assert!(tokio::time::Instant::now() < deadline, "{base} never became ready");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Follow job `id`'s events on `base` to the final state, re-opening the stream when the node
/// goes away (it is restarted); returns the last status seen.
async fn follow(client: reqwest::Client, base: String, id: String) -> String {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(600);
    let mut last = String::new();
    while tokio::time::Instant::now() < deadline {
        let Ok(response) = client.get(format!("{base}/v1/jobs/{id}/events")).send().await else {
            tokio::time::sleep(Duration::from_millis(200)).await;
            continue;
        };
        let mut body = response.bytes_stream();
        let mut buffer = String::new();
        while let Some(Ok(chunk)) = body.next().await {
            buffer.push_str(&String::from_utf8_lossy(&chunk));
            while let Some(end) = buffer.find('\n') {
                let line: String = buffer.drain(..=end).collect();
                if let Some(data) = line.trim_end().strip_prefix("data: ") {
                    let job: Value = serde_json::from_str(data).expect("job json");
                    last = job["status"].as_str().unwrap_or_default().to_owned();
                }
            }
        }
        if ["succeeded", "failed", "cancelled"].contains(&last.as_str()) {
            return last;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    last
}

/// A worker process among `live` (pids) holding a running job's lease now, if any: its pid,
/// the job, the lease. (A job a killed worker still holds, until its lease expires, names a
/// pid that is gone.)
async fn a_busy_worker(db: &mut sqlx::PgConnection, live: &[i64]) -> Option<(i64, String, String)> {
    let held: Vec<(i64, String, String)> = sqlx::query_as(
        "SELECT n.pid, j.id, j.lease_owner FROM jobs j JOIN nodes n ON j.lease_owner LIKE n.id || '/%' \
         WHERE j.status = 'running' AND n.role = 'worker'",
    )
    .fetch_all(db)
    .await
    .expect("query");
    held.into_iter().find(|(pid, _, _)| live.contains(pid))
}

/// Whether `job` is still running under `lease` (its worker died holding it).
async fn still_held(db: &mut sqlx::PgConnection, job: &str, lease: &str) -> bool {
    let held: Option<i64> = sqlx::query_scalar(
        "SELECT CAST(1 AS BIGINT) FROM jobs WHERE id = $1 AND lease_owner = $2 AND status = 'running'",
    )
    .bind(job)
    .bind(lease)
    .fetch_optional(db)
    .await
    .expect("query");
    held.is_some()
}

async fn succeeded_count(db: &mut sqlx::PgConnection) -> i64 {
    sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'succeeded'")
        .fetch_one(db)
        .await
        .expect("query")
}

/// Wait until `done` of the jobs succeeded, then until a worker of `live` holds a job; that
/// worker.
async fn busy_worker_after(
    db: &mut sqlx::PgConnection,
    done: i64,
    live: &[i64],
) -> (i64, String, String) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(300);
    loop {
        if succeeded_count(db).await >= done
            && let Some(busy) = a_busy_worker(db, live).await
        {
            return busy;
        }
        assert!(tokio::time::Instant::now() < deadline, "no busy worker after {done} jobs");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_api_nodes_and_three_workers_survive_sigkill() {
    if !postgres_available().await {
        return; // Said on stderr; a failure in CI.
    }
    let database = TestDatabase::create().await;
    let url = database.raw_url();
    let dir = tempfile::tempdir().expect("dir");
    let client = reqwest::Client::new();
    // The first node migrates the database; the others start once it is ready.
    let ports = [free_port(), free_port()];
    let bases: Vec<String> = ports.iter().map(|p| format!("http://127.0.0.1:{p}")).collect();
    let mut api = Vec::new();
    for (k, port) in ports.iter().enumerate() {
        let data = dir.path().join(format!("api{k}"));
        api.push(Process::start(
            api_args(&url, *port, &data),
            &dir.path().join(format!("api{k}.log")),
        ));
        ready(&client, &bases[k]).await;
    }
    let mut workers: Vec<Process> = (0..3)
        .map(|k| Process::start(worker_args(&url), &dir.path().join(format!("worker{k}.log"))))
        .collect();

    let captures = tokio::task::spawn_blocking(|| captures::sonar_and_room("room-audio-s1"))
        .await
        .expect("captures");
    let mut jobs: Vec<(String, usize)> = Vec::new();
    let mut streams = Vec::new();
    for i in 0..JOBS {
        let node = i % 2;
        let (manifest, parts) = &captures[i % captures.len()];
        let response = client
            .post(format!("{}/v1/jobs", bases[node]))
            .multipart(form(manifest, parts))
            .send()
            .await
            .expect("upload");
        let status = response.status();
        let job: Value = response.json().await.expect("json");
        assert_eq!(status, 202, "{job}");
        let id = job["id"].as_str().expect("id").to_owned();
        // Its events, from the other node.
        streams.push(tokio::spawn(follow(client.clone(), bases[1 - node].clone(), id.clone())));
        jobs.push((id, node));
    }

    let mut db = sqlx::PgConnection::connect(&url).await.expect("test connection");
    let mut killed = Vec::new();
    // Jobs killed mid-run: they must have run again.
    let mut interrupted = Vec::new();
    for (after, target) in [(4, "worker"), (14, "worker"), (24, "api")] {
        if target == "worker" {
            // SIGKILL a worker while it holds a job; a job can end between the look and the
            // kill, so look again (with a fresh process) until a kill lands on a running job.
            for _ in 0..20 {
                let live: Vec<i64> = workers.iter().map(|w| i64::from(w.child.id())).collect();
                let (pid, job, lease) = busy_worker_after(&mut db, after, &live).await;
                let worker = workers.iter_mut().find(|w| i64::from(w.child.id()) == pid);
                let worker = worker.expect("the busy worker is one of ours");
                worker.kill_and_restart();
                killed.push(format!("worker pid {pid} after {after} jobs"));
                if still_held(&mut db, &job, &lease).await {
                    interrupted.push(job);
                    break;
                }
            }
        } else {
            let live: Vec<i64> = workers.iter().map(|w| i64::from(w.child.id())).collect();
            busy_worker_after(&mut db, after, &live).await;
            api[1].kill_and_restart();
            ready(&client, &bases[1]).await;
            killed.push(format!("api node 1 after {after} jobs"));
        }
    }
    assert_eq!(interrupted.len(), 2, "two kills landed on running jobs: {killed:?}");

    // Every job ends, succeeded, once.
    let mut last_seen = Vec::new();
    for stream in streams {
        last_seen.push(stream.await.expect("follower"));
    }
    for ((id, node), last) in jobs.iter().zip(&last_seen) {
        assert_eq!(
            last, "succeeded",
            "job {id} (uploaded to node {node}) as streamed by the other node; kills: {killed:?}"
        );
    }
    let finals: Vec<(String, String, i64)> = sqlx::query_as(
        "SELECT job_id, status, COUNT(*) FROM job_transitions \
         WHERE status IN ('succeeded', 'failed', 'cancelled') GROUP BY job_id, status",
    )
    .fetch_all(&mut db)
    .await
    .expect("query");
    let by_job: BTreeMap<&str, Vec<(&str, i64)>> =
        finals.iter().fold(BTreeMap::new(), |mut m, (id, status, n)| {
            m.entry(id.as_str()).or_default().push((status.as_str(), *n));
            m
        });
    assert_eq!(by_job.len(), JOBS, "{by_job:?}");
    for (id, ends) in &by_job {
        assert_eq!(ends, &[("succeeded", 1)], "job {id} ended {ends:?}");
    }
    for job in &interrupted {
        let attempts: i64 = sqlx::query_scalar("SELECT attempts FROM jobs WHERE id = $1")
            .bind(job)
            .fetch_one(&mut db)
            .await
            .expect("query");
        assert!(attempts >= 2, "job {job}, killed mid-run, ran again ({attempts} attempts)");
    }
    let retried: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE attempts > 1")
        .fetch_one(&mut db)
        .await
        .expect("query");
    eprintln!("cluster: killed {killed:?}; {retried} jobs ran more than once, each ended once");

    // Every artifact's bytes match its SHA-256, read from either node.
    for (k, (id, _)) in jobs.iter().enumerate() {
        let base = &bases[k % 2];
        let list: Vec<Value> = client
            .get(format!("{base}/v1/jobs/{id}/artifacts"))
            .send()
            .await
            .expect("list")
            .json()
            .await
            .expect("json");
        assert!(list.iter().any(|a| a["name"] == "result.json"), "{list:?}");
        for artifact in &list {
            let name = artifact["name"].as_str().expect("name");
            let bytes = client
                .get(format!("{base}/v1/jobs/{id}/artifacts/{name}"))
                .send()
                .await
                .expect("download")
                .bytes()
                .await
                .expect("bytes");
            assert_eq!(
                avrecon::storage::hex(&sha2::Sha256::digest(&bytes)),
                artifact["sha256"].as_str().expect("sha256"),
                "artifact {name} of job {id}"
            );
        }
    }
    let info: Value = client
        .get(format!("{}/v1/info", bases[0]))
        .send()
        .await
        .expect("info")
        .json()
        .await
        .expect("json");
    assert_eq!(info["jobs"]["succeeded"], JOBS as i64, "{info}");
    drop(db);
    drop(workers);
    drop(api);
    drop(database);
}
