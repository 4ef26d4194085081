//! SET_POSITION_TARGET_LOCAL_NED: the offboard setpoint and the control mode its type_mask implies.

use mavlink::dialects::common::{MavFrame, PositionTargetTypemask as Mask, SET_POSITION_TARGET_LOCAL_NED_DATA};

use super::{MapError, boot_ms};
use crate::msg::{OffboardControlMode, TrajectorySetpoint};

const POSITION_BITS: [Mask; 3] = [
    Mask::POSITION_TARGET_TYPEMASK_X_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_Y_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
];
const VELOCITY_BITS: [Mask; 3] = [
    Mask::POSITION_TARGET_TYPEMASK_VX_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_VY_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
];
const ACCELERATION_BITS: [Mask; 3] = [
    Mask::POSITION_TARGET_TYPEMASK_AX_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_AY_IGNORE,
    Mask::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
];

/// Sets the ignore bit of every axis that is NaN or whose control the mode turns off.
fn ignore_bits(values: [f32; 3], controlled: bool, bits: [Mask; 3]) -> Mask {
    values
        .iter()
        .zip(bits)
        .filter(|(v, _)| !controlled || v.is_nan())
        .fold(Mask::empty(), |mask, (_, bit)| mask | bit)
}

/// The SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) that commands this setpoint.
///
/// The mode names the highest-order quantity controlled; as in PX4's offboard mode, finite
/// lower-order fields ride along as feed-forward (position control uses the velocity and
/// acceleration given, velocity control the acceleration). NaN fields, and fields of an order
/// above the mode's, are marked ignored. Dropping the feed-forward would leave position control
/// alone, lagging a moving setpoint by 1 / MPC_XY_P (about a second).
pub fn setpoint_to_mavlink(
    setpoint: &TrajectorySetpoint,
    mode: &OffboardControlMode,
    target_system: u8,
    target_component: u8,
) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
    let velocity_used = mode.position || mode.velocity;
    let acceleration_used = velocity_used || mode.acceleration;
    let mut type_mask = ignore_bits(setpoint.position, mode.position, POSITION_BITS)
        | ignore_bits(setpoint.velocity, velocity_used, VELOCITY_BITS)
        | ignore_bits(setpoint.acceleration, acceleration_used, ACCELERATION_BITS);
    if setpoint.yaw.is_nan() {
        type_mask |= Mask::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
    }
    if setpoint.yawspeed.is_nan() {
        type_mask |= Mask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    }
    let [x, y, z] = setpoint.position;
    let [vx, vy, vz] = setpoint.velocity;
    let [afx, afy, afz] = setpoint.acceleration;
    SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: boot_ms(setpoint.timestamp),
        x,
        y,
        z,
        vx,
        vy,
        vz,
        afx,
        afy,
        afz,
        yaw: setpoint.yaw,
        yaw_rate: setpoint.yawspeed,
        type_mask,
        target_system,
        target_component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

fn unless_ignored(values: [f32; 3], mask: Mask, bits: [Mask; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| if mask.contains(bits[i]) { f32::NAN } else { values[i] })
}

/// Rotates a body-frame (yaw only, as PX4 does for MAV_FRAME_BODY_NED) vector into NED.
fn yaw_to_ned([x, y, z]: [f32; 3], yaw_rad: f32) -> [f32; 3] {
    let (sin, cos) = (libm::sinf(yaw_rad), libm::cosf(yaw_rad));
    [cos * x - sin * y, sin * x + cos * y, z]
}

