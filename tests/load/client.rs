//! Load test (issue 8 point 6), a bench binary: `cargo bench --bench load`.
//!
//! Phase 1: the service with 2 workers kept busy by real room reconstructions (UR2, 48 channels)
//! while 50 concurrent clients poll a job's status and list jobs, for `LOAD_SECONDS` (default
//! 60). Reports requests, errors and latency percentiles.
//!
//! Phase 2: 100 sonar jobs submitted in one burst against a queue limit of 64. Submissions
//! answered 429 must carry `Retry-After`; the client waits that long and submits again, as a
//! well-behaved lab client would. Every accepted job must finish; none may be lost.
//!
//! The server runs in this process on its own runtime (2 worker threads for HTTP), the clients on
//! another, both on the same 2-core machine, so the numbers include the clients' own cost.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use avrecon::config::Config;
use serde_json::Value;

const CLIENTS: usize = 50;
const BURST: usize = 100;

type Files = Vec<(String, Vec<u8>)>;

fn form(files: &Files, part: &str) -> reqwest::multipart::Form {
    let mut form = reqwest::multipart::Form::new();
    for (name, bytes) in files {
        if name == "manifest.json" {
            form = form.part("manifest", reqwest::multipart::Part::bytes(bytes.clone()));
        } else if name.starts_with("frame_") || name == "rir.wav" {
            form = form.part(part.to_owned(), reqwest::multipart::Part::bytes(bytes.clone()));
        }
    }
    form
}

fn capture(kind: &str, scene: &str) -> Files {
    let text = std::fs::read_to_string(format!("{}/{scene}", env!("CARGO_MANIFEST_DIR")))
        .expect("example scene");
    let mut files = if kind == "room" {
        let scene = serde_json::from_str(&text).expect("room scene");
        avrecon::synth::room_files(&scene).expect("room synth")
    } else {
        let scene = avrecon::synth::sonar::SonarScene::from_json(&text).expect("scene");
        let capture = avrecon::synth::sonar::render(&scene).expect("sonar synth");
        avrecon::synth::sonar::files(&capture).expect("sonar files")
    };
    files.sort_by(|a, b| a.0.cmp(&b.0));
    files
}

fn percentile(sorted_ms: &[f64], p: f64) -> f64 {
    if sorted_ms.is_empty() {
        return f64::NAN;
    }
    let at = ((sorted_ms.len() - 1) as f64 * p).round() as usize;
    sorted_ms[at]
}

async fn submit(
    client: &reqwest::Client,
    base: &str,
    files: &Files,
    part: &str,
) -> (u16, Value, Option<u64>) {
    let response = client
        .post(format!("{base}/v1/jobs"))
        .multipart(form(files, part))
        .send()
        .await
        .expect("submit");
    let status = response.status().as_u16();
    let retry = response
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok());
    (status, response.json().await.unwrap_or(Value::Null), retry)
}

async fn status_of(client: &reqwest::Client, base: &str, id: &str) -> String {
    let job: Value = client
        .get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .expect("get")
        .json()
        .await
        .expect("json");
    job["status"].as_str().unwrap_or("?").to_owned()
}

