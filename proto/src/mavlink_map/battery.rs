//! BATTERY_STATUS.

use mavlink::dialects::common::{BATTERY_STATUS_DATA, MavBatteryFunction, MavBatteryType};
#[cfg(feature = "std")]
use mavlink::dialects::common::{MavBatteryChargeState, MavBatteryFault, MavBatteryMode};

use crate::msg::BatteryStatus;

/// MAVLink's "no value" for a cell voltage.
const NO_CELL: u16 = u16::MAX;
/// MAVLink's "unknown" temperature.
const NO_TEMPERATURE: i16 = i16::MAX;

fn millivolts(volts: f32) -> u16 {
    if volts.is_finite() && volts >= 0.0 {
        libm::roundf(volts * 1000.0).min(f32::from(NO_CELL - 1)) as u16
    } else {
        NO_CELL
    }
}

/// BATTERY_STATUS as PX4 sends it: per-cell voltages when the cell count is known, otherwise the
/// pack voltage in the first cell; currents in cA, charge in mAh, remaining in percent.
pub fn battery_status_to_mavlink(battery: &BatteryStatus) -> BATTERY_STATUS_DATA {
    let mut cells = [NO_CELL; 14];
    let count = usize::from(battery.cell_count).min(cells.len());
    if count == 0 {
        cells[0] = millivolts(battery.voltage_v);
    } else {
        for (cell, volts) in cells.iter_mut().zip(battery.voltage_cell_v).take(count) {
            *cell = millivolts(volts);
        }
    }
    let mut voltages = [NO_CELL; 10];
    voltages.copy_from_slice(&cells[..10]);
    #[cfg(feature = "std")]
    let mut voltages_ext = [0u16; 4];
    #[cfg(feature = "std")]
    for (ext, cell) in voltages_ext.iter_mut().zip(&cells[10..]) {
        // voltages_ext uses 0 for "not present".
        *ext = if *cell == NO_CELL { 0 } else { *cell };
    }
    BATTERY_STATUS_DATA {
        current_consumed: if battery.discharged_mah >= 0.0 {
            libm::roundf(battery.discharged_mah) as i32
        } else {
            -1
        },
        energy_consumed: -1,
        temperature: if battery.temperature.is_finite() {
            libm::roundf(battery.temperature * 100.0).clamp(-32_768.0, 32_766.0) as i16
        } else {
            NO_TEMPERATURE
        },
        voltages,
        current_battery: if battery.current_a >= 0.0 {
            libm::roundf(battery.current_a * 100.0).min(32_767.0) as i16
        } else {
            -1
        },
        id: battery.id.saturating_sub(1),
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: if battery.remaining >= 0.0 {
            libm::roundf(battery.remaining * 100.0) as i8
        } else {
            -1
        },
        #[cfg(feature = "std")]
        time_remaining: if battery.time_remaining_s.is_finite() {
            libm::roundf(battery.time_remaining_s) as i32
        } else {
            0
        },
        #[cfg(feature = "std")]
        charge_state: match battery.warning {
            BatteryStatus::BATTERY_WARNING_LOW => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
            BatteryStatus::BATTERY_WARNING_CRITICAL => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL,
            BatteryStatus::BATTERY_WARNING_EMERGENCY => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY,
            BatteryStatus::BATTERY_WARNING_FAILED => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_FAILED,
            _ => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        },
        #[cfg(feature = "std")]
        voltages_ext,
        #[cfg(feature = "std")]
        mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
        #[cfg(feature = "std")]
        fault_bitmask: MavBatteryFault::from_bits_truncate(u32::from(battery.faults)),
    }
}

/// The battery status a BATTERY_STATUS tells. A single reported voltage is the pack voltage.
pub fn battery_status_from_mavlink(message: &BATTERY_STATUS_DATA, timestamp_us: u64) -> BatteryStatus {
    let mut cells = [NO_CELL; 14];
    cells[..10].copy_from_slice(&message.voltages);
    #[cfg(feature = "std")]
    for (cell, ext) in cells[10..].iter_mut().zip(message.voltages_ext) {
        *cell = if ext == 0 { NO_CELL } else { ext };
    }
    let present = cells.iter().take_while(|&&c| c != NO_CELL).count();
    let mut battery = BatteryStatus {
        timestamp: timestamp_us,
        connected: present > 0,
        current_a: if message.current_battery >= 0 {
            f32::from(message.current_battery) / 100.0
        } else {
            -1.0
        },
        discharged_mah: if message.current_consumed >= 0 {
            message.current_consumed as f32
        } else {
            -1.0
        },
        remaining: if message.battery_remaining >= 0 {
            f32::from(message.battery_remaining) / 100.0
        } else {
            -1.0
        },
        temperature: if message.temperature == NO_TEMPERATURE {
            f32::NAN
        } else {
            f32::from(message.temperature) / 100.0
        },
        id: message.id.saturating_add(1),
        ..BatteryStatus::default()
    };
    #[cfg(feature = "std")]
    {
        battery.time_remaining_s = if message.time_remaining > 0 {
            message.time_remaining as f32
        } else {
            f32::NAN
        };
    }
    if present > 1 {
        battery.cell_count = present as u8;
        for (volts, cell) in battery.voltage_cell_v.iter_mut().zip(&cells[..present]) {
            *volts = f32::from(*cell) / 1000.0;
        }
        battery.voltage_v = battery.voltage_cell_v.iter().sum();
    } else if present == 1 {
        battery.voltage_v = f32::from(cells[0]) / 1000.0;
    }
    battery
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_cell_pack_round_trips_to_the_millivolt() {
        let mut battery = BatteryStatus {
            connected: true,
            current_a: 12.34,
            discharged_mah: 850.0,
            remaining: 0.76,
            temperature: 31.5,
            cell_count: 4,
            id: 1,
            time_remaining_s: 600.0,
            ..Default::default()
        };
        battery.voltage_cell_v[..4].copy_from_slice(&[4.012, 4.020, 3.998, 4.005]);
        battery.voltage_v = battery.voltage_cell_v.iter().sum();
        let message = battery_status_to_mavlink(&battery);
        assert_eq!(&message.voltages[..5], &[4012, 4020, 3998, 4005, NO_CELL]);
        assert_eq!(
            (message.current_battery, message.battery_remaining, message.temperature),
            (1234, 76, 3150)
        );
        let back = battery_status_from_mavlink(&message, 0);
        assert_eq!((back.cell_count, back.id), (4, 1));
        assert!((back.voltage_v - battery.voltage_v).abs() < 1e-3);
        assert!((back.current_a - 12.34).abs() < 1e-4 && (back.remaining - 0.76).abs() < 1e-6);
        assert_eq!(back.time_remaining_s, 600.0);
    }

    #[test]
    fn unknown_cell_count_sends_pack_voltage() {
        let battery = BatteryStatus {
            voltage_v: 16.2,
            current_a: -1.0,
            remaining: -1.0,
            ..Default::default()
        };
        let message = battery_status_to_mavlink(&battery);
        assert_eq!((message.voltages[0], message.voltages[1]), (16_200, NO_CELL));
        assert_eq!((message.current_battery, message.battery_remaining), (-1, -1));
        let back = battery_status_from_mavlink(&message, 0);
        assert_eq!((back.voltage_v, back.cell_count), (16.2, 0));
    }
}