/// The setpoint and control mode PX4 takes from a SET_POSITION_TARGET_LOCAL_NED.
///
/// Ignored fields become NaN ("not controlled"). In MAV_FRAME_BODY_NED (8), positions are local NED
/// and velocities and accelerations are turned from the body's heading, so the current yaw is needed.
/// A force setpoint (bit 9) is not acceleration, so it is ignored, as PX4 does for multicopters.
pub fn setpoint_from_mavlink(
    message: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    current_yaw_rad: f32,
    timestamp_us: u64,
) -> Result<(TrajectorySetpoint, OffboardControlMode), MapError> {
    #[allow(deprecated)] // PX4 still takes MAV_FRAME_BODY_NED, which MAVLink has deprecated.
    let body = match message.coordinate_frame {
        MavFrame::MAV_FRAME_LOCAL_NED => false,
        MavFrame::MAV_FRAME_BODY_NED => true,
        other => return Err(MapError::UnsupportedFrame(other as u8)),
    };
    let mask = message.type_mask;
    let position = unless_ignored([message.x, message.y, message.z], mask, POSITION_BITS);
    let mut velocity = unless_ignored([message.vx, message.vy, message.vz], mask, VELOCITY_BITS);
    let mut acceleration = if mask.contains(Mask::POSITION_TARGET_TYPEMASK_FORCE_SET) {
        [f32::NAN; 3]
    } else {
        unless_ignored([message.afx, message.afy, message.afz], mask, ACCELERATION_BITS)
    };
    if body {
        velocity = yaw_to_ned(velocity, current_yaw_rad);
        acceleration = yaw_to_ned(acceleration, current_yaw_rad);
    }
    let controls = |v: &[f32; 3]| v.iter().any(|x| !x.is_nan());
    let mode = OffboardControlMode {
        timestamp: timestamp_us,
        position: controls(&position),
        velocity: controls(&velocity),
        acceleration: controls(&acceleration),
        ..OffboardControlMode::default()
    };
    let ignored = |bit: Mask, value: f32| if mask.contains(bit) { f32::NAN } else { value };
    let setpoint = TrajectorySetpoint {
        timestamp: timestamp_us,
        position,
        velocity,
        acceleration,
        jerk: [f32::NAN; 3],
        yaw: ignored(Mask::POSITION_TARGET_TYPEMASK_YAW_IGNORE, message.yaw),
        yawspeed: ignored(Mask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, message.yaw_rate),
    };
    Ok((setpoint, mode))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn position_only() -> OffboardControlMode {
        OffboardControlMode {
            position: true,
            ..Default::default()
        }
    }

    #[test]
    fn position_and_yaw_setpoint_has_px4s_type_mask_2552() {
        let setpoint = TrajectorySetpoint {
            position: [1.0, 2.0, -3.0],
            velocity: [f32::NAN; 3],
            acceleration: [f32::NAN; 3],
            yaw: 0.5,
            yawspeed: f32::NAN,
            ..Default::default()
        };
        let message = setpoint_to_mavlink(&setpoint, &position_only(), 1, 1);
        assert_eq!(message.type_mask.bits(), 2552);
        let (back, mode) = setpoint_from_mavlink(&message, 0.0, 0).unwrap();
        assert_eq!((back.position, back.yaw), (setpoint.position, 0.5));
        assert!(back.velocity.iter().all(|v| v.is_nan()) && back.yawspeed.is_nan());
        assert!(mode.position && !mode.velocity && !mode.acceleration);
    }

    #[test]
    fn position_control_carries_finite_velocity_and_acceleration_as_feed_forward() {
        let setpoint = TrajectorySetpoint {
            position: [1.0, 2.0, -3.0],
            velocity: [0.5, f32::NAN, 0.0],
            acceleration: [0.1, 0.2, 0.3],
            yaw: 0.5,
            yawspeed: 0.1,
            ..Default::default()
        };
        let message = setpoint_to_mavlink(&setpoint, &position_only(), 1, 1);
        assert!(!message.type_mask.contains(Mask::POSITION_TARGET_TYPEMASK_VX_IGNORE));
        assert!(message.type_mask.contains(Mask::POSITION_TARGET_TYPEMASK_VY_IGNORE));
        let (back, mode) = setpoint_from_mavlink(&message, 0.0, 0).unwrap();
        assert_eq!(back.velocity[0], 0.5);
        assert!(back.velocity[1].is_nan());
        assert_eq!(back.acceleration, [0.1, 0.2, 0.3]);
        assert!(mode.position && mode.velocity && mode.acceleration);
        // Velocity control: a finite position is not flown, the acceleration is feed-forward.
        let velocity_only = OffboardControlMode {
            velocity: true,
            ..Default::default()
        };
        let (back, _) = setpoint_from_mavlink(&setpoint_to_mavlink(&setpoint, &velocity_only, 1, 1), 0.0, 0).unwrap();
        assert!(back.position.iter().all(|p| p.is_nan()));
        assert_eq!(back.acceleration, [0.1, 0.2, 0.3]);
    }

    #[test]
    fn velocity_in_body_frame_is_turned_by_heading() {
        let mut message = setpoint_to_mavlink(
            &TrajectorySetpoint {
                velocity: [1.0, 0.0, -0.5],
                position: [f32::NAN; 3],
                ..Default::default()
            },
            &OffboardControlMode {
                velocity: true,
                ..Default::default()
            },
            1,
            1,
        );
        #[allow(deprecated)]
        {
            message.coordinate_frame = MavFrame::MAV_FRAME_BODY_NED;
        }
        let (setpoint, mode) = setpoint_from_mavlink(&message, core::f32::consts::FRAC_PI_2, 0).unwrap();
        // Facing east, forward is east.
        assert!(setpoint.velocity[0].abs() < 1e-6 && (setpoint.velocity[1] - 1.0).abs() < 1e-6);
        assert_eq!(setpoint.velocity[2], -0.5);
        assert!(mode.velocity && !mode.position);
    }

    #[test]
    fn other_frames_are_refused() {
        let mut message = setpoint_to_mavlink(&TrajectorySetpoint::default(), &position_only(), 1, 1);
        message.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL;
        assert_eq!(
            setpoint_from_mavlink(&message, 0.0, 0),
            Err(MapError::UnsupportedFrame(0))
        );
    }
}
