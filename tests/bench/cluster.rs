//! Scale-out bench (issue 24 point 5), a bench binary: `cargo bench --bench cluster`.
//!
//! For each backend and 1, 2 and 4 workers: the release binary as the service — on SQLite one
//! `avrecon serve --workers N` (its workers are threads: one process per file), on PostgreSQL one
//! API node (`serve --workers 0`) and N `avrecon worker --workers 1` processes on a database
//! created for the run — then `CLUSTER_JOBS` jobs (default 48: the sonar prism from two views and
//! the UR2 room from 48 microphones, `CLUSTER_ROOM` to change it, in turn) uploaded by 8
//! clients at once; jobs per minute from the first upload to
//! the last job's end. Then, with the workers kept busy by another such batch, 50 clients poll
//! `GET /v1/jobs/{id}` for `CLUSTER_POLL_SECONDS` (default 10): requests and latency p50/p99.
//!
//! Everything (server processes, 50 clients, this driver) shares the machine, so on 2 cores
//! more than 2 workers cannot add throughput; the table says what it measured.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;
use sqlx::Connection;

#[path = "../common/captures.rs"]
mod captures;
use captures::Capture;

const BIN: &str = env!("CARGO_BIN_EXE_avrecon");
const POLLERS: usize = 50;
const UPLOADERS: usize = 8;
const ADMIN_URL: &str = "postgres://postgres@127.0.0.1:5432/postgres";

