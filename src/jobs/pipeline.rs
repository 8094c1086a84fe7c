//! The one interface between the service and the reconstruction code: a [`Pipeline`] per job
//! kind, kept in a [`Registry`]; a [`JobContext`] through which a running pipeline reports stage
//! and progress, stores artifacts, checks for cancellation and writes its result and model.
//!
//! The same pipeline runs in the service (its context writes to SQLite) and offline in
//! `avrecon reconstruct` (its context writes files); it sees only a [`JobSink`].

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use crate::config::Limits;
use crate::problem::Problem;

/// One uploaded file as validation sees it: still in its temporary file.
#[derive(Debug, Clone)]
pub struct UploadedPart {
    /// Multipart field name (`top`, `rir`, `frame`, …).
    pub part: String,
    /// Position among parts of the same name, from 0.
    pub index: u32,
    /// Where the bytes are while the request is validated.
    pub path: PathBuf,
    pub bytes: u64,
    /// Media type sniffed from the bytes (never the client's claim).
    pub media_type: String,
}

impl UploadedPart {
    /// How the part is named in errors: `top`, or `rir[3]` when the name repeats.
    pub fn label(&self, repeated: bool) -> String {
        if repeated { format!("{}[{}]", self.part, self.index) } else { self.part.clone() }
    }
}

/// What a pipeline validates before a job is queued.
#[derive(Debug)]
pub struct Upload<'a> {
    pub manifest: &'a serde_json::Value,
    pub parts: &'a [UploadedPart],
    pub limits: &'a Limits,
}

impl Upload<'_> {
    pub fn parts_named(&self, name: &str) -> impl Iterator<Item = &UploadedPart> + '_ {
        let name = name.to_owned();
        self.parts.iter().filter(move |p| p.part == name)
    }
}

/// One stored input as a running pipeline receives it.
#[derive(Debug, Clone)]
pub struct InputFile {
    pub part: String,
    pub index: u32,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// Everything a pipeline run gets: the manifest as stored and the input files.
#[derive(Debug, Clone)]
pub struct JobInputs {
    pub manifest: serde_json::Value,
    pub files: Vec<InputFile>,
}

impl JobInputs {
    /// Files of part `name`, in upload order.
    pub fn files_named<'s>(&'s self, name: &'s str) -> impl Iterator<Item = &'s InputFile> + 's {
        let mut files: Vec<&InputFile> = self.files.iter().filter(|f| f.part == name).collect();
        files.sort_by_key(|f| f.index);
        files.into_iter()
    }
}

/// Why a run ended without a result.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The job was cancelled (or its lease lost); no result is written.
    #[error("cancelled")]
    Cancelled,
    /// The inputs passed validation but the reconstruction could not proceed.
    #[error("{0}")]
    Failed(Problem),
    /// The sink could not store what the pipeline produced.
    #[error("could not store output: {0}")]
    Storage(String),
}

impl PipelineError {
    /// A failure inside the core, as a 422 problem of type `/problems/reconstruction-failed`.
    pub fn failed(stage: &str, detail: impl Into<String>) -> Self {
        Self::Failed(Problem::new(
            422,
            "reconstruction-failed",
            &format!("The reconstruction failed in stage {stage}"),
            detail,
        ))
    }
}

/// A reconstruction kind.
pub trait Pipeline: Send + Sync {
    /// The manifest `kind` this pipeline runs.
    fn kind(&self) -> &'static str;

    /// Check the manifest and the uploaded parts before the job is queued; every problem names
    /// the part or JSON pointer at fault. Must not decode pixels beyond the header.
    ///
    /// # Errors
    /// A 4xx [`Problem`].
    fn validate(&self, upload: &Upload<'_>) -> Result<(), Problem>;

    /// Run the reconstruction, reporting through `ctx`; on success it has called
    /// [`JobContext::write_result`] (and usually [`JobContext::write_model`]).
    ///
    /// # Errors
    /// [`PipelineError`]; a panic is caught by the worker and fails the job.
    fn run(&self, inputs: &JobInputs, ctx: &JobContext<'_>) -> Result<(), PipelineError>;
}

/// Pipelines by kind.
#[derive(Clone, Default)]
pub struct Registry {
    pipelines: BTreeMap<&'static str, Arc<dyn Pipeline>>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.pipelines.keys()).finish()
    }
}

impl Registry {
    pub fn register(&mut self, pipeline: Arc<dyn Pipeline>) -> &mut Self {
        self.pipelines.insert(pipeline.kind(), pipeline);
        self
    }

    pub fn get(&self, kind: &str) -> Option<Arc<dyn Pipeline>> {
        self.pipelines.get(kind).cloned()
    }

    pub fn kinds(&self) -> Vec<&'static str> {
        self.pipelines.keys().copied().collect()
    }
}

