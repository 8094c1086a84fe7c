//! Typed manifests (SPEC §3): parsing with unknown fields refused and every error named by its
//! JSON pointer, the spellings shared by the kinds (poses, rotations, truth), and the checks of
//! a manifest against its uploaded parts.

pub mod room;
pub mod sonar;

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::core::geometry::{Pose, PoseError};
use crate::problem::{FieldError, Problem};

/// Parse `value` into `T`, naming the JSON pointer at fault (`/audio/array/preset`); an unknown
/// field is named itself (`/vision/baselin_m`).
///
/// # Errors
/// A 422 problem with one field error.
pub fn parse_typed<T: DeserializeOwned>(value: &serde_json::Value) -> Result<T, Problem> {
    serde_path_to_error::deserialize::<_, T>(value).map_err(|e| {
        let mut pointer = String::new();
        for segment in e.path().iter() {
            match segment {
                serde_path_to_error::Segment::Seq { index } => {
                    pointer.push_str(&format!("/{index}"))
                }
                serde_path_to_error::Segment::Map { key } => {
                    pointer.push('/');
                    pointer.push_str(&key.replace('~', "~0").replace('/', "~1"));
                }
                serde_path_to_error::Segment::Enum { .. }
                | serde_path_to_error::Segment::Unknown => {}
            }
        }
        let message = e.inner().to_string();
        if let Some(name) =
            message.strip_prefix("unknown field `").and_then(|m| m.split('`').next())
            && !pointer.ends_with(&format!("/{name}"))
        {
            pointer.push('/');
            pointer.push_str(name);
        }
        if pointer.is_empty() {
            pointer.push('/');
        }
        Problem::invalid(pointer, message)
    })
}

/// A rotation: exactly one of `quaternion_wxyz` or `ypr_deg` (`R = Rz(yaw)·Rx(pitch)·Ry(roll)`).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    #[serde(default)]
    pub quaternion_wxyz: Option<[f64; 4]>,
    #[serde(default)]
    pub ypr_deg: Option<[f64; 3]>,
}

/// A pose `world_from_sensor`.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    pub position_m: [f64; 3],
    pub rotation: RotationSpec,
}

impl PoseSpec {
    /// The pose, or a field error at `pointer`.
    ///
    /// # Errors
    /// Both or neither rotation spelling given, non-finite numbers, a zero quaternion.
    pub fn to_pose(&self, pointer: &str) -> Result<Pose, FieldError> {
        to_pose(self.position_m, &self.rotation, pointer)
    }
}

/// A pose from a position and a [`RotationSpec`], errors named at `pointer`.
///
/// # Errors
/// As [`PoseSpec::to_pose`].
pub fn to_pose(
    position_m: [f64; 3],
    rotation: &RotationSpec,
    pointer: &str,
) -> Result<Pose, FieldError> {
    let result = match (&rotation.quaternion_wxyz, &rotation.ypr_deg) {
        (Some(q), None) => Pose::from_quaternion_wxyz(position_m, *q),
        (None, Some(ypr)) => Pose::from_ypr_deg(position_m, *ypr),
        _ => {
            return Err(FieldError::new(
                format!("{pointer}/rotation"),
                "give exactly one of quaternion_wxyz or ypr_deg",
            ));
        }
    };
    result.map_err(|e| match e {
        PoseError::DegenerateQuaternion(_) => {
            FieldError::new(format!("{pointer}/rotation/quaternion_wxyz"), e.to_string())
        }
        PoseError::NotFinite => FieldError::new(pointer.to_owned(), e.to_string()),
    })
}

/// An axis-aligned box of the truth.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthBox {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
    #[serde(default)]
    pub label: Option<String>,
    #[serde(default)]
    pub material: Option<String>,
}

