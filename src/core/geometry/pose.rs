//! Rigid poses `world_from_sensor` and the two rotation spellings of the API
//! (`quaternion_wxyz` and `ypr_deg` with `R = Rz(yaw) · Rx(pitch) · Ry(roll)`).

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform taking points in the sensor frame to the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub world_from_sensor: Isometry3<f64>,
}

/// Why a pose given by a client cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("a coordinate is not a finite number")]
    NotFinite,
    #[error("the quaternion has length {0:.3e}; it must be non-zero (it is normalised)")]
    DegenerateQuaternion(f64),
    #[error("give exactly one of quaternion_wxyz or ypr_deg")]
    RotationSpelling,
}

impl Pose {
    pub fn identity() -> Self {
        Self { world_from_sensor: Isometry3::identity() }
    }

    /// Pose from a position and a rotation matrix `world_from_sensor`.
    pub fn new(position_m: Vector3<f64>, rotation: Rotation3<f64>) -> Self {
        Self {
            world_from_sensor: Isometry3::from_parts(
                Translation3::from(position_m),
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
        }
    }

    /// Pose from a position and yaw, pitch, roll in degrees: `R = Rz(yaw) · Rx(pitch) · Ry(roll)`.
    ///
    /// # Errors
    /// [`PoseError::NotFinite`] when any number is NaN or infinite.
    pub fn from_ypr_deg(position_m: [f64; 3], ypr_deg: [f64; 3]) -> Result<Self, PoseError> {
        if position_m.iter().chain(ypr_deg.iter()).any(|v| !v.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        Ok(Self::new(Vector3::from(position_m), rotation_from_ypr_deg(ypr_deg)))
    }

    /// Pose from a position and a quaternion `[w, x, y, z]` (normalised here).
    ///
    /// # Errors
    /// [`PoseError::NotFinite`] for NaN or infinite numbers, [`PoseError::DegenerateQuaternion`]
    /// for a quaternion of (almost) zero length.
    pub fn from_quaternion_wxyz(position_m: [f64; 3], wxyz: [f64; 4]) -> Result<Self, PoseError> {
        if position_m.iter().chain(wxyz.iter()).any(|v| !v.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        let q = nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
        let norm = q.norm();
        if norm < 1e-9 {
            return Err(PoseError::DegenerateQuaternion(norm));
        }
        Ok(Self {
            world_from_sensor: Isometry3::from_parts(
                Translation3::from(Vector3::from(position_m)),
                UnitQuaternion::from_quaternion(q),
            ),
        })
    }

    pub fn position_m(&self) -> Vector3<f64> {
        self.world_from_sensor.translation.vector
    }

    pub fn rotation(&self) -> Rotation3<f64> {
        self.world_from_sensor.rotation.to_rotation_matrix()
    }

    /// `p_in_world = world_from_sensor · p_in_sensor`.
    pub fn to_world(&self, p_in_sensor: &Point3<f64>) -> Point3<f64> {
        self.world_from_sensor * p_in_sensor
    }

    /// `p_in_sensor = sensor_from_world · p_in_world`.
    pub fn to_sensor(&self, p_in_world: &Point3<f64>) -> Point3<f64> {
        self.world_from_sensor.inverse_transform_point(p_in_world)
    }
}

/// `R = Rz(yaw) · Rx(pitch) · Ry(roll)`, angles in degrees.
pub fn rotation_from_ypr_deg(ypr_deg: [f64; 3]) -> Rotation3<f64> {
    let [yaw, pitch, roll] = ypr_deg.map(f64::to_radians);
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), roll)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ypr_composes_in_the_documented_order() {
        // Pitch up 90° turns the boresight +y into +z; a yaw of 90° then has no effect on it,
        // whereas the opposite order would move it to -x.
        let r = rotation_from_ypr_deg([90.0, 90.0, 0.0]);
        let v = r * Vector3::y();
        assert!((v - Vector3::z()).norm() < 1e-12, "{v}");
        let yaw_only = rotation_from_ypr_deg([90.0, 0.0, 0.0]) * Vector3::y();
        assert!((yaw_only + Vector3::x()).norm() < 1e-12, "{yaw_only}");
    }

    #[test]
    fn quaternion_and_ypr_agree_and_round_trip() {
        let p = Pose::from_ypr_deg([1.0, 2.0, 3.0], [30.0, -10.0, 5.0]).expect("finite");
        let q = p.world_from_sensor.rotation.into_inner();
        let p2 = Pose::from_quaternion_wxyz([1.0, 2.0, 3.0], [q.w, q.i, q.j, q.k]).expect("unit");
        let x = Point3::new(0.3, -0.2, 1.5);
        assert!((p.to_world(&x) - p2.to_world(&x)).norm() < 1e-12);
        assert!((p.to_sensor(&p.to_world(&x)) - x).norm() < 1e-12);
    }

    #[test]
    fn degenerate_quaternion_is_refused() {
        assert!(matches!(
            Pose::from_quaternion_wxyz([0.0; 3], [0.0; 4]),
            Err(PoseError::DegenerateQuaternion(_))
        ));
        assert_eq!(Pose::from_ypr_deg([f64::NAN, 0.0, 0.0], [0.0; 3]), Err(PoseError::NotFinite));
    }
}