fn env_number(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn form(capture: &Capture) -> reqwest::multipart::Form {
    let mut form = reqwest::multipart::Form::new()
        .part("manifest", reqwest::multipart::Part::text(capture.0.clone()));
    for (name, bytes) in &capture.1 {
        form = form.part(*name, reqwest::multipart::Part::bytes(bytes.clone()).file_name("f"));
    }
    form
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port()
}

struct Processes(Vec<Child>);

impl Drop for Processes {
    fn drop(&mut self) {
        for child in &mut self.0 {
            // SIGTERM would wait the grace period; the bench is done with them.
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn spawn(args: &[&str]) -> Child {
    Command::new(BIN)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn avrecon")
}

/// Start the service for `workers` workers on `backend`; its base URL and processes.
fn start(backend: &str, workers: usize, url: &str, dir: &Path) -> (String, Processes) {
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let data = dir.display().to_string();
    let n = workers.to_string();
    let mut children = Vec::new();
    if backend == "sqlite" {
        children.push(spawn(&[
            "serve",
            "--addr",
            &addr,
            "--data-dir",
            &data,
            "--workers",
            &n,
            "--max-queue",
            "1000",
        ]));
    } else {
        children.push(spawn(&[
            "serve",
            "--addr",
            &addr,
            "--data-dir",
            &data,
            "--workers",
            "0",
            "--database-url",
            url,
            "--max-queue",
            "1000",
        ]));
        for _ in 0..workers {
            children.push(spawn(&["worker", "--database-url", url, "--workers", "1"]));
        }
    }
    (format!("http://{addr}"), Processes(children))
}

async fn ready(client: &reqwest::Client, base: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        if client.get(format!("{base}/readyz")).send().await.is_ok_and(|r| r.status() == 200) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{base} never became ready");
}

/// Upload `n` jobs, `UPLOADERS` at a time (so the queue fills faster than the workers drain
/// it); their ids in upload order.
async fn submit_batch(
    client: &reqwest::Client,
    base: &str,
    captures: &[Capture],
    n: usize,
) -> Vec<String> {
    use futures_util::StreamExt;
    futures_util::stream::iter(0..n)
        .map(|i| {
            let request = client
                .post(format!("{base}/v1/jobs"))
                .multipart(form(&captures[i % captures.len()]));
            async move {
                let job: Value = request.send().await.expect("upload").json().await.expect("json");
                job["id"].as_str().expect("accepted").to_owned()
            }
        })
        .buffered(UPLOADERS)
        .collect()
        .await
}

async fn wait_all(client: &reqwest::Client, base: &str, ids: &[String]) -> usize {
    let mut succeeded = 0;
    for id in ids {
        loop {
            let job: Value = client
                .get(format!("{base}/v1/jobs/{id}"))
                .send()
                .await
                .expect("get")
                .json()
                .await
                .expect("json");
            match job["status"].as_str() {
                Some("succeeded") => {
                    succeeded += 1;
                    break;
                }
                Some("failed" | "cancelled") => break,
                _ => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        }
    }
    succeeded
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted.get(((sorted.len().max(1) - 1) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN)
}

/// 50 pollers on one job's status for `seconds`: (requests, p50 ms, p99 ms, errors).
async fn poll(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    seconds: u64,
) -> (usize, f64, f64, usize) {
    let stop = Arc::new(AtomicBool::new(false));
    let tasks: Vec<_> = (0..POLLERS)
        .map(|_| {
            let (client, url, stop) =
                (client.clone(), format!("{base}/v1/jobs/{id}"), stop.clone());
            tokio::spawn(async move {
                let (mut ms, mut errors) = (Vec::new(), 0);
                while !stop.load(Ordering::Relaxed) {
                    let t = Instant::now();
                    match client.get(&url).send().await {
                        Ok(r) if r.status() == 200 => {
                            let _ = r.bytes().await;
                            ms.push(t.elapsed().as_secs_f64() * 1e3);
                        }
                        _ => errors += 1,
                    }
                }
                (ms, errors)
            })
        })
        .collect();
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    stop.store(true, Ordering::Relaxed);
    let (mut all, mut errors) = (Vec::new(), 0);
    for task in tasks {
        let (ms, e) = task.await.expect("poller");
        all.extend(ms);
        errors += e;
    }
    all.sort_by(f64::total_cmp);
    (all.len(), percentile(&all, 0.5), percentile(&all, 0.99), errors)
}

fn main() {
    let jobs = env_number("CLUSTER_JOBS", 48) as usize;
    let seconds = env_number("CLUSTER_POLL_SECONDS", 10);
    let runtime =
        tokio::runtime::Builder::new_multi_thread().enable_all().build().expect("runtime");
    let room = std::env::var("CLUSTER_ROOM").unwrap_or_else(|_| "room-audio-ur2".into());
    let captures = captures::sonar_and_room(&room);
    println!(
        "| backend | workers | jobs | succeeded | jobs/min | status polls | p50 ms | p99 ms | poll errors |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    runtime.block_on(async {
        let client = reqwest::Client::new();
        for backend in ["sqlite", "postgres"] {
            for workers in [1usize, 2, 4] {
                let dir = tempfile::tempdir().expect("dir");
                let name = format!("avrecon_bench_{}", uuid::Uuid::now_v7().simple());
                let url = format!("postgres://postgres@127.0.0.1:5432/{name}");
                if backend == "postgres" {
                    let mut admin = sqlx::PgConnection::connect(ADMIN_URL).await.expect("PostgreSQL at 127.0.0.1:5432");
                    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).execute(&mut admin).await.expect("create");
                }
                let (base, processes) = start(backend, workers, &url, dir.path());
                ready(&client, &base).await;
                // Let every worker process connect before the clock starts.
                tokio::time::sleep(Duration::from_secs(1)).await;
                let started = Instant::now();
                let ids = submit_batch(&client, &base, &captures, jobs).await;
                let succeeded = wait_all(&client, &base, &ids).await;
                let per_minute = jobs as f64 / started.elapsed().as_secs_f64() * 60.0;
                // Keep the workers busy while the pollers run.
                let busy = submit_batch(&client, &base, &captures, jobs).await;
                let (requests, p50, p99, errors) = poll(&client, &base, &busy[0], seconds).await;
                println!(
                    "| {backend} | {workers} | {jobs} | {succeeded} | {per_minute:.1} | {requests} | {p50:.1} | {p99:.1} | {errors} |"
                );
                drop(processes);
                if backend == "postgres" {
                    let mut admin = sqlx::PgConnection::connect(ADMIN_URL).await.expect("admin");
                    let drop = format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)");
                    let _ = sqlx::query(sqlx::AssertSqlSafe(drop)).execute(&mut admin).await;
                }
            }
        }
    });
}
