//! PX4's custom mode word: `main << 16 | sub << 24`, and its mapping to `nav_state`.

use crate::msg::VehicleStatus as Vs;

/// PX4's main modes (`px4_custom_mode.h`).
pub mod main_mode {
    pub const MANUAL: u8 = 1;
    pub const ALTCTL: u8 = 2;
    pub const POSCTL: u8 = 3;
    pub const AUTO: u8 = 4;
    pub const ACRO: u8 = 5;
    pub const OFFBOARD: u8 = 6;
    pub const STABILIZED: u8 = 7;
}

/// PX4's sub-modes of AUTO, and of POSCTL.
pub mod sub_mode {
    pub const AUTO_READY: u8 = 1;
    pub const AUTO_TAKEOFF: u8 = 2;
    pub const AUTO_LOITER: u8 = 3;
    pub const AUTO_MISSION: u8 = 4;
    pub const AUTO_RTL: u8 = 5;
    pub const AUTO_LAND: u8 = 6;
    pub const AUTO_FOLLOW_TARGET: u8 = 8;
    pub const AUTO_PRECLAND: u8 = 9;
    pub const AUTO_VTOL_TAKEOFF: u8 = 10;
    pub const POSCTL_POSCTL: u8 = 0;
    pub const POSCTL_ORBIT: u8 = 1;
    pub const POSCTL_SLOW: u8 = 2;
}

/// A PX4 flight mode as carried in HEARTBEAT's `custom_mode` and in DO_SET_MODE's param2/param3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Px4Mode {
    pub main: u8,
    pub sub: u8,
}

impl Px4Mode {
    pub const fn new(main: u8, sub: u8) -> Self {
        Self { main, sub }
    }

    /// The packed word of HEARTBEAT.custom_mode.
    pub const fn custom_mode(self) -> u32 {
        (self.main as u32) << 16 | (self.sub as u32) << 24
    }

    pub const fn from_custom_mode(custom_mode: u32) -> Self {
        Self {
            main: (custom_mode >> 16) as u8,
            sub: (custom_mode >> 24) as u8,
        }
    }
}

/// The mode PX4 reports for a `nav_state` (as PX4's `get_px4_custom_mode`); `None` for unused states.
pub fn px4_mode_from_nav_state(nav_state: u8) -> Option<Px4Mode> {
    use main_mode::*;
    use sub_mode::*;
    let mode = match nav_state {
        Vs::NAVIGATION_STATE_MANUAL | Vs::NAVIGATION_STATE_TERMINATION => Px4Mode::new(MANUAL, 0),
        Vs::NAVIGATION_STATE_ALTCTL => Px4Mode::new(ALTCTL, 0),
        Vs::NAVIGATION_STATE_POSCTL => Px4Mode::new(POSCTL, POSCTL_POSCTL),
        Vs::NAVIGATION_STATE_POSITION_SLOW => Px4Mode::new(POSCTL, POSCTL_SLOW),
        Vs::NAVIGATION_STATE_ORBIT => Px4Mode::new(POSCTL, POSCTL_ORBIT),
        Vs::NAVIGATION_STATE_AUTO_MISSION => Px4Mode::new(AUTO, AUTO_MISSION),
        Vs::NAVIGATION_STATE_AUTO_LOITER => Px4Mode::new(AUTO, AUTO_LOITER),
        Vs::NAVIGATION_STATE_AUTO_RTL => Px4Mode::new(AUTO, AUTO_RTL),
        Vs::NAVIGATION_STATE_AUTO_TAKEOFF => Px4Mode::new(AUTO, AUTO_TAKEOFF),
        Vs::NAVIGATION_STATE_AUTO_LAND | Vs::NAVIGATION_STATE_DESCEND => Px4Mode::new(AUTO, AUTO_LAND),
        Vs::NAVIGATION_STATE_AUTO_FOLLOW_TARGET => Px4Mode::new(AUTO, AUTO_FOLLOW_TARGET),
        Vs::NAVIGATION_STATE_AUTO_PRECLAND => Px4Mode::new(AUTO, AUTO_PRECLAND),
        Vs::NAVIGATION_STATE_AUTO_VTOL_TAKEOFF => Px4Mode::new(AUTO, AUTO_VTOL_TAKEOFF),
        Vs::NAVIGATION_STATE_ACRO => Px4Mode::new(ACRO, 0),
        Vs::NAVIGATION_STATE_OFFBOARD => Px4Mode::new(OFFBOARD, 0),
        Vs::NAVIGATION_STATE_STAB => Px4Mode::new(STABILIZED, 0),
        _ => return None,
    };
    Some(mode)
}

