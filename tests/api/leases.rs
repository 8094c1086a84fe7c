//! Leases fence attempts: once a job's lease has passed to another claim (its worker was taken
//! for dead), nothing the old attempt writes lands — not an artifact, not progress, not its
//! outcome — and the new attempt's work stands. Checked on the store directly and through a
//! worker whose job is taken over while it runs.

use std::time::Duration;

use avrecon::domain::{JobId, JobStatus, now_ms};
use avrecon::problem::Problem;
use avrecon::storage::{NewArtifact, sha256_hex};
use serde_json::json;

use super::support::{TestApp, form, test_manifest};

fn artifact(bytes: &[u8]) -> NewArtifact {
    NewArtifact {
        name: "partial.bin".into(),
        media_type: "application/octet-stream".into(),
        stage: "compute".into(),
        data: bytes.to_vec(),
    }
}

/// The final states job `id` was recorded entering, in order.
async fn final_transitions(app: &TestApp, id: &JobId) -> Vec<String> {
    let transitions = app.service.store.job_transitions(id).await.expect("db");
    transitions
        .into_iter()
        .map(|(_, status, _)| status)
        .filter(|s| JobStatus::parse(s).is_some_and(JobStatus::is_final))
        .collect()
}

#[tokio::test]
async fn a_superseded_attempt_writes_nothing_over_the_new_one() {
    let app = TestApp::spawn(0).await;
    let store = &app.service.store;
    let job = app.submit(form(&test_manifest(1, 0, json!({})), &[])).await;
    let id = JobId::parse(job["id"].as_str().expect("id")).expect("job id");

    // The first claim's lease has already run out; the reaper re-queues, a second claim takes it.
    let first = store.claim_next("node-a/0/claim-1", now_ms() - 1).await.expect("db").expect("job");
    assert_eq!(first.id, id);
    assert!(store.put_artifact(&id, "node-a/0/claim-1", &artifact(b"old")).await.expect("db"));
    let recovered = store.recover_running(Some(now_ms()), 3).await.expect("db");
    assert_eq!(recovered.len(), 1);
    assert_eq!(recovered[0].status, JobStatus::Queued);
    let second =
        store.claim_next("node-b/0/claim-2", now_ms() + 60_000).await.expect("db").expect("job");
    assert_eq!((second.id.clone(), second.attempts), (id.clone(), 2));
    store.clear_artifacts(&id).await.expect("db");
    assert!(store.put_artifact(&id, "node-b/0/claim-2", &artifact(b"new")).await.expect("db"));

    // Everything the first attempt still tries is refused.
    let old = "node-a/0/claim-1";
    assert!(!store.put_artifact(&id, old, &artifact(b"late")).await.expect("db"));
    assert!(store.set_progress(&id, old, "export", 0.9, "{}").await.expect("db").is_none());
    assert!(store.renew_lease(&id, old, now_ms() + 60_000).await.expect("db").is_none());
    let late_failure = Problem::new(500, "late", "late", "a late failure");
    let finished =
        store.finish_job(&id, old, JobStatus::Failed, Some(&late_failure), "{}").await.expect("db");
    assert!(finished.is_none(), "the old attempt's outcome must be dropped");

    let done = store
        .finish_job(&id, "node-b/0/claim-2", JobStatus::Succeeded, None, "{}")
        .await
        .expect("db")
        .expect("the new attempt finishes");
    assert_eq!(done.status, JobStatus::Succeeded);
    let meta = store.artifact_meta(&id, "partial.bin").await.expect("db").expect("artifact");
    assert_eq!(meta.sha256, sha256_hex(b"new"));
    assert_eq!(final_transitions(&app, &id).await, ["succeeded"]);
    app.stop().await;
}

#[tokio::test]
async fn a_worker_whose_job_was_taken_over_stops_and_its_outcome_is_dropped() {
    // One worker runs a job that waits (reporting no progress, so only its heartbeat, every
    // second with a 3 s lease, can find the lease gone); while it runs, its lease is treated as
    // expired and another claim takes the job and finishes it. The worker must notice, stop,
    // and write nothing. (Its own thread cannot take the job back: it is busy until it stops.)
    let app = TestApp::spawn_with(1, |l| l.lease_seconds = 3).await;
    let store = &app.service.store;
    let job = app.submit(form(&test_manifest(0, 0, json!({"wait_for_cancel": true})), &[])).await;
    let id_text = job["id"].as_str().expect("id").to_owned();
    let id = JobId::parse(&id_text).expect("job id");
    app.wait_for(&id_text, |s| s == JobStatus::Running).await;
    // Into its waiting stage (past the artifact it writes first).
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while store.get_job(&id, "").await.expect("db").expect("job").stage != "compute" {
        assert!(tokio::time::Instant::now() < deadline, "the job never reached compute");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The reaper, with a clock far in the future, takes every lease back.
    let recovered = store.recover_running(Some(now_ms() + 3_600_000), 3).await.expect("db");
    let recovered: Vec<&JobId> = recovered.iter().map(|j| &j.id).collect();
    assert_eq!(recovered, [&id]);
    let thief = "thief/0/claim";
    // SKIP LOCKED passes over a row another statement holds for a moment; look again.
    let taken = loop {
        if let Some(job) = store.claim_next(thief, now_ms() + 60_000).await.expect("db") {
            break job;
        }
        assert!(tokio::time::Instant::now() < deadline, "the job was never claimable");
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    assert_eq!(taken.id, id);
    // The worker's next heartbeat finds the lease gone, and it stops.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while app.service.busy.load(std::sync::atomic::Ordering::SeqCst) > 0 {
        assert!(tokio::time::Instant::now() < deadline, "the old worker never stopped");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let still = store.get_job(&id, "").await.expect("db").expect("job");
    assert_eq!(still.status, JobStatus::Running, "the old worker wrote no outcome: {still:?}");
    store.finish_job(&id, thief, JobStatus::Succeeded, None, "{}").await.expect("db").expect("ok");
    let finals = final_transitions(&app, &id).await;
    assert_eq!(finals, ["succeeded"], "only the attempt holding the lease ended the job");
    app.stop().await;
}
