//! From a received upload to a job ready to store: the manifest's JSON and `kind`, the kind's own
//! validation, then the inputs read from their temporary files with their sniffed types.

use crate::config::Limits;
use crate::jobs::pipeline::{Registry, Upload, UploadedPart};
use crate::problem::{FieldError, Problem};
use crate::storage::NewInput;

/// Longest accepted job name (a label, sometimes with a sentence of description).
pub const MAX_NAME_CHARS: usize = 1000;

/// A validated upload.
#[derive(Debug)]
pub struct Accepted {
    pub kind: String,
    pub name: Option<String>,
    pub inputs: Vec<NewInput>,
}

/// Check the manifest and parts of an upload with the pipeline of its kind.
///
/// # Errors
/// 400 for a manifest that is not JSON, 422 for anything else at fault, each naming the field.
pub fn accept(
    registry: &Registry,
    manifest: &[u8],
    parts: &[UploadedPart],
    limits: &Limits,
) -> Result<Accepted, Problem> {
    let value: serde_json::Value = serde_json::from_slice(manifest).map_err(|e| {
        Problem::new(
            400,
            "malformed-manifest",
            "The manifest is not valid JSON",
            format!("manifest: {e}"),
        )
        .with_errors(vec![FieldError::new("manifest", format!("not valid JSON: {e}"))])
    })?;
    let Some(object) = value.as_object() else {
        return Err(Problem::invalid("manifest", "the manifest must be a JSON object"));
    };
    let kind = match object.get("kind") {
        Some(serde_json::Value::String(kind)) => kind.clone(),
        Some(_) => return Err(Problem::invalid("/kind", "kind must be a string")),
        None => {
            let kinds = list_or_none(&registry.kinds());
            return Err(Problem::invalid("/kind", format!("kind is required (one of: {kinds})")));
        }
    };
    let Some(pipeline) = registry.get(&kind) else {
        return Err(Problem::invalid(
            "/kind",
            format!(
                "unknown kind {kind:?}; this service runs: {}",
                list_or_none(&registry.kinds())
            ),
        ));
    };
    let name = match object.get("name") {
        None | Some(serde_json::Value::Null) => None,
        Some(serde_json::Value::String(name)) if name.chars().count() <= MAX_NAME_CHARS => {
            Some(name.clone())
        }
        Some(_) => {
            return Err(Problem::invalid(
                "/name",
                format!("name must be a string of at most {MAX_NAME_CHARS} characters"),
            ));
        }
    };
    pipeline.validate(&Upload { manifest: &value, parts, limits })?;
    let mut inputs = Vec::with_capacity(parts.len());
    for part in parts {
        let data = std::fs::read(&part.path).map_err(|e| {
            Problem::new(
                500,
                "internal",
                "Internal error",
                format!("cannot read upload {}: {e}", part.part),
            )
        })?;
        inputs.push(NewInput {
            part: part.part.clone(),
            index: part.index,
            media_type: part.media_type.clone(),
            data,
        });
    }
    Ok(Accepted { kind, name, inputs })
}

fn list_or_none(kinds: &[&str]) -> String {
    if kinds.is_empty() { "none yet".into() } else { kinds.join(", ") }
}