/// The `nav_state` a PX4 mode selects; `None` if it is not a PX4 mode.
///
/// Where two states share a mode (TERMINATION and MANUAL, DESCEND and AUTO_LAND) the one a user can
/// select is returned, as a ground station reading the HEARTBEAT would see it.
pub fn nav_state_from_px4_mode(mode: Px4Mode) -> Option<u8> {
    use main_mode::*;
    use sub_mode::*;
    let state = match (mode.main, mode.sub) {
        (MANUAL, _) => Vs::NAVIGATION_STATE_MANUAL,
        (ALTCTL, _) => Vs::NAVIGATION_STATE_ALTCTL,
        (POSCTL, POSCTL_ORBIT) => Vs::NAVIGATION_STATE_ORBIT,
        (POSCTL, POSCTL_SLOW) => Vs::NAVIGATION_STATE_POSITION_SLOW,
        (POSCTL, _) => Vs::NAVIGATION_STATE_POSCTL,
        (AUTO, AUTO_MISSION) => Vs::NAVIGATION_STATE_AUTO_MISSION,
        (AUTO, AUTO_LOITER | AUTO_READY) => Vs::NAVIGATION_STATE_AUTO_LOITER,
        (AUTO, AUTO_RTL) => Vs::NAVIGATION_STATE_AUTO_RTL,
        (AUTO, AUTO_TAKEOFF) => Vs::NAVIGATION_STATE_AUTO_TAKEOFF,
        (AUTO, AUTO_LAND) => Vs::NAVIGATION_STATE_AUTO_LAND,
        (AUTO, AUTO_FOLLOW_TARGET) => Vs::NAVIGATION_STATE_AUTO_FOLLOW_TARGET,
        (AUTO, AUTO_PRECLAND) => Vs::NAVIGATION_STATE_AUTO_PRECLAND,
        (AUTO, AUTO_VTOL_TAKEOFF) => Vs::NAVIGATION_STATE_AUTO_VTOL_TAKEOFF,
        (ACRO, _) => Vs::NAVIGATION_STATE_ACRO,
        (OFFBOARD, _) => Vs::NAVIGATION_STATE_OFFBOARD,
        (STABILIZED, _) => Vs::NAVIGATION_STATE_STAB,
        _ => return None,
    };
    Some(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offboard_packs_as_px4_reports_it() {
        // PX4 in OFFBOARD reports custom_mode 0x0006_0000 (393216).
        let mode = px4_mode_from_nav_state(Vs::NAVIGATION_STATE_OFFBOARD).unwrap();
        assert_eq!(mode.custom_mode(), 393_216);
        // AUTO.LAND: main 4 at bits 16..24, sub 6 at bits 24..32.
        let land = px4_mode_from_nav_state(Vs::NAVIGATION_STATE_AUTO_LAND).unwrap();
        assert_eq!(land.custom_mode(), 4 << 16 | 6 << 24);
        assert_eq!(Px4Mode::from_custom_mode(land.custom_mode()), land);
    }

    #[test]
    fn every_selectable_nav_state_round_trips() {
        for nav_state in 0..Vs::NAVIGATION_STATE_MAX {
            let Some(mode) = px4_mode_from_nav_state(nav_state) else {
                continue;
            };
            let back = nav_state_from_px4_mode(mode).unwrap();
            let shared = matches!(
                nav_state,
                Vs::NAVIGATION_STATE_TERMINATION | Vs::NAVIGATION_STATE_DESCEND
            );
            assert!(back == nav_state || shared, "nav_state {nav_state} came back as {back}");
        }
    }

    #[test]
    fn unknown_modes_are_refused() {
        assert_eq!(nav_state_from_px4_mode(Px4Mode::new(9, 0)), None);
        assert_eq!(nav_state_from_px4_mode(Px4Mode::new(main_mode::AUTO, 42)), None);
        assert_eq!(px4_mode_from_nav_state(Vs::NAVIGATION_STATE_FREE1), None);
    }
}
