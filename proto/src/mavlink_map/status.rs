//! HEARTBEAT and EXTENDED_SYS_STATE: the vehicle's mode, arming and landed state.

use mavlink::dialects::common::{
    EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, MavAutopilot, MavLandedState, MavModeFlag, MavState, MavType, MavVtolState,
};
use num_traits::FromPrimitive;

use super::MapError;
use super::mode::{Px4Mode, nav_state_from_px4_mode, px4_mode_from_nav_state};
use crate::msg::{VehicleLandDetected, VehicleStatus as Vs};

/// The HEARTBEAT PX4 sends for a vehicle status (PX4's `get_mavlink_mode_state`).
pub fn heartbeat_from_status(status: &Vs) -> HEARTBEAT_DATA {
    let armed = status.arming_state == Vs::ARMING_STATE_ARMED;
    let mode = px4_mode_from_nav_state(status.nav_state).unwrap_or(Px4Mode::new(0, 0));
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mode_flags(status.nav_state);
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let system_status = if status.nav_state == Vs::NAVIGATION_STATE_TERMINATION {
        MavState::MAV_STATE_FLIGHT_TERMINATION
    } else if status.failsafe {
        MavState::MAV_STATE_CRITICAL
    } else if armed {
        MavState::MAV_STATE_ACTIVE
    } else {
        MavState::MAV_STATE_STANDBY
    };
    HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: MavType::from_u8(status.system_type).unwrap_or(MavType::MAV_TYPE_QUADROTOR),
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status,
        mavlink_version: 3,
    }
}

/// The flags PX4 adds to base_mode beside CUSTOM_MODE_ENABLED, by mode family.
fn mode_flags(nav_state: u8) -> MavModeFlag {
    let manual = MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
    let stabilize = MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    let guided = MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    let auto = MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED | stabilize | guided;
    match nav_state {
        Vs::NAVIGATION_STATE_MANUAL | Vs::NAVIGATION_STATE_STAB | Vs::NAVIGATION_STATE_ALTCTL => manual | stabilize,
        Vs::NAVIGATION_STATE_ACRO | Vs::NAVIGATION_STATE_TERMINATION => manual,
        Vs::NAVIGATION_STATE_POSCTL | Vs::NAVIGATION_STATE_POSITION_SLOW | Vs::NAVIGATION_STATE_ORBIT => {
            manual | stabilize | guided
        }
        _ => auto,
    }
}

/// The vehicle status a HEARTBEAT tells; the ids come from the frame header.
pub fn status_from_heartbeat(
    heartbeat: &HEARTBEAT_DATA,
    system_id: u8,
    component_id: u8,
    timestamp_us: u64,
) -> Result<Vs, MapError> {
    if !heartbeat
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    {
        return Err(MapError::NoCustomMode);
    }
    let mode = Px4Mode::from_custom_mode(heartbeat.custom_mode);
    let nav_state = nav_state_from_px4_mode(mode).ok_or(MapError::UnknownPx4Mode {
        main: mode.main,
        sub: mode.sub,
    })?;
    let terminated = heartbeat.system_status == MavState::MAV_STATE_FLIGHT_TERMINATION;
    Ok(Vs {
        timestamp: timestamp_us,
        arming_state: if heartbeat.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) {
            Vs::ARMING_STATE_ARMED
        } else {
            Vs::ARMING_STATE_DISARMED
        },
        nav_state: if terminated {
            Vs::NAVIGATION_STATE_TERMINATION
        } else {
            nav_state
        },
        nav_state_user_intention: nav_state,
        failsafe: matches!(
            heartbeat.system_status,
            MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY
        ),
        system_type: heartbeat.mavtype as u8,
        vehicle_type: match heartbeat.mavtype {
            MavType::MAV_TYPE_QUADROTOR
            | MavType::MAV_TYPE_HEXAROTOR
            | MavType::MAV_TYPE_OCTOROTOR
            | MavType::MAV_TYPE_TRICOPTER
            | MavType::MAV_TYPE_HELICOPTER => Vs::VEHICLE_TYPE_ROTARY_WING,
            MavType::MAV_TYPE_FIXED_WING => Vs::VEHICLE_TYPE_FIXED_WING,
            MavType::MAV_TYPE_GROUND_ROVER => Vs::VEHICLE_TYPE_ROVER,
            _ => Vs::VEHICLE_TYPE_UNKNOWN,
        },
        system_id,
        component_id,
        ..Vs::default()
    })
}

