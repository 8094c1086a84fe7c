//! `avrecon reconstruct --manifest M.json --input top=a.png --input rir=b.wav --out DIR`: the
//! service's validation and pipeline, run on local files, with a progress line on stderr and
//! every artifact written into DIR.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::Mutex;

use crate::config::Limits;
use crate::core::formats::sniff_media_type;
use crate::jobs::intake;
use crate::jobs::pipeline::{
    Artifact, InputFile, JobContext, JobInputs, JobSink, PipelineError, Registry, UploadedPart,
};
use crate::problem::Problem;

#[derive(Debug, Clone, clap::Args)]
pub struct ReconstructArgs {
    /// The job manifest (JSON, SPEC §3).
    #[arg(long)]
    pub manifest: PathBuf,
    /// A file part as NAME=PATH; repeat for repeated parts, in order (e.g. --input frame=a.png --input frame=b.png).
    #[arg(long = "input", value_name = "NAME=PATH")]
    pub inputs: Vec<String>,
    /// Output folder for the result, the model and every artifact.
    #[arg(long)]
    pub out: PathBuf,
    /// Do not print the progress line.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Io(String),
    #[error("{}", format_problem(.0))]
    Rejected(Problem),
    #[error("the reconstruction failed: {}", format_problem(.0))]
    Failed(Problem),
    #[error("cancelled")]
    Cancelled,
}

fn format_problem(p: &Problem) -> String {
    let mut s = format!("{} — {}", p.title, p.detail);
    for e in &p.errors {
        s.push_str(&format!("\n  {}: {}", e.field, e.message));
    }
    s
}

/// Run the job described by `args` with the pipelines of `registry`. Returns the artifact names.
///
/// # Errors
/// [`ReconstructError`] for bad arguments, rejected inputs or a failed run.
pub fn run(
    args: &ReconstructArgs,
    registry: &Registry,
    limits: &Limits,
) -> Result<Vec<String>, ReconstructError> {
    let manifest = std::fs::read(&args.manifest)
        .map_err(|e| ReconstructError::Io(format!("reading {}: {e}", args.manifest.display())))?;
    let mut parts: Vec<UploadedPart> = Vec::new();
    for spec in &args.inputs {
        let (name, path) = spec.split_once('=').ok_or_else(|| {
            ReconstructError::Usage(format!("--input {spec:?}: expected NAME=PATH"))
        })?;
        let path = PathBuf::from(path);
        let mut prefix = [0u8; 64];
        let mut file = std::fs::File::open(&path)
            .map_err(|e| ReconstructError::Io(format!("reading {}: {e}", path.display())))?;
        let n = file
            .read(&mut prefix)
            .map_err(|e| ReconstructError::Io(format!("reading {}: {e}", path.display())))?;
        let bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
        let index = parts.iter().filter(|p| p.part == name).count() as u32;
        parts.push(UploadedPart {
            part: name.to_owned(),
            index,
            path,
            bytes,
            media_type: sniff_media_type(&prefix[..n]).to_owned(),
        });
    }
    let accepted =
        intake::accept(registry, &manifest, &parts, limits).map_err(ReconstructError::Rejected)?;
    let pipeline = registry.get(&accepted.kind).ok_or_else(|| {
        ReconstructError::Usage(format!("no pipeline for kind {}", accepted.kind))
    })?;
    let inputs = JobInputs {
        manifest: serde_json::from_slice(&manifest)
            .map_err(|e| ReconstructError::Usage(e.to_string()))?,
        files: accepted
            .inputs
            .into_iter()
            .map(|i| InputFile {
                part: i.part,
                index: i.index,
                media_type: i.media_type,
                data: i.data,
            })
            .collect(),
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|e| ReconstructError::Io(format!("creating {}: {e}", args.out.display())))?;
    let sink =
        DirSink { out: args.out.clone(), quiet: args.quiet, written: Mutex::new(Vec::new()) };
    let ctx = JobContext::new(&sink);
    let result = pipeline.run(&inputs, &ctx);
    if result.is_ok() {
        let _ = sink.report("done", 1.0, &ctx.finish_timings());
    }
    if !args.quiet {
        eprintln!();
    }
    match result {
        Ok(()) if ctx.wrote_result() => Ok(sink.written.into_inner().unwrap_or_default()),
        Ok(()) => Err(ReconstructError::Failed(Problem::new(
            500,
            "no-result",
            "No result",
            "the pipeline wrote no result",
        ))),
        Err(PipelineError::Cancelled) => Err(ReconstructError::Cancelled),
        Err(PipelineError::Failed(p)) => Err(ReconstructError::Failed(p)),
        Err(PipelineError::Storage(m)) => Err(ReconstructError::Io(m)),
    }
}

/// Writes artifacts as files and prints `\r[stage] 42%`.
struct DirSink {
    out: PathBuf,
    quiet: bool,
    written: Mutex<Vec<String>>,
}

impl JobSink for DirSink {
    fn report(
        &self,
        stage: &str,
        progress: f64,
        _timings_ms: &BTreeMap<String, u64>,
    ) -> Result<(), PipelineError> {
        if !self.quiet {
            let width = 30;
            let filled = ((progress.clamp(0.0, 1.0)) * width as f64).round() as usize;
            eprint!(
                "\r[{}{}] {:>3.0}% {:<12}",
                "#".repeat(filled),
                ".".repeat(width - filled),
                progress * 100.0,
                stage
            );
            let _ = std::io::stderr().flush();
        }
        Ok(())
    }

    fn cancelled(&self) -> bool {
        false
    }

    fn store(&self, artifact: Artifact) -> Result<(), PipelineError> {
        // Artifact names are the pipeline's own, never a client's; still, keep them inside `out`.
        let safe = artifact.name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))
            && !artifact.name.starts_with('.');
        if !safe {
            return Err(PipelineError::Storage(format!(
                "artifact name {:?} is not a plain file name",
                artifact.name
            )));
        }
        std::fs::write(self.out.join(&artifact.name), &artifact.data)
            .map_err(|e| PipelineError::Storage(format!("writing {}: {e}", artifact.name)))?;
        self.written
            .lock()
            .map(|mut w| w.push(artifact.name))
            .map_err(|_| PipelineError::Storage("lock".into()))
    }
}
