//! The event hub: every change of a job (stage, progress, status) is published here, and the SSE
//! endpoint and the tests' wait helpers subscribe.

use tokio::sync::broadcast;

use crate::domain::JobRecord;

/// A broadcast of job snapshots; cheap to clone.
#[derive(Debug, Clone)]
pub struct EventHub {
    tx: broadcast::Sender<JobRecord>,
}

impl Default for EventHub {
    fn default() -> Self {
        Self { tx: broadcast::channel(1024).0 }
    }
}

impl EventHub {
    pub fn publish(&self, job: &JobRecord) {
        // No subscriber is not an error.
        let _ = self.tx.send(job.clone());
    }

    pub fn subscribe(&self) -> broadcast::Receiver<JobRecord> {
        self.tx.subscribe()
    }
}
