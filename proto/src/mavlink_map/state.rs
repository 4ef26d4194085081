//! LOCAL_POSITION_NED, ATTITUDE_QUATERNION and ODOMETRY: the vehicle's estimated state.

#[cfg(feature = "std")]
use mavlink::dialects::common::MavEstimatorType;
use mavlink::dialects::common::{ATTITUDE_QUATERNION_DATA, LOCAL_POSITION_NED_DATA, MavFrame, ODOMETRY_DATA};

use super::{boot_ms, boot_us};
use crate::msg::{VehicleAttitude, VehicleLocalPosition, VehicleOdometry as Odo};

/// Indices of the diagonal in MAVLink's row-major upper-triangular 6x6 covariance.
const COVARIANCE_DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];

pub fn local_position_to_mavlink(position: &VehicleLocalPosition) -> LOCAL_POSITION_NED_DATA {
    LOCAL_POSITION_NED_DATA {
        time_boot_ms: boot_ms(position.timestamp),
        x: position.x,
        y: position.y,
        z: position.z,
        vx: position.vx,
        vy: position.vy,
        vz: position.vz,
    }
}

/// The local position a LOCAL_POSITION_NED tells; PX4 only streams it when valid, so the valid flags are set.
pub fn local_position_from_mavlink(message: &LOCAL_POSITION_NED_DATA) -> VehicleLocalPosition {
    let xy_valid = message.x.is_finite() && message.y.is_finite();
    let v_xy_valid = message.vx.is_finite() && message.vy.is_finite();
    VehicleLocalPosition {
        timestamp: boot_us(message.time_boot_ms),
        timestamp_sample: boot_us(message.time_boot_ms),
        xy_valid,
        z_valid: message.z.is_finite(),
        v_xy_valid,
        v_z_valid: message.vz.is_finite(),
        x: message.x,
        y: message.y,
        z: message.z,
        vx: message.vx,
        vy: message.vy,
        vz: message.vz,
        // LOCAL_POSITION_NED carries no heading: unknown (PX4's NaN), not north, or a reader that
        // takes the heading when it is finite would turn every drone to yaw 0.
        heading: f32::NAN,
        ..VehicleLocalPosition::default()
    }
}

/// ATTITUDE_QUATERNION carries the body rates beside the attitude; PX4 takes them from
/// `vehicle_angular_velocity`, so they are passed in (rad/s, FRD body).
pub fn attitude_to_mavlink(attitude: &VehicleAttitude, body_rates: [f32; 3]) -> ATTITUDE_QUATERNION_DATA {
    ATTITUDE_QUATERNION_DATA {
        time_boot_ms: boot_ms(attitude.timestamp),
        q1: attitude.q[0],
        q2: attitude.q[1],
        q3: attitude.q[2],
        q4: attitude.q[3],
        rollspeed: body_rates[0],
        pitchspeed: body_rates[1],
        yawspeed: body_rates[2],
        // repr_offset_q (an extension) stays zero: no representation offset.
        ..ATTITUDE_QUATERNION_DATA::DEFAULT
    }
}

/// The attitude and the body rates (rad/s, FRD) an ATTITUDE_QUATERNION tells.
pub fn attitude_from_mavlink(message: &ATTITUDE_QUATERNION_DATA) -> (VehicleAttitude, [f32; 3]) {
    let attitude = VehicleAttitude {
        timestamp: boot_us(message.time_boot_ms),
        timestamp_sample: boot_us(message.time_boot_ms),
        q: [message.q1, message.q2, message.q3, message.q4],
        ..VehicleAttitude::default()
    };
    (attitude, [message.rollspeed, message.pitchspeed, message.yawspeed])
}

