//! `GET /v1/jobs/{id}/events`: Server-Sent Events. The current Job first, then a Job snapshot
//! on every change of status, stage or progress; the stream ends after the final state.
//!
//! The stream subscribes to changes before it reads the job, so no change between the two is
//! missed; a change published in that gap is older than the job it read, though, and is
//! dropped (a job only moves forward: attempt, then queued → running → final, then progress),
//! so a client never sees progress go back.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::Stream;
use tokio::sync::broadcast::error::RecvError;

use super::AppState;
use super::auth::Caller;
use super::error::ApiError;
use super::jobs::load;
use crate::jobs::{JobId, JobRecord, JobStatus, JobView};

/// How often a quiet stream re-reads the job, so it also ends when the job is deleted.
const RECHECK: Duration = Duration::from_secs(5);

struct Cursor {
    state: AppState,
    caller: Caller,
    id: JobId,
    rx: tokio::sync::broadcast::Receiver<JobRecord>,
    pending: Option<JobRecord>,
    last: Option<(String, String, u64)>,
    /// How far the last snapshot sent had come ([`position`]).
    reached: Option<(u32, u8, f64)>,
    done: bool,
}

/// A job's position in its life: attempt, status (queued, running, final), progress.
fn position(job: &JobRecord) -> (u32, u8, f64) {
    let status = match job.status {
        JobStatus::Queued => 0,
        JobStatus::Running => 1,
        _ => 2,
    };
    (job.attempts, status, job.progress)
}

fn event(job: &JobRecord) -> Event {
    Event::default()
        .event("job")
        .json_data(JobView::from(job))
        .unwrap_or_else(|_| Event::default().comment("unserialisable"))
}

pub async fn stream(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    // Subscribe before reading the job, so no change between the two is missed.
    let rx = state.service.hub.subscribe();
    let job = load(&state, &caller, &id).await?;
    let cursor = Cursor {
        state,
        caller,
        rx,
        id: job.id.clone(),
        pending: Some(job),
        last: None,
        reached: None,
        done: false,
    };
    let stream = futures_util::stream::unfold(cursor, |mut c| async move {
        loop {
            if c.done {
                return None;
            }
            let job = match c.pending.take() {
                Some(job) => job,
                None => match next_change(&mut c).await {
                    Some(job) => job,
                    None => return None,
                },
            };
            let key =
                (job.status.as_str().to_owned(), job.stage.clone(), (job.progress * 1e6) as u64);
            let at = position(&job);
            if c.last.as_ref() == Some(&key) || c.reached.is_some_and(|r| at < r) {
                continue;
            }
            c.last = Some(key);
            c.reached = Some(at);
            c.done = job.status.is_final();
            return Some((Ok(event(&job)), c));
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// The next snapshot of this job, or `None` when it no longer exists.
async fn next_change(c: &mut Cursor) -> Option<JobRecord> {
    let id = c.id.clone();
    loop {
        match tokio::time::timeout(RECHECK, c.rx.recv()).await {
            Ok(Ok(job)) if job.id == id => return Some(job),
            Ok(Ok(_)) => {}
            Ok(Err(RecvError::Closed)) => return None,
            Ok(Err(RecvError::Lagged(_))) | Err(_) => {
                return c.state.service.store.get_job(&id, &c.caller.0).await.ok().flatten();
            }
        }
    }
}
