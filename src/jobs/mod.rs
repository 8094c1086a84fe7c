//! Jobs: the model and its states ([`model`]), typed manifests and their checks ([`manifest`]),
//! the pipeline interface ([`pipeline`]), intake of uploads ([`intake`]), the service the HTTP
//! layer calls ([`service`]), the worker pool ([`worker`]) and the event hub ([`events`]).

pub mod events;
pub mod intake;
pub mod manifest;
pub mod model;
pub mod pipeline;
pub mod service;
pub mod worker;

pub use model::{JobId, JobRecord, JobStatus, JobView};
pub use pipeline::{JobContext, JobInputs, Pipeline, PipelineError, Registry};
pub use service::JobService;