fn pose_frame_to_mavlink(frame: u8) -> MavFrame {
    match frame {
        Odo::POSE_FRAME_FRD => MavFrame::MAV_FRAME_LOCAL_FRD,
        _ => MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

fn velocity_frame_to_mavlink(frame: u8) -> MavFrame {
    match frame {
        Odo::VELOCITY_FRAME_NED => MavFrame::MAV_FRAME_LOCAL_NED,
        Odo::VELOCITY_FRAME_FRD => MavFrame::MAV_FRAME_LOCAL_FRD,
        _ => MavFrame::MAV_FRAME_BODY_FRD,
    }
}

fn diagonal_to_covariance(position: [f32; 3], rotation: [f32; 3]) -> [f32; 21] {
    let mut covariance = [0.0; 21];
    for (i, value) in position.iter().chain(rotation.iter()).enumerate() {
        covariance[COVARIANCE_DIAGONAL[i]] = *value;
    }
    covariance
}

/// ODOMETRY as PX4 streams it: velocity in the frame `velocity_frame` names, variances on the
/// covariance diagonals (angular-rate variance unknown: NaN).
pub fn odometry_to_mavlink(odometry: &Odo) -> ODOMETRY_DATA {
    let [x, y, z] = odometry.position;
    let [vx, vy, vz] = odometry.velocity;
    let [rollspeed, pitchspeed, yawspeed] = odometry.angular_velocity;
    ODOMETRY_DATA {
        time_usec: odometry.timestamp_sample,
        x,
        y,
        z,
        q: odometry.q,
        vx,
        vy,
        vz,
        rollspeed,
        pitchspeed,
        yawspeed,
        pose_covariance: diagonal_to_covariance(odometry.position_variance, odometry.orientation_variance),
        velocity_covariance: diagonal_to_covariance(odometry.velocity_variance, [f32::NAN; 3]),
        frame_id: pose_frame_to_mavlink(odometry.pose_frame),
        child_frame_id: velocity_frame_to_mavlink(odometry.velocity_frame),
        #[cfg(feature = "std")]
        reset_counter: odometry.reset_counter,
        #[cfg(feature = "std")]
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT,
        #[cfg(feature = "std")]
        quality: odometry.quality,
    }
}

/// The odometry an ODOMETRY tells; `timestamp_us` is when it arrived.
// Without std the extension fields are absent and the update fills them.
#[allow(clippy::needless_update)]
pub fn odometry_from_mavlink(message: &ODOMETRY_DATA, timestamp_us: u64) -> Odo {
    let diagonal = |covariance: &[f32; 21], first: usize| [0, 1, 2].map(|i| covariance[COVARIANCE_DIAGONAL[first + i]]);
    Odo {
        timestamp: timestamp_us,
        timestamp_sample: message.time_usec,
        pose_frame: match message.frame_id {
            MavFrame::MAV_FRAME_LOCAL_FRD => Odo::POSE_FRAME_FRD,
            MavFrame::MAV_FRAME_LOCAL_NED => Odo::POSE_FRAME_NED,
            _ => Odo::POSE_FRAME_UNKNOWN,
        },
        position: [message.x, message.y, message.z],
        q: message.q,
        velocity_frame: match message.child_frame_id {
            MavFrame::MAV_FRAME_LOCAL_NED => Odo::VELOCITY_FRAME_NED,
            MavFrame::MAV_FRAME_LOCAL_FRD => Odo::VELOCITY_FRAME_FRD,
            MavFrame::MAV_FRAME_BODY_FRD => Odo::VELOCITY_FRAME_BODY_FRD,
            _ => Odo::VELOCITY_FRAME_UNKNOWN,
        },
        velocity: [message.vx, message.vy, message.vz],
        angular_velocity: [message.rollspeed, message.pitchspeed, message.yawspeed],
        position_variance: diagonal(&message.pose_covariance, 0),
        orientation_variance: diagonal(&message.pose_covariance, 3),
        velocity_variance: diagonal(&message.velocity_covariance, 0),
        #[cfg(feature = "std")]
        reset_counter: message.reset_counter,
        #[cfg(feature = "std")]
        quality: message.quality,
        ..Odo::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odometry_round_trips_through_mavlink() {
        let odometry = Odo {
            timestamp: 7_000,
            timestamp_sample: 6_500,
            pose_frame: Odo::POSE_FRAME_NED,
            position: [1.0, -2.0, -3.0],
            q: [0.9, 0.1, -0.2, 0.3],
            velocity_frame: Odo::VELOCITY_FRAME_NED,
            velocity: [0.5, 0.25, -0.125],
            angular_velocity: [0.01, 0.02, 0.03],
            position_variance: [0.1, 0.2, 0.3],
            orientation_variance: [0.01, 0.02, 0.03],
            velocity_variance: [0.4, 0.5, 0.6],
            reset_counter: 3,
            quality: 90,
        };
        let message = odometry_to_mavlink(&odometry);
        assert_eq!(message.pose_covariance[COVARIANCE_DIAGONAL[2]], 0.3);
        assert!(message.velocity_covariance[COVARIANCE_DIAGONAL[3]].is_nan());
        assert_eq!(odometry_from_mavlink(&message, 7_000), odometry);
    }

    #[test]
    fn local_position_keeps_ned_values_and_millisecond_time() {
        let position = VehicleLocalPosition {
            timestamp: 12_345_678,
            x: 1.5,
            y: -0.5,
            z: -2.0,
            vx: 0.1,
            vy: 0.2,
            vz: -0.3,
            ..Default::default()
        };
        let message = local_position_to_mavlink(&position);
        assert_eq!(message.time_boot_ms, 12_345);
        let back = local_position_from_mavlink(&message);
        assert_eq!((back.x, back.y, back.z, back.vz), (1.5, -0.5, -2.0, -0.3));
        assert!(back.xy_valid && back.z_valid && back.v_xy_valid && back.v_z_valid);
        assert!(back.heading.is_nan(), "the message has no heading, so it is unknown");
    }

    #[test]
    fn attitude_quaternion_keeps_w_first() {
        let attitude = VehicleAttitude {
            timestamp: 2_000,
            q: [0.7, 0.0, 0.7, 0.1],
            ..Default::default()
        };
        let message = attitude_to_mavlink(&attitude, [0.1, 0.2, 0.3]);
        assert_eq!((message.q1, message.q3, message.yawspeed), (0.7, 0.7, 0.3));
        let (back, rates) = attitude_from_mavlink(&message);
        assert_eq!((back.q, rates), (attitude.q, [0.1, 0.2, 0.3]));
    }
}