/// An output file of a run.
#[derive(Debug, Clone)]
pub struct Artifact {
    pub name: String,
    pub media_type: String,
    pub stage: String,
    pub data: Vec<u8>,
}

/// Name of the result artifact; `GET /v1/jobs/{id}/result` serves it.
pub const RESULT_ARTIFACT: &str = "result.json";
/// Name of the model artifact; `GET /v1/jobs/{id}/model.glb` serves it.
pub const MODEL_ARTIFACT: &str = "model.glb";

/// Where a run's reports and outputs go: SQLite in the service, files in the CLI.
pub trait JobSink: Send + Sync {
    /// Record stage and overall progress; `timings_ms` holds the finished stages.
    ///
    /// # Errors
    /// [`PipelineError::Cancelled`] when the job should stop.
    fn report(
        &self,
        stage: &str,
        progress: f64,
        timings_ms: &BTreeMap<String, u64>,
    ) -> Result<(), PipelineError>;
    /// Whether the job should stop (cancelled, or its lease lost).
    fn cancelled(&self) -> bool;
    /// Store one output file.
    ///
    /// # Errors
    /// [`PipelineError::Storage`].
    fn store(&self, artifact: Artifact) -> Result<(), PipelineError>;
}

struct Progress {
    plan: Vec<(String, f64)>,
    stage: String,
    stage_started: Instant,
    timings_ms: BTreeMap<String, u64>,
    overall: f64,
    last_report: Option<Instant>,
    wrote_result: bool,
}

/// What a running pipeline holds: stage and progress reporting, cancellation, outputs.
pub struct JobContext<'a> {
    sink: &'a dyn JobSink,
    state: Mutex<Progress>,
}

/// Reports closer together than this are coalesced (stage changes always go through).
const REPORT_INTERVAL: Duration = Duration::from_millis(100);

