//! Prometheus text exposition of the service's own numbers: request latencies per route, stage
//! durations per kind, jobs by status and queue depth. Histograms with fixed buckets, kept in
//! memory; counts of jobs come from the database at scrape time.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::{Mutex, PoisonError};

const REQUEST_BUCKETS_S: [f64; 12] =
    [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0];
const STAGE_BUCKETS_S: [f64; 12] =
    [0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0];

#[derive(Debug, Clone, Default)]
struct Histogram {
    counts: Vec<u64>,
    sum: f64,
    count: u64,
}

impl Histogram {
    fn observe(&mut self, buckets: &[f64], value: f64) {
        if self.counts.is_empty() {
            self.counts = vec![0; buckets.len()];
        }
        for (c, b) in self.counts.iter_mut().zip(buckets) {
            if value <= *b {
                *c += 1;
            }
        }
        self.sum += value;
        self.count += 1;
    }

    fn write(&self, out: &mut String, name: &str, labels: &str, buckets: &[f64]) {
        for (c, b) in self.counts.iter().zip(buckets) {
            let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{b}\"}} {c}");
        }
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {}", self.count);
        let _ = writeln!(out, "{name}_sum{{{labels}}} {}", self.sum);
        let _ = writeln!(out, "{name}_count{{{labels}}} {}", self.count);
    }
}

#[derive(Debug, Default)]
struct Inner {
    /// (method, route, status) → latency histogram.
    requests: BTreeMap<(String, String, u16), Histogram>,
    /// (kind, stage) → duration histogram.
    stages: BTreeMap<(String, String), Histogram>,
    /// (kind, final status) → count of jobs finished by this process.
    finished: BTreeMap<(String, String), u64>,
}

/// The registry of observations; shared by the HTTP layer and the workers.
#[derive(Debug, Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

/// Numbers read from the database at scrape time.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    pub jobs_by_status: Vec<(&'static str, i64)>,
    pub queue_depth: i64,
    pub workers: usize,
    pub busy_workers: usize,
    /// Every process on the database with a recent heartbeat.
    pub cluster: crate::storage::ClusterCounts,
    pub database_bytes: i64,
}

impl Metrics {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub fn observe_request(&self, method: &str, route: &str, status: u16, seconds: f64) {
        self.lock()
            .requests
            .entry((method.to_owned(), route.to_owned(), status))
            .or_default()
            .observe(&REQUEST_BUCKETS_S, seconds);
    }

    pub fn observe_stage(&self, kind: &str, stage: &str, seconds: f64) {
        self.lock()
            .stages
            .entry((kind.to_owned(), stage.to_owned()))
            .or_default()
            .observe(&STAGE_BUCKETS_S, seconds);
    }

    pub fn job_finished(&self, kind: &str, status: &str) {
        *self.lock().finished.entry((kind.to_owned(), status.to_owned())).or_default() += 1;
    }

    /// The Prometheus text format (version 0.0.4).
    pub fn render(&self, snapshot: &Snapshot) -> String {
        let inner = self.lock();
        let mut out = String::new();
        out.push_str(
            "# HELP avrecon_jobs Jobs in the database by status.\n# TYPE avrecon_jobs gauge\n",
        );
        for (status, n) in &snapshot.jobs_by_status {
            let _ = writeln!(out, "avrecon_jobs{{status=\"{status}\"}} {n}");
        }
        out.push_str("# HELP avrecon_queue_depth Jobs waiting for a worker.\n# TYPE avrecon_queue_depth gauge\n");
        let _ = writeln!(out, "avrecon_queue_depth {}", snapshot.queue_depth);
        out.push_str(
            "# HELP avrecon_workers Reconstruction worker threads of this process.\n# TYPE avrecon_workers gauge\n",
        );
        let _ = writeln!(out, "avrecon_workers {}", snapshot.workers);
        out.push_str("# HELP avrecon_workers_busy Workers running a job now.\n# TYPE avrecon_workers_busy gauge\n");
        let _ = writeln!(out, "avrecon_workers_busy {}", snapshot.busy_workers);
        let c = &snapshot.cluster;
        out.push_str("# HELP avrecon_cluster_nodes Processes on this database with a recent heartbeat (API nodes and workers).\n# TYPE avrecon_cluster_nodes gauge\n");
        let _ = writeln!(out, "avrecon_cluster_nodes {}", c.nodes_alive);
        out.push_str("# HELP avrecon_cluster_api_nodes Of those, API nodes.\n# TYPE avrecon_cluster_api_nodes gauge\n");
        let _ = writeln!(out, "avrecon_cluster_api_nodes {}", c.api_nodes_alive);
        out.push_str("# HELP avrecon_cluster_workers Worker threads of every live process on this database.\n# TYPE avrecon_cluster_workers gauge\n");
        let _ = writeln!(out, "avrecon_cluster_workers {}", c.workers_alive);
        out.push_str("# HELP avrecon_cluster_workers_busy Of those, running a job now.\n# TYPE avrecon_cluster_workers_busy gauge\n");
        let _ = writeln!(out, "avrecon_cluster_workers_busy {}", c.workers_busy);
        out.push_str("# HELP avrecon_database_bytes Size of the database.\n# TYPE avrecon_database_bytes gauge\n");
        let _ = writeln!(out, "avrecon_database_bytes {}", snapshot.database_bytes);
        out.push_str("# HELP avrecon_jobs_finished_total Jobs finished by this process.\n# TYPE avrecon_jobs_finished_total counter\n");
        for ((kind, status), n) in &inner.finished {
            let _ = writeln!(
                out,
                "avrecon_jobs_finished_total{{kind=\"{}\",status=\"{status}\"}} {n}",
                escape(kind)
            );
        }
        out.push_str("# HELP avrecon_stage_duration_seconds Time spent in each pipeline stage.\n# TYPE avrecon_stage_duration_seconds histogram\n");
        for ((kind, stage), h) in &inner.stages {
            let labels = format!("kind=\"{}\",stage=\"{}\"", escape(kind), escape(stage));
            h.write(&mut out, "avrecon_stage_duration_seconds", &labels, &STAGE_BUCKETS_S);
        }
        out.push_str("# HELP avrecon_http_request_duration_seconds Latency of HTTP requests by route.\n# TYPE avrecon_http_request_duration_seconds histogram\n");
        for ((method, route, status), h) in &inner.requests {
            let labels =
                format!("method=\"{method}\",route=\"{}\",status=\"{status}\"", escape(route));
            h.write(&mut out, "avrecon_http_request_duration_seconds", &labels, &REQUEST_BUCKETS_S);
        }
        out
    }
}

fn escape(label: &str) -> String {
    label.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_are_cumulative() {
        let m = Metrics::default();
        m.observe_request("GET", "/v1/jobs", 200, 0.003);
        m.observe_request("GET", "/v1/jobs", 200, 0.2);
        let text = m.render(&Snapshot::default());
        assert!(text.contains("avrecon_http_request_duration_seconds_bucket{method=\"GET\",route=\"/v1/jobs\",status=\"200\",le=\"0.005\"} 1"), "{text}");
        assert!(text.contains("le=\"0.25\"} 2"), "{text}");
        assert!(text.contains("avrecon_http_request_duration_seconds_count{method=\"GET\",route=\"/v1/jobs\",status=\"200\"} 2"));
    }
}
