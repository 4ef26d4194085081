//! Reading a [`VehicleOdometry`] in the local NED frame, whichever frames it says it is in.
//!
//! PX4 v1.14 and later send MAVLink ODOMETRY with the EKF's NED velocity (child frame
//! MAV_FRAME_LOCAL_NED); earlier versions rotated it into the body (MAV_FRAME_BODY_FRD). A
//! companion computer meets both, so the rotation lives here, once.

use crate::msg::VehicleOdometry;

impl VehicleOdometry {
    /// The position in the autopilot's local NED frame: `None` for a world FRD pose (arbitrary
    /// heading), an unknown frame or a component that is not finite.
    pub fn position_ned(&self) -> Option<[f32; 3]> {
        (self.pose_frame == Self::POSE_FRAME_NED && self.position.iter().all(|v| v.is_finite()))
            .then_some(self.position)
    }

    /// The attitude (body FRD to NED, w x y z) when every component is finite.
    pub fn attitude(&self) -> Option<[f32; 4]> {
        self.q.iter().all(|v| v.is_finite()).then_some(self.q)
    }

    /// The velocity in the local NED frame: as sent when it is NED, rotated by the attitude when it
    /// is body FRD; `None` for a world FRD or unknown frame, or anything not finite.
    pub fn velocity_ned(&self) -> Option<[f32; 3]> {
        if !self.velocity.iter().all(|v| v.is_finite()) {
            return None;
        }
        match self.velocity_frame {
            Self::VELOCITY_FRAME_NED => Some(self.velocity),
            Self::VELOCITY_FRAME_BODY_FRD => self.attitude().map(|q| rotate(&q, &self.velocity)),
            _ => None,
        }
    }
}

/// `v` rotated by the unit quaternion `q` (w x y z): `q v q*`, as v + 2 w (u x v) + 2 u x (u x v).
fn rotate(q: &[f32; 4], v: &[f32; 3]) -> [f32; 3] {
    let [w, x, y, z] = *q;
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let u = [x, y, z];
    let t = cross(u, *v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odometry(velocity_frame: u8, q: [f32; 4], velocity: [f32; 3]) -> VehicleOdometry {
        VehicleOdometry {
            pose_frame: VehicleOdometry::POSE_FRAME_NED,
            position: [1.0, 2.0, -3.0],
            q,
            velocity_frame,
            velocity,
            ..VehicleOdometry::default()
        }
    }

    #[test]
    fn body_velocity_is_rotated_into_ned() {
        // Yawed 90 degrees (nose east): forward in the body is east in NED.
        let h = core::f32::consts::FRAC_1_SQRT_2;
        let yawed = [h, 0.0, 0.0, h];
        let o = odometry(VehicleOdometry::VELOCITY_FRAME_BODY_FRD, yawed, [2.0, 0.0, 0.5]);
        let v = o.velocity_ned().expect("body FRD velocity with an attitude");
        for (got, want) in v.iter().zip([0.0, 2.0, 0.5]) {
            assert!((got - want).abs() < 1e-6, "{v:?}");
        }
        // Pitched up 90 degrees: forward in the body is up (-z) in NED.
        let pitched = [h, 0.0, h, 0.0];
        let o = odometry(VehicleOdometry::VELOCITY_FRAME_BODY_FRD, pitched, [1.0, 0.0, 0.0]);
        let v = o.velocity_ned().expect("rotated");
        for (got, want) in v.iter().zip([0.0, 0.0, -1.0]) {
            assert!((got - want).abs() < 1e-6, "{v:?}");
        }
    }

    #[test]
    fn ned_velocity_is_taken_as_sent_and_other_frames_are_refused() {
        let level = [1.0, 0.0, 0.0, 0.0];
        let o = odometry(
            VehicleOdometry::VELOCITY_FRAME_NED,
            [0.7, 0.7, 0.0, 0.0],
            [1.0, 2.0, 3.0],
        );
        assert_eq!(o.velocity_ned(), Some([1.0, 2.0, 3.0]));
        assert_eq!(o.position_ned(), Some([1.0, 2.0, -3.0]));
        for frame in [
            VehicleOdometry::VELOCITY_FRAME_FRD,
            VehicleOdometry::VELOCITY_FRAME_UNKNOWN,
        ] {
            assert_eq!(odometry(frame, level, [1.0, 0.0, 0.0]).velocity_ned(), None);
        }
        let no_attitude = odometry(VehicleOdometry::VELOCITY_FRAME_BODY_FRD, [f32::NAN; 4], [1.0, 0.0, 0.0]);
        assert_eq!(no_attitude.velocity_ned(), None);
        assert_eq!(no_attitude.attitude(), None);
        let nan_velocity = odometry(VehicleOdometry::VELOCITY_FRAME_NED, level, [f32::NAN, 0.0, 0.0]);
        assert_eq!(nan_velocity.velocity_ned(), None);
        let frd_pose = VehicleOdometry {
            pose_frame: VehicleOdometry::POSE_FRAME_FRD,
            ..odometry(VehicleOdometry::VELOCITY_FRAME_NED, level, [0.0; 3])
        };
        assert_eq!(frd_pose.position_ned(), None);
    }
}
