//! The spellings shared by manifests, synthetic scenes and their truth (SPEC §1, §3, §5): a
//! rotation in either of its two forms, a pose `world_from_sensor`, and the truth a scene was
//! rendered from. One definition each, used by the kinds' manifests and by the simulators.

use nalgebra::Rotation3;
use serde::{Deserialize, Serialize};

use crate::core::geometry::{Pose, PoseError};
use crate::problem::FieldError;

/// A rotation: exactly one of `quaternion_wxyz` (`[w, x, y, z]`, normalised on use) or
/// `ypr_deg` (`[yaw, pitch, roll]`, `R = Rz(yaw)·Rx(pitch)·Ry(roll)`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quaternion_wxyz: Option<[f64; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ypr_deg: Option<[f64; 3]>,
}

impl Default for RotationSpec {
    /// No rotation, spelled `ypr_deg: [0, 0, 0]`.
    fn default() -> Self {
        Self::from_ypr_deg([0.0; 3])
    }
}

impl RotationSpec {
    pub fn from_ypr_deg(ypr_deg: [f64; 3]) -> Self {
        Self { quaternion_wxyz: None, ypr_deg: Some(ypr_deg) }
    }

    pub fn from_quaternion_wxyz(quaternion_wxyz: [f64; 4]) -> Self {
        Self { quaternion_wxyz: Some(quaternion_wxyz), ypr_deg: None }
    }

    /// The pose with this rotation at `position_m`.
    ///
    /// # Errors
    /// Both or neither spelling given, non-finite numbers, a zero quaternion.
    pub fn pose_at(&self, position_m: [f64; 3]) -> Result<Pose, PoseError> {
        match (&self.quaternion_wxyz, &self.ypr_deg) {
            (Some(q), None) => Pose::from_quaternion_wxyz(position_m, *q),
            (None, Some(ypr)) => Pose::from_ypr_deg(position_m, *ypr),
            _ => Err(PoseError::RotationSpelling),
        }
    }

    /// The rotation matrix.
    ///
    /// # Errors
    /// As [`RotationSpec::pose_at`].
    pub fn rotation(&self) -> Result<Rotation3<f64>, PoseError> {
        Ok(self.pose_at([0.0; 3])?.rotation())
    }
}

/// A pose `world_from_sensor`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    pub position_m: [f64; 3],
    pub rotation: RotationSpec,
}

impl PoseSpec {
    /// The pose.
    ///
    /// # Errors
    /// As [`RotationSpec::pose_at`]; non-finite position.
    pub fn pose(&self) -> Result<Pose, PoseError> {
        self.rotation.pose_at(self.position_m)
    }

    /// The pose, or a field error at `pointer`.
    ///
    /// # Errors
    /// As [`PoseSpec::pose`], named by the field at fault.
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
    rotation.pose_at(position_m).map_err(|e| match e {
        PoseError::RotationSpelling => {
            FieldError::new(format!("{pointer}/rotation"), e.to_string())
        }
        PoseError::DegenerateQuaternion(_) => {
            FieldError::new(format!("{pointer}/rotation/quaternion_wxyz"), e.to_string())
        }
        PoseError::NotFinite => FieldError::new(pointer.to_owned(), e.to_string()),
    })
}

/// An axis-aligned box of the truth.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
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
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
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

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthObject {
    pub object: usize,
    #[serde(rename = "type")]
    pub kind: String,
    pub points: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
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
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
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

#[cfg(test)]
mod tests {
    use super::*;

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
