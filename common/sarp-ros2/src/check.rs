//! What a receiver checks in a pose before it believes it: every number finite, the quaternion
//! of unit length (within [`UNIT_TOLERANCE`]), so that a NaN or a scaled rotation from a robot
//! is refused with a reason instead of moving the robot on sarp's map.

use crate::msg::geometry_msgs::{Pose, Quaternion};
use thiserror::Error;

/// How far a quaternion's norm may be from 1: float32 rounding on the sender's side passes,
/// an unnormalised or zero quaternion does not.
pub const UNIT_TOLERANCE: f64 = 1e-3;

/// Why a pose is refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PoseError {
    #[error("{field} is {value} (not finite)")]
    NotFinite { field: &'static str, value: f64 },
    #[error("orientation has norm {norm:.6}, not 1 (within {UNIT_TOLERANCE})")]
    NotUnit { norm: f64 },
}

/// Checks a quaternion: finite, unit length.
pub fn quaternion(q: &Quaternion) -> Result<(), PoseError> {
    for (field, value) in [
        ("orientation.x", q.x),
        ("orientation.y", q.y),
        ("orientation.z", q.z),
        ("orientation.w", q.w),
    ] {
        if !value.is_finite() {
            return Err(PoseError::NotFinite { field, value });
        }
    }
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(PoseError::NotUnit { norm });
    }
    Ok(())
}

/// Checks a pose: a finite position and a unit quaternion.
pub fn pose(p: &Pose) -> Result<(), PoseError> {
    for (field, value) in [
        ("position.x", p.position.x),
        ("position.y", p.position.y),
        ("position.z", p.position.z),
    ] {
        if !value.is_finite() {
            return Err(PoseError::NotFinite { field, value });
        }
    }
    quaternion(&p.orientation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_and_unnormalised_poses_are_refused() {
        let ok = Pose::default();
        assert_eq!(pose(&ok), Ok(()));
        let mut nan = ok;
        nan.position.y = f64::NAN;
        assert!(matches!(
            pose(&nan),
            Err(PoseError::NotFinite {
                field: "position.y",
                ..
            })
        ));
        let mut scaled = ok;
        scaled.orientation.w = 2.0;
        assert!(matches!(pose(&scaled), Err(PoseError::NotUnit { .. })));
        let mut zero = ok;
        zero.orientation.w = 0.0;
        assert!(pose(&zero).is_err());
        let mut inf = ok;
        inf.orientation.z = f64::INFINITY;
        assert!(pose(&inf).is_err());
    }
}
