//! Queries on `nodes`: each process (API node, worker process, or both) renews its row while it
//! runs, so any node can tell how many workers the cluster has alive.

use super::{StorageError, Store, on_pool};
use crate::domain::now_ms;

/// One process's heartbeat.
#[derive(Debug, Clone)]
pub struct NodeBeat {
    pub id: String,
    /// `api`, `worker` or `api+worker`.
    pub role: String,
    pub host: String,
    pub pid: u32,
    /// Worker threads, and how many of them are running a job now.
    pub workers: usize,
    pub busy: usize,
    pub started_at_ms: i64,
}

/// The processes seen alive (a heartbeat younger than the cut-off) and their workers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ClusterCounts {
    pub nodes_alive: i64,
    pub api_nodes_alive: i64,
    pub workers_alive: i64,
    pub workers_busy: i64,
}

impl Store {
    /// Record that `beat.id` is alive now.
    pub async fn node_heartbeat(&self, beat: &NodeBeat) -> Result<(), StorageError> {
        let now = now_ms();
        on_pool!(self, |pool| {
            sqlx::query(
                "INSERT INTO nodes (id, role, host, pid, workers, busy, started_at_ms, seen_at_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8) \
                 ON CONFLICT (id) DO UPDATE SET workers = excluded.workers, busy = excluded.busy, \
                   seen_at_ms = excluded.seen_at_ms",
            )
            .bind(&beat.id)
            .bind(&beat.role)
            .bind(&beat.host)
            .bind(i64::from(beat.pid))
            .bind(beat.workers as i64)
            .bind(beat.busy as i64)
            .bind(beat.started_at_ms)
            .bind(now)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok(())
    }

    /// Remove a node's row (a clean stop), and rows not renewed since `stale_before_ms`.
    pub async fn forget_nodes(&self, id: &str, stale_before_ms: i64) -> Result<(), StorageError> {
        on_pool!(self, |pool| {
            sqlx::query("DELETE FROM nodes WHERE id = $1 OR seen_at_ms < $2")
                .bind(id)
                .bind(stale_before_ms)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(())
    }

    /// The nodes whose heartbeat is newer than `alive_after_ms`.
    pub async fn cluster_counts(&self, alive_after_ms: i64) -> Result<ClusterCounts, StorageError> {
        let (nodes, api, workers, busy): (i64, i64, i64, i64) = on_pool!(self, |pool| {
            sqlx::query_as(
                "SELECT COUNT(*), \
                   CAST(COALESCE(SUM(CASE WHEN role LIKE 'api%' THEN 1 ELSE 0 END), 0) AS BIGINT), \
                   CAST(COALESCE(SUM(workers), 0) AS BIGINT), \
                   CAST(COALESCE(SUM(busy), 0) AS BIGINT) \
                 FROM nodes WHERE seen_at_ms > $1",
            )
            .bind(alive_after_ms)
            .fetch_one(pool)
            .await?
        });
        Ok(ClusterCounts {
            nodes_alive: nodes,
            api_nodes_alive: api,
            workers_alive: workers,
            workers_busy: busy,
        })
    }
}
