//! The generic job machinery, which names no job kind: the Job JSON a client sees ([`model`];
//! ids, statuses and records are [`crate::domain`]'s), the pipeline interface and the registry
//! of kinds ([`pipeline`]; the shipped kinds are listed in [`crate::kinds`]), intake of uploads
//! ([`intake`]), the service the HTTP layer calls ([`service`]), the worker pool with leases
//! ([`worker`]) and the event hub behind SSE ([`events`]).

pub mod events;
pub mod intake;
pub mod model;
pub mod pipeline;
pub mod service;
pub mod worker;

pub use crate::domain::{JobId, JobRecord, JobStatus};
pub use model::JobView;
pub use pipeline::{JobContext, JobInputs, Pipeline, PipelineError, Registry};
pub use service::JobService;
