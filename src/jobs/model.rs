//! The Job JSON a client sees (SPEC §2 "Job"), made from the stored [`JobRecord`].

use serde::Serialize;

use crate::domain::{JobId, JobRecord, JobStatus, rfc3339};
use crate::problem::Problem;

/// The Job JSON of the API.
#[derive(Debug, Clone, Serialize)]
pub struct JobView {
    pub id: JobId,
    pub kind: String,
    pub name: Option<String>,
    pub status: JobStatus,
    pub stage: String,
    pub progress: f64,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub attempts: u32,
    pub cancel_requested: bool,
    pub error: Option<Problem>,
    pub links: JobLinks,
}

#[derive(Debug, Clone, Serialize)]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub events: String,
    pub result: String,
    pub model: String,
    pub artifacts: String,
}

impl From<&JobRecord> for JobView {
    fn from(job: &JobRecord) -> Self {
        let base = format!("/v1/jobs/{}", job.id);
        Self {
            id: job.id.clone(),
            kind: job.kind.clone(),
            name: job.name.clone(),
            status: job.status,
            stage: job.stage.clone(),
            progress: job.progress,
            created_at: rfc3339(job.created_at_ms),
            started_at: job.started_at_ms.map(rfc3339),
            finished_at: job.finished_at_ms.map(rfc3339),
            attempts: job.attempts,
            cancel_requested: job.cancel_requested,
            error: job.error.clone(),
            links: JobLinks {
                events: format!("{base}/events"),
                result: format!("{base}/result"),
                model: format!("{base}/model.glb"),
                artifacts: format!("{base}/artifacts"),
                self_: base,
            },
        }
    }
}