impl<'a> JobContext<'a> {
    pub fn new(sink: &'a dyn JobSink) -> Self {
        Self {
            sink,
            state: Mutex::new(Progress {
                plan: Vec::new(),
                stage: "starting".into(),
                stage_started: Instant::now(),
                timings_ms: BTreeMap::new(),
                overall: 0.0,
                last_report: None,
                wrote_result: false,
            }),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Progress> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Declare the stages this run goes through with their relative weights, so progress within
    /// a stage maps onto the job's overall 0..1.
    pub fn plan(&self, stages: &[(&str, f64)]) {
        self.lock().plan = stages.iter().map(|(s, w)| ((*s).to_owned(), w.max(0.0))).collect();
    }

    /// Enter stage `name` (closing the previous one's timing) and check for cancellation.
    ///
    /// # Errors
    /// [`PipelineError::Cancelled`].
    pub fn stage(&self, name: &str) -> Result<(), PipelineError> {
        let (overall, timings) = {
            let mut st = self.lock();
            close_stage(&mut st);
            st.stage = name.to_owned();
            st.stage_started = Instant::now();
            st.overall = plan_position(&st.plan, name, 0.0).unwrap_or(st.overall);
            st.last_report = Some(Instant::now());
            (st.overall, st.timings_ms.clone())
        };
        self.sink.report(name, overall, &timings)
    }

    /// Progress within the current stage, 0..1; also a cancellation check.
    ///
    /// # Errors
    /// [`PipelineError::Cancelled`].
    pub fn progress(&self, within_stage: f64) -> Result<(), PipelineError> {
        let report = {
            let mut st = self.lock();
            let f = if within_stage.is_finite() { within_stage.clamp(0.0, 1.0) } else { 0.0 };
            if let Some(p) = plan_position(&st.plan, &st.stage, f) {
                st.overall = p.max(st.overall);
            }
            let due = st.last_report.is_none_or(|t| t.elapsed() >= REPORT_INTERVAL);
            if due {
                st.last_report = Some(Instant::now());
                Some((st.stage.clone(), st.overall, st.timings_ms.clone()))
            } else {
                None
            }
        };
        match report {
            Some((stage, overall, timings)) => self.sink.report(&stage, overall, &timings),
            None => self.check(),
        }
    }

    /// Stop here if the job was cancelled.
    ///
    /// # Errors
    /// [`PipelineError::Cancelled`].
    pub fn check(&self) -> Result<(), PipelineError> {
        if self.sink.cancelled() { Err(PipelineError::Cancelled) } else { Ok(()) }
    }

    /// Store an intermediate under `name`, attributed to the current stage.
    ///
    /// # Errors
    /// [`PipelineError::Storage`], or [`PipelineError::Cancelled`].
    pub fn artifact(
        &self,
        name: &str,
        media_type: &str,
        data: Vec<u8>,
    ) -> Result<(), PipelineError> {
        self.check()?;
        let stage = self.lock().stage.clone();
        self.sink.store(Artifact { name: name.into(), media_type: media_type.into(), stage, data })
    }

    /// Store the result JSON, adding `timings_ms` of every stage so far.
    ///
    /// # Errors
    /// As [`Self::artifact`].
    pub fn write_result(&self, mut result: serde_json::Value) -> Result<(), PipelineError> {
        let timings = {
            let mut st = self.lock();
            close_stage(&mut st);
            st.stage_started = Instant::now();
            st.wrote_result = true;
            st.timings_ms.clone()
        };
        if let Some(obj) = result.as_object_mut() {
            obj.insert("timings_ms".into(), serde_json::json!(timings));
        }
        let bytes = serde_json::to_vec_pretty(&result)
            .map_err(|e| PipelineError::Storage(format!("result is not serialisable: {e}")))?;
        self.artifact(RESULT_ARTIFACT, "application/json", bytes)
    }

    /// Store the glTF binary model.
    ///
    /// # Errors
    /// As [`Self::artifact`].
    pub fn write_model(&self, glb: Vec<u8>) -> Result<(), PipelineError> {
        self.artifact(MODEL_ARTIFACT, "model/gltf-binary", glb)
    }

    /// Whether [`Self::write_result`] was called.
    pub fn wrote_result(&self) -> bool {
        self.lock().wrote_result
    }

    /// Durations of the finished stages (closing the current one).
    pub fn finish_timings(&self) -> BTreeMap<String, u64> {
        let mut st = self.lock();
        close_stage(&mut st);
        st.stage_started = Instant::now();
        st.timings_ms.clone()
    }

    pub fn current_stage(&self) -> String {
        self.lock().stage.clone()
    }
}

fn close_stage(st: &mut Progress) {
    if st.stage != "starting" {
        let ms = st.stage_started.elapsed().as_millis() as u64;
        *st.timings_ms.entry(st.stage.clone()).or_default() += ms;
    }
}

/// Overall progress at fraction `f` through `stage` of `plan`, if the stage is planned.
fn plan_position(plan: &[(String, f64)], stage: &str, f: f64) -> Option<f64> {
    let total: f64 = plan.iter().map(|(_, w)| w).sum();
    if total <= 0.0 {
        return None;
    }
    let i = plan.iter().position(|(s, _)| s == stage)?;
    let before: f64 = plan[..i].iter().map(|(_, w)| w).sum();
    Some(((before + f * plan[i].1) / total).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Recorder {
        reports: Mutex<Vec<(String, f64)>>,
        stored: Mutex<Vec<Artifact>>,
        cancel: std::sync::atomic::AtomicBool,
    }

    impl JobSink for Recorder {
        fn report(
            &self,
            stage: &str,
            progress: f64,
            _: &BTreeMap<String, u64>,
        ) -> Result<(), PipelineError> {
            self.reports.lock().expect("lock").push((stage.into(), progress));
            self.check()
        }
        fn cancelled(&self) -> bool {
            self.cancel.load(std::sync::atomic::Ordering::SeqCst)
        }
        fn store(&self, artifact: Artifact) -> Result<(), PipelineError> {
            self.stored.lock().expect("lock").push(artifact);
            Ok(())
        }
    }

    impl Recorder {
        fn check(&self) -> Result<(), PipelineError> {
            if self.cancelled() { Err(PipelineError::Cancelled) } else { Ok(()) }
        }
    }

    #[test]
    fn planned_stages_map_to_overall_progress() {
        let sink = Recorder::default();
        let ctx = JobContext::new(&sink);
        ctx.plan(&[("a", 1.0), ("b", 3.0)]);
        ctx.stage("a").expect("a");
        ctx.stage("b").expect("b");
        std::thread::sleep(REPORT_INTERVAL);
        ctx.progress(0.5).expect("progress");
        let reports = sink.reports.lock().expect("lock").clone();
        assert_eq!(reports, vec![("a".into(), 0.0), ("b".into(), 0.25), ("b".into(), 0.625)]);
    }

    #[test]
    fn result_carries_timings_and_cancel_stops_the_run() {
        let sink = Recorder::default();
        let ctx = JobContext::new(&sink);
        ctx.stage("decode").expect("stage");
        ctx.write_result(serde_json::json!({"points": []})).expect("result");
        let stored = sink.stored.lock().expect("lock");
        let result: serde_json::Value = serde_json::from_slice(&stored[0].data).expect("json");
        assert!(result["timings_ms"]["decode"].is_u64(), "{result}");
        drop(stored);
        sink.cancel.store(true, std::sync::atomic::Ordering::SeqCst);
        assert!(matches!(ctx.stage("export"), Err(PipelineError::Cancelled)));
        assert!(matches!(ctx.artifact("x", "text/plain", vec![]), Err(PipelineError::Cancelled)));
    }
}