fn main() {
    let seconds: u64 =
        std::env::var("LOAD_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let dir = tempfile::tempdir().expect("temp dir");
    let mut config = Config::for_tests(dir.path(), 2);
    // The burst is about the queue limit (64): let all 100 uploads be received at once. (The
    // upload-slot limit answers before reading the body, which a client still sending sees as a
    // closed connection; it has its own test in tests/api/security.rs.)
    config.limits.max_concurrent_uploads = BURST + 8;
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("server runtime");
    let app =
        server_rt.block_on(avrecon::app::build(config, avrecon::kinds::shipped())).expect("app");
    let base = format!("http://127.0.0.1:{}", app.port());
    let (stop_server, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = server_rt.spawn(async move {
        let _ = app
            .run_until_stopped(async {
                let _ = stopped.await;
            })
            .await;
    });
    let room = capture("room", "examples/room-audio-ur2/scene.json");
    let sonar = capture("sonar", "examples/sonar-prism-3views/scene.json");
    let client_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("client runtime");
    client_rt.block_on(async move {
        let client = reqwest::Client::builder().pool_max_idle_per_host(64).build().expect("client");
        println!("# load test on {} cores, {seconds} s, {CLIENTS} clients", std::thread::available_parallelism().map_or(0, |n| n.get()));

        // Phase 1: 2 reconstructions always running, 50 clients polling.
        let stop = Arc::new(AtomicBool::new(false));
        let finished = Arc::new(AtomicU64::new(0));
        let (_, first, _) = submit(&client, &base, &room, "rir").await;
        let probe = first["id"].as_str().expect("job id").to_owned();
        let feeder = {
            let (client, base, room, stop, finished) =
                (client.clone(), base.clone(), room.clone(), stop.clone(), finished.clone());
            tokio::spawn(async move {
                let mut live: Vec<String> = Vec::new();
                while !stop.load(Ordering::SeqCst) {
                    let mut still = Vec::new();
                    for id in live {
                        match status_of(&client, &base, &id).await.as_str() {
                            "queued" | "running" => still.push(id),
                            "succeeded" => {
                                finished.fetch_add(1, Ordering::SeqCst);
                            }
                            other => panic!("job {id} ended {other}"),
                        }
                    }
                    live = still;
                    // Keep the two workers busy and one job waiting.
                    while live.len() < 3 {
                        let (status, job, _) = submit(&client, &base, &room, "rir").await;
                        assert_eq!(status, 202, "{job}");
                        live.push(job["id"].as_str().expect("id").to_owned());
                    }
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            })
        };
        let started = Instant::now();
        let deadline = started + Duration::from_secs(seconds);
        let mut clients = Vec::new();
        for c in 0..CLIENTS {
            let (client, base, probe) = (client.clone(), base.clone(), probe.clone());
            clients.push(tokio::spawn(async move {
                let mut latencies = Vec::new();
                let mut errors = 0u64;
                let mut n = c;
                while Instant::now() < deadline {
                    let url = if n % 2 == 0 {
                        format!("{base}/v1/jobs/{probe}")
                    } else {
                        format!("{base}/v1/jobs?limit=20")
                    };
                    n += 1;
                    let t = Instant::now();
                    match client.get(&url).send().await {
                        Ok(r) if r.status() == 200 => match r.bytes().await {
                            Ok(_) => latencies.push(t.elapsed().as_secs_f64() * 1e3),
                            Err(_) => errors += 1,
                        },
                        _ => errors += 1,
                    }
                }
                (latencies, errors)
            }));
        }
        let mut all = Vec::new();
        let mut errors = 0;
        for c in clients {
            let (l, e) = c.await.expect("client task");
            all.extend(l);
            errors += e;
        }
        let elapsed = started.elapsed().as_secs_f64();
        stop.store(true, Ordering::SeqCst);
        feeder.await.expect("feeder");
        all.sort_by(f64::total_cmp);
        println!(
            "phase 1: {} requests in {elapsed:.1} s ({:.0}/s), {errors} errors; latency ms p50 {:.2}, p90 {:.2}, p99 {:.2}, max {:.2}; {} room reconstructions finished meanwhile",
            all.len(),
            all.len() as f64 / elapsed,
            percentile(&all, 0.5),
            percentile(&all, 0.9),
            percentile(&all, 0.99),
            all.last().copied().unwrap_or(f64::NAN),
            finished.load(Ordering::SeqCst),
        );

        // Let the queue drain before the burst.
        loop {
            let info: Value = client.get(format!("{base}/v1/info")).send().await.expect("info").json().await.expect("json");
            if info["queue_depth"] == 0 && info["busy_workers"] == 0 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }

        // Phase 2: 100 submissions at once.
        let burst_start = Instant::now();
        let submissions = (0..BURST).map(|_| {
            let (client, base, sonar) = (client.clone(), base.clone(), sonar.clone());
            tokio::spawn(async move {
                let mut refused = 0u32;
                let mut slots = 0u32;
                loop {
                    let (status, job, retry) = submit(&client, &base, &sonar, "frame").await;
                    match status {
                        202 => {
                            return (job["id"].as_str().expect("id").to_owned(), refused, slots);
                        }
                        429 => {
                            let wait = retry.expect("429 carries Retry-After");
                            match job["type"].as_str() {
                                Some("/problems/queue-full") => refused += 1,
                                Some("/problems/too-many-uploads") => slots += 1,
                                _ => panic!("unexpected 429: {job}"),
                            }
                            tokio::time::sleep(Duration::from_secs(wait)).await;
                        }
                        other => panic!("burst submission answered {other}: {job}"),
                    }
                }
            })
        });
        let mut ids = Vec::new();
        let (mut first_refusals, mut refusals, mut slot_refusals) = (0, 0, 0);
        for s in futures_util::future::join_all(submissions).await {
            let (id, refused, slots) = s.expect("submission task");
            first_refusals += usize::from(refused + slots > 0);
            refusals += refused;
            slot_refusals += slots;
            ids.push(id);
        }
        let mut unique = ids.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), BURST, "every submission made its own job");
        let mut succeeded = 0;
        for id in &ids {
            loop {
                match status_of(&client, &base, id).await.as_str() {
                    "queued" | "running" => tokio::time::sleep(Duration::from_millis(50)).await,
                    "succeeded" => {
                        succeeded += 1;
                        break;
                    }
                    other => panic!("burst job {id} ended {other}"),
                }
            }
        }
        println!(
            "phase 2: {BURST} jobs in a burst: {first_refusals} first answered 429 with Retry-After ({refusals} queue-full, {slot_refusals} too-many-uploads), all accepted on retry; {succeeded} of {BURST} succeeded, none lost, in {:.1} s",
            burst_start.elapsed().as_secs_f64()
        );
    });
    let _ = stop_server.send(());
    let _ = server_rt.block_on(server);
}
