//! MAVLink common counterparts of the proto messages, both ways.
//!
//! PX4 publishes its uORB topics over MAVLink as these messages; the functions here do the same
//! mapping, so the daemon and the emulated autopilot both speak it, and the mapping is written once.
//! Fields that MAVLink carries in its frame header (system and component id) or that one side does
//! not have are passed in explicitly.

mod battery;
mod command;
mod mode;
mod setpoint;
mod state;
mod status;

pub use battery::{battery_status_from_mavlink, battery_status_to_mavlink};
pub use command::{command_ack_from_mavlink, command_ack_to_mavlink, command_from_mavlink, command_to_mavlink};
pub use mode::{Px4Mode, main_mode, nav_state_from_px4_mode, px4_mode_from_nav_state, sub_mode};
pub use setpoint::{setpoint_from_mavlink, setpoint_to_mavlink};
pub use state::{
    attitude_from_mavlink, attitude_to_mavlink, local_position_from_mavlink, local_position_to_mavlink,
    odometry_from_mavlink, odometry_to_mavlink,
};
pub use status::{
    extended_sys_state_from_land_detected, heartbeat_from_status, land_detected_from_extended_sys_state,
    status_from_heartbeat,
};

use core::fmt;

/// A MAVLink message that has no proto counterpart for the values it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MapError {
    /// The command id is not in MAVLink's common dialect, so it cannot be sent as COMMAND_LONG.
    UnknownCommand(u32),
    /// HEARTBEAT without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: PX4's mode cannot be decoded.
    NoCustomMode,
    /// The custom mode word is not a PX4 mode.
    UnknownPx4Mode { main: u8, sub: u8 },
    /// SET_POSITION_TARGET_LOCAL_NED in a frame PX4 does not take (it takes 1 and 8).
    UnsupportedFrame(u8),
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnknownCommand(id) => write!(f, "command {id} is not in MAVLink's common dialect"),
            Self::NoCustomMode => write!(f, "HEARTBEAT base_mode lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"),
            Self::UnknownPx4Mode { main, sub } => write!(f, "custom mode main {main} sub {sub} is not a PX4 mode"),
            Self::UnsupportedFrame(frame) => {
                write!(
                    f,
                    "SET_POSITION_TARGET_LOCAL_NED frame {frame}: PX4 takes MAV_FRAME_LOCAL_NED (1) or MAV_FRAME_BODY_NED (8)"
                )
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for MapError {}

/// MAVLink's `time_boot_ms` from a microsecond timestamp (wraps after 49.7 days, as on PX4).
fn boot_ms(timestamp_us: u64) -> u32 {
    (timestamp_us / 1000) as u32
}

/// A microsecond timestamp from MAVLink's `time_boot_ms`.
fn boot_us(time_boot_ms: u32) -> u64 {
    u64::from(time_boot_ms) * 1000
}
