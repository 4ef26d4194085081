//! COMMAND_LONG and COMMAND_ACK.

use mavlink::dialects::common::{COMMAND_ACK_DATA, COMMAND_LONG_DATA, MavCmd, MavResult};
use num_traits::FromPrimitive;

use super::MapError;
use crate::msg::{VehicleCommand, VehicleCommandAck};

/// COMMAND_LONG for a vehicle command. MAVLink carries param5 and param6 as f32.
pub fn command_to_mavlink(command: &VehicleCommand) -> Result<COMMAND_LONG_DATA, MapError> {
    Ok(COMMAND_LONG_DATA {
        param1: command.param1,
        param2: command.param2,
        param3: command.param3,
        param4: command.param4,
        param5: command.param5 as f32,
        param6: command.param6 as f32,
        param7: command.param7,
        command: MavCmd::from_u32(command.command).ok_or(MapError::UnknownCommand(command.command))?,
        target_system: command.target_system,
        target_component: command.target_component,
        confirmation: command.confirmation,
    })
}

/// The vehicle command a COMMAND_LONG carries; the source ids come from the frame header.
pub fn command_from_mavlink(
    message: &COMMAND_LONG_DATA,
    source_system: u8,
    source_component: u8,
    timestamp_us: u64,
) -> VehicleCommand {
    VehicleCommand {
        timestamp: timestamp_us,
        param1: message.param1,
        param2: message.param2,
        param3: message.param3,
        param4: message.param4,
        param5: f64::from(message.param5),
        param6: f64::from(message.param6),
        param7: message.param7,
        command: message.command as u32,
        target_system: message.target_system,
        target_component: message.target_component,
        source_system,
        source_component: u16::from(source_component),
        confirmation: message.confirmation,
        from_external: true,
    }
}

/// COMMAND_ACK for an ack. VEHICLE_CMD_RESULT_* and MAV_RESULT share their values.
pub fn command_ack_to_mavlink(ack: &VehicleCommandAck) -> Result<COMMAND_ACK_DATA, MapError> {
    Ok(COMMAND_ACK_DATA {
        command: MavCmd::from_u32(ack.command).ok_or(MapError::UnknownCommand(ack.command))?,
        result: MavResult::from_u8(ack.result).unwrap_or(MavResult::MAV_RESULT_FAILED),
        #[cfg(feature = "std")]
        progress: ack.result_param1,
        #[cfg(feature = "std")]
        result_param2: ack.result_param2,
        #[cfg(feature = "std")]
        target_system: ack.target_system,
        #[cfg(feature = "std")]
        target_component: ack.target_component as u8,
    })
}

// Without std the extension fields are absent and the update fills them.
#[allow(clippy::needless_update)]
pub fn command_ack_from_mavlink(message: &COMMAND_ACK_DATA, timestamp_us: u64) -> VehicleCommandAck {
    VehicleCommandAck {
        timestamp: timestamp_us,
        command: message.command as u32,
        result: message.result as u8,
        #[cfg(feature = "std")]
        result_param1: message.progress,
        #[cfg(feature = "std")]
        result_param2: message.result_param2,
        #[cfg(feature = "std")]
        target_system: message.target_system,
        #[cfg(feature = "std")]
        target_component: u16::from(message.target_component),
        from_external: true,
        ..VehicleCommandAck::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_mode_to_offboard_carries_main_mode_in_param2() {
        let command = VehicleCommand {
            command: u32::from(VehicleCommand::VEHICLE_CMD_DO_SET_MODE),
            param1: 1.0,
            param2: 6.0,
            target_system: 3,
            target_component: 1,
            confirmation: 1,
            ..Default::default()
        };
        let message = command_to_mavlink(&command).unwrap();
        assert_eq!(message.command, MavCmd::MAV_CMD_DO_SET_MODE);
        assert_eq!((message.param1, message.param2, message.target_system), (1.0, 6.0, 3));
        let back = command_from_mavlink(&message, 245, 191, 9);
        assert_eq!((back.command, back.param2, back.confirmation), (176, 6.0, 1));
        assert_eq!(
            (back.source_system, back.source_component, back.from_external),
            (245, 191, true)
        );
    }

    #[test]
    fn command_outside_the_common_dialect_is_refused() {
        let command = VehicleCommand {
            command: 60_000,
            ..Default::default()
        };
        assert_eq!(command_to_mavlink(&command), Err(MapError::UnknownCommand(60_000)));
    }

    #[test]
    fn ack_result_values_are_shared() {
        for result in 0..=6u8 {
            let ack = VehicleCommandAck {
                command: 400,
                result,
                result_param1: 50,
                ..Default::default()
            };
            let message = command_ack_to_mavlink(&ack).unwrap();
            assert_eq!(message.result as u8, result);
            let back = command_ack_from_mavlink(&message, 1);
            assert_eq!((back.command, back.result, back.result_param1), (400, result, 50));
        }
    }
}