/// EXTENDED_SYS_STATE as PX4 reports it: landed from the land detector, take-off and landing from the mode.
pub fn extended_sys_state_from_land_detected(land: &VehicleLandDetected, nav_state: u8) -> EXTENDED_SYS_STATE_DATA {
    let landed_state = if land.landed {
        MavLandedState::MAV_LANDED_STATE_ON_GROUND
    } else {
        match nav_state {
            Vs::NAVIGATION_STATE_AUTO_TAKEOFF => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            Vs::NAVIGATION_STATE_AUTO_LAND | Vs::NAVIGATION_STATE_DESCEND => MavLandedState::MAV_LANDED_STATE_LANDING,
            _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }
    };
    EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
        landed_state,
    }
}

/// The land-detector flags an EXTENDED_SYS_STATE implies.
pub fn land_detected_from_extended_sys_state(
    state: &EXTENDED_SYS_STATE_DATA,
    timestamp_us: u64,
) -> VehicleLandDetected {
    let on_ground = state.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND;
    VehicleLandDetected {
        timestamp: timestamp_us,
        landed: on_ground,
        maybe_landed: on_ground,
        ground_contact: on_ground,
        in_descend: state.landed_state == MavLandedState::MAV_LANDED_STATE_LANDING,
        ..VehicleLandDetected::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(nav_state: u8, armed: bool) -> Vs {
        Vs {
            nav_state,
            arming_state: if armed {
                Vs::ARMING_STATE_ARMED
            } else {
                Vs::ARMING_STATE_DISARMED
            },
            system_type: MavType::MAV_TYPE_QUADROTOR as u8,
            ..Vs::default()
        }
    }

    #[test]
    fn armed_offboard_heartbeat_is_what_px4_sends() {
        let hb = heartbeat_from_status(&status(Vs::NAVIGATION_STATE_OFFBOARD, true));
        assert_eq!(hb.custom_mode, 6 << 16);
        // 128 armed | 1 custom | 4 auto | 8 guided | 16 stabilize = 157, as PX4 reports in OFFBOARD.
        assert_eq!(hb.base_mode.bits(), 157);
        assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    }

    #[test]
    fn heartbeat_round_trips_mode_and_arming() {
        for (nav_state, armed) in [
            (Vs::NAVIGATION_STATE_OFFBOARD, true),
            (Vs::NAVIGATION_STATE_AUTO_LOITER, true),
            (Vs::NAVIGATION_STATE_POSCTL, false),
            (Vs::NAVIGATION_STATE_TERMINATION, true),
        ] {
            let sent = status(nav_state, armed);
            let got = status_from_heartbeat(&heartbeat_from_status(&sent), 2, 1, 5).unwrap();
            assert_eq!((got.nav_state, got.arming_state), (sent.nav_state, sent.arming_state));
            assert_eq!(
                (got.system_id, got.component_id, got.vehicle_type),
                (2, 1, Vs::VEHICLE_TYPE_ROTARY_WING)
            );
        }
    }

    #[test]
    fn heartbeat_without_custom_mode_is_refused() {
        let mut hb = heartbeat_from_status(&status(Vs::NAVIGATION_STATE_OFFBOARD, true));
        hb.base_mode = MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        assert_eq!(status_from_heartbeat(&hb, 1, 1, 0), Err(MapError::NoCustomMode));
    }

    #[test]
    fn landed_state_follows_land_detector_and_mode() {
        let mut land = VehicleLandDetected {
            landed: true,
            ..Default::default()
        };
        let state = extended_sys_state_from_land_detected(&land, Vs::NAVIGATION_STATE_AUTO_TAKEOFF);
        assert_eq!(state.landed_state, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        assert!(land_detected_from_extended_sys_state(&state, 0).landed);
        land.landed = false;
        let state = extended_sys_state_from_land_detected(&land, Vs::NAVIGATION_STATE_AUTO_LAND);
        assert_eq!(state.landed_state, MavLandedState::MAV_LANDED_STATE_LANDING);
        assert!(!land_detected_from_extended_sys_state(&state, 0).landed);
    }
}
