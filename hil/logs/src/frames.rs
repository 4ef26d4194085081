//! Frame conversions at import: the musls logs are ENU with FLU bodies; slung is NED with FRD bodies.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// ENU world to NED world: swap x and y, negate z. The same matrix turns FLU bodies into FRD.
fn enu_to_ned() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

fn flu_to_frd() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

/// A position or velocity in ENU, in NED.
pub fn position_enu_to_ned(enu: [f64; 3]) -> Vector3<f64> {
    Vector3::new(enu[1], enu[0], -enu[2])
}

/// Attitude given as ENU roll, pitch, yaw (ZYX Tait-Bryan, body FLU) as a quaternion rotating the FRD
/// body frame into NED.
pub fn attitude_enu_rpy_to_ned(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    let r_enu_flu = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    let r_ned_frd = enu_to_ned() * r_enu_flu * flu_to_frd();
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_ned_frd))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn up_is_minus_down_and_east_is_second() {
        assert_eq!(position_enu_to_ned([1.0, 2.0, 3.0]), Vector3::new(2.0, 1.0, -3.0));
    }

    #[test]
    fn facing_east_in_enu_is_yaw_ninety_degrees_in_ned() {
        // ENU yaw 0 faces east; NED yaw is measured from north towards east.
        let (roll, pitch, yaw) = attitude_enu_rpy_to_ned(0.0, 0.0, 0.0).euler_angles();
        assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12 && (yaw - FRAC_PI_2).abs() < 1e-12);
        let (_, _, yaw) = attitude_enu_rpy_to_ned(0.0, 0.0, FRAC_PI_2).euler_angles();
        assert!(yaw.abs() < 1e-12, "ENU yaw 90 deg faces north");
    }

    #[test]
    fn nose_up_in_flu_is_nose_up_in_frd() {
        // FLU pitch is positive nose-down; FRD pitch is positive nose-up: the signs flip.
        let q = attitude_enu_rpy_to_ned(0.0, 0.2, FRAC_PI_2);
        let (roll, pitch, yaw) = q.euler_angles();
        assert!(roll.abs() < 1e-12 && (pitch + 0.2).abs() < 1e-12 && yaw.abs() < 1e-12);
        // The body's forward axis points north and, with FLU pitch 0.2 (nose down), below the horizon.
        let forward = q * Vector3::x();
        assert!(forward.z > 0.0, "nose below the horizon is +z (down) in NED");
    }
}
