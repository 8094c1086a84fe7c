//! Pipelines that exist only in the tests, to drive the plumbing: `test` (steps with progress,
//! optional failure, panic or wait-for-cancel; echoes the digests of its inputs) and, where the
//! build does not ship them yet, `room` and `sonar` stand-ins that use the real validation and
//! write a placeholder result so validation can be tested through the API.

use std::sync::Arc;
use std::time::{Duration, Instant};

use avrecon::core::export::glb::{NodeId, Rgba, SceneBuilder, Shape};
use avrecon::jobs::pipeline::{JobContext, JobInputs, Pipeline, PipelineError, Registry, Upload};
use avrecon::kinds::room::manifest as room;
use avrecon::kinds::sonar::manifest as sonar;
use avrecon::kinds::validate::parse_typed;
use avrecon::problem::Problem;
use serde::Deserialize;
use sha2::Digest;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct TestManifest {
    kind: String,
    #[serde(default)]
    name: Option<String>,
    steps: u32,
    step_ms: u64,
    #[serde(default)]
    fail: bool,
    #[serde(default)]
    panic: bool,
    #[serde(default)]
    wait_for_cancel: bool,
    #[serde(default)]
    no_result: bool,
}

pub struct TestPipeline;

impl Pipeline for TestPipeline {
    fn kind(&self) -> &'static str {
        "test"
    }

    fn validate(&self, upload: &Upload<'_>) -> Result<(), Problem> {
        let m: TestManifest = parse_typed(upload.manifest)?;
        if m.steps > 10_000 {
            return Err(Problem::invalid("/steps", "at most 10000"));
        }
        if let Some(p) = upload.parts.iter().find(|p| p.part != "data") {
            return Err(Problem::invalid(p.part.clone(), "test jobs take only data parts"));
        }
        Ok(())
    }

    fn run(&self, inputs: &JobInputs, ctx: &JobContext<'_>) -> Result<(), PipelineError> {
        let m: TestManifest = parse_typed(&inputs.manifest).map_err(PipelineError::Failed)?;
        ctx.plan(&[("prepare", 1.0), ("compute", 8.0), ("export", 1.0)]);
        ctx.stage("prepare")?;
        let digests: Vec<String> = inputs
            .files
            .iter()
            .map(|f| {
                format!(
                    "{}[{}] {}",
                    f.part,
                    f.index,
                    avrecon::storage::hex(&sha2::Sha256::digest(&f.data))
                )
            })
            .collect();
        ctx.artifact("inputs.txt", "text/plain", digests.join("\n").into_bytes())?;
        ctx.stage("compute")?;
        for i in 0..m.steps {
            std::thread::sleep(Duration::from_millis(m.step_ms));
            if m.panic && i == 0 {
                panic!("test pipeline panicked on purpose");
            }
            ctx.progress(f64::from(i + 1) / f64::from(m.steps))?;
        }
        if m.fail {
            return Err(PipelineError::failed("compute", "asked to fail"));
        }
        if m.wait_for_cancel {
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(60) {
                ctx.check()?;
                std::thread::sleep(Duration::from_millis(5));
            }
            return Err(PipelineError::failed(
                "compute",
                "waited 60 s for a cancel that never came",
            ));
        }
        ctx.stage("export")?;
        if m.no_result {
            return Ok(());
        }
        let mut scene = SceneBuilder::new();
        scene
            .add(
                NodeId::ROOT,
                "point:0",
                Shape::Marker { centre_m: [0.0, 1.0, 0.0], size_m: 0.05 },
                Rgba::opaque(1.0, 0.2, 0.2),
                serde_json::json!({"steps": m.steps}),
            )
            .map_err(|e| PipelineError::failed("export", e.to_string()))?;
        ctx.write_model(
            scene.to_glb().map_err(|e| PipelineError::failed("export", e.to_string()))?,
        )?;
        ctx.write_result(serde_json::json!({"steps": m.steps, "inputs": digests}))
    }
}

/// Real validation of a shipped kind, with a placeholder run.
pub struct ValidateOnly {
    kind: &'static str,
}

impl Pipeline for ValidateOnly {
    fn kind(&self) -> &'static str {
        self.kind
    }

    fn validate(&self, upload: &Upload<'_>) -> Result<(), Problem> {
        match self.kind {
            "room" => room::validate(upload).map(|_| ()),
            _ => sonar::validate(upload).map(|_| ()),
        }
    }

    fn run(&self, _inputs: &JobInputs, ctx: &JobContext<'_>) -> Result<(), PipelineError> {
        ctx.stage("validate")?;
        ctx.write_result(serde_json::json!({"validated": true}))
    }
}

pub fn register(registry: &mut Registry) {
    registry.register(Arc::new(TestPipeline));
    for kind in ["room", "sonar"] {
        if registry.get(kind).is_none() {
            registry.register(Arc::new(ValidateOnly { kind }));
        }
    }
}