/// Ground truth in the shape of the synthetic scenes' `truth.json` (SPEC §5).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    #[serde(default)]
    pub room: Option<TruthBox>,
    #[serde(default)]
    pub boxes: Vec<TruthBox>,
    #[serde(default)]
    pub array_centre_m: Option<[f64; 3]>,
    #[serde(default)]
    pub source_m: Option<[f64; 3]>,
    /// Sonar: the object points a measurement should recover.
    #[serde(default)]
    pub points_m: Vec<[f64; 3]>,
    /// Sonar: object edges as pairs of indices into `points_m`.
    #[serde(default)]
    pub edges: Vec<[usize; 2]>,
    /// Sonar: which points belong to which object of the scene.
    #[serde(default)]
    pub objects: Vec<TruthObject>,
    /// Sonar: where each point projects in each view.
    #[serde(default)]
    pub views: Vec<TruthView>,
}

#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthObject {
    pub object: usize,
    #[serde(rename = "type")]
    pub kind: String,
    pub points: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthView {
    pub frame: usize,
    pub points: Vec<TruthProjection>,
}

impl TruthView {
    /// Each point's `(row, col)` in this view, `None` where the view has no image of it (a
    /// surface in between): what `core::sonar::evaluate::label_views` takes per view.
    pub fn image_points(&self) -> Vec<Option<(f64, f64)>> {
        self.points.iter().map(|p| p.visible.then_some((p.row, p.col))).collect()
    }
}

/// A truth point as one view sees it.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthProjection {
    pub row: f64,
    pub col: f64,
    pub range_m: f64,
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub in_fan: bool,
    /// No surface lies between the sensor and the point (true when absent).
    #[serde(default = "visible_by_default")]
    pub visible: bool,
}

fn visible_by_default() -> bool {
    true
}

/// Collects field errors so a client sees all of them at once.
#[derive(Debug, Default)]
pub struct Errors(pub Vec<FieldError>);

impl Errors {
    pub fn add(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.0.push(FieldError::new(field, message));
    }

    pub fn push(&mut self, error: FieldError) {
        self.0.push(error);
    }

    /// `Ok(())` when nothing was collected.
    ///
    /// # Errors
    /// A 422 problem listing every collected error.
    pub fn finish(self) -> Result<(), Problem> {
        if self.0.is_empty() { Ok(()) } else { Err(Problem::invalid_fields(self.0)) }
    }
}

/// Check a number is finite and within `(low, high]`-style bounds given as a closure.
pub fn check_number(
    errors: &mut Errors,
    field: &str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    rule: &str,
) {
    if !value.is_finite() || !ok(value) {
        errors.add(field, format!("{value} is not valid: {rule}"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        views: Vec<Inner>,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        frame: u32,
    }

    #[test]
    fn errors_are_named_by_json_pointer() {
        let e = parse_typed::<Outer>(&serde_json::json!({"views": [{"frame": 0}, {"frame": "x"}]}))
            .expect_err("type error");
        assert_eq!(e.errors[0].field, "/views/1/frame");
        let e = parse_typed::<Outer>(&serde_json::json!({"views": [{"frame": 0, "fram": 1}]}))
            .expect_err("unknown field");
        assert_eq!(e.errors[0].field, "/views/0/fram");
        assert!(e.errors[0].message.contains("unknown field"), "{:?}", e.errors);
        let e = parse_typed::<Outer>(&serde_json::json!({})).expect_err("missing");
        assert_eq!(e.errors[0].field, "/");
        assert!(e.errors[0].message.contains("views"));
    }

    #[test]
    fn rotations_need_exactly_one_spelling() {
        let both =
            RotationSpec { quaternion_wxyz: Some([1.0, 0.0, 0.0, 0.0]), ypr_deg: Some([0.0; 3]) };
        let err = to_pose([0.0; 3], &both, "/views/0/pose").expect_err("both");
        assert_eq!(err.field, "/views/0/pose/rotation");
        let zero = RotationSpec { quaternion_wxyz: Some([0.0; 4]), ypr_deg: None };
        let err = to_pose([0.0; 3], &zero, "/views/0/pose").expect_err("zero");
        assert_eq!(err.field, "/views/0/pose/rotation/quaternion_wxyz");
    }
}
