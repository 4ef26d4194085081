//! PX4's commander and navigator, reduced to what a companion computer sees: modes, arming with
//! pre-arm checks, offboard signal and its loss, stick input and its loss, land detector,
//! auto-disarm, flight termination, the RC mode switch, and the setpoint each mode flies.
//!
//! Modes follow PX4 v1.15's split between the user's intention and the state flown: a mode
//! command changes the intention (always while disarmed, when the mode can run while armed), the
//! failsafes put a fallback over it while their cause lasts, and disarming returns to the last
//! intended mode that does not prevent arming.
//!
//! Sans-I/O: the caller feeds commands, offboard setpoints and the vehicle's state with the time,
//! and takes out `VehicleStatus`, `VehicleLandDetected` and the `TrajectorySetpoint` to fly.

use slung_proto::mavlink_map::{Px4Mode, nav_state_from_px4_mode};
use slung_proto::msg::{
    BatteryStatus, OffboardControlMode, TrajectorySetpoint, VehicleCommand as Cmd, VehicleCommandAck as Ack,
    VehicleLandDetected, VehicleStatus as Vs,
};

use super::params::Params;

/// PX4's magic param2 of COMPONENT_ARM_DISARM: it forces a disarm (an external arm is checked anyway).
const FORCE_MAGIC: i32 = 21196;
/// MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (not among PX4's VehicleCommand constants here).
const CMD_PREFLIGHT_REBOOT_SHUTDOWN: u16 = 246;
/// DO_SET_MODE base mode flags (MAV_MODE_FLAG).
const MODE_FLAG_CUSTOM: i32 = 1;
const MODE_FLAG_AUTO: i32 = 4;
const MODE_FLAG_GUIDED: i32 = 8;
const MODE_FLAG_STABILIZE: i32 = 16;
const MODE_FLAG_MANUAL_INPUT: i32 = 64;
/// Ground contact this long makes the land detector say landed.
const LANDED_AFTER_US: u64 = 500_000;
/// Takeoff is done (and the vehicle holds) within this height of the target (PX4: NAV_MC_ALT_RAD).
const TAKEOFF_ACCEPT_M: f32 = 0.8;
/// RTL: horizontal distance from home at which the descent starts.
const RTL_ACCEPT_M: f32 = 1.0;
/// Flight time on one battery, for the simple discharge model.
const BATTERY_ENDURANCE_S: f32 = 1200.0;

/// What the physics says about the vehicle (from its estimate), NED.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    pub pos_ned_m: [f32; 3],
    pub vel_ned_m_s: [f32; 3],
    pub yaw_rad: f32,
    /// Feet on the ground (the physics' contact).
    pub on_ground: bool,
}

/// Where the simulated pilot puts the RC mode switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RcSwitch {
    /// Out of OFFBOARD, into POSCTL.
    Position,
    /// Back into OFFBOARD.
    Offboard,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb,
    Return,
    Descend,
}

/// Modes that prevent arming (PX4's mode_req_prevent_arming); disarming never returns to them.
fn prevents_arming(nav_state: u8) -> bool {
    matches!(
        nav_state,
        Vs::NAVIGATION_STATE_AUTO_LAND
            | Vs::NAVIGATION_STATE_AUTO_RTL
            | Vs::NAVIGATION_STATE_DESCEND
            | Vs::NAVIGATION_STATE_TERMINATION
    )
}

/// Modes flown from the sticks (PX4's mode_req_manual_control).
fn needs_sticks(nav_state: u8) -> bool {
    matches!(
        nav_state,
        Vs::NAVIGATION_STATE_MANUAL
            | Vs::NAVIGATION_STATE_ALTCTL
            | Vs::NAVIGATION_STATE_POSCTL
            | Vs::NAVIGATION_STATE_STAB
    )
}

/// One vehicle's commander.
#[derive(Debug, Clone)]
pub struct Commander {
    pub status: Vs,
    pub land: VehicleLandDetected,
    pub battery: BatteryStatus,
    offboard: Option<(TrajectorySetpoint, OffboardControlMode)>,
    last_setpoint_us: Option<u64>,
    /// The mode disarming returns to (PX4: the last intended mode that does not prevent arming).
    after_disarm: u8,
    /// A pilot's RC transmitter (the `rc` control line): stick input that never drops.
    rc_transmitter: bool,
    /// The latest MANUAL_CONTROL (stick input over MAVLink, as SITL's COM_RC_IN_MODE 1 takes).
    last_manual_us: Option<u64>,
    /// Stick input was missing at arming and has not come since: its loss is no failsafe.
    sticks_lost_at_arming: bool,
    /// The stick-input-loss failsafe: since when (its Hold lasts COM_FAIL_ACT_T, then NAV_RCL_ACT).
    sticks_loss_since_us: Option<u64>,
    sticks_present: bool,
    hold_ned_m: [f32; 3],
    hold_yaw_rad: f32,
    takeoff_z_sp: f32,
    takeoff_target_z: f32,
    home_ned_m: [f32; 3],
    rtl_phase: RtlPhase,
    contact_since_us: Option<u64>,
    landed_since_us: Option<u64>,
    took_off: bool,
    armed_flight_s: f32,
    last_update_us: u64,
}

impl Commander {
    pub fn new(system_id: u8) -> Self {
        // PX4 boots intending Hold (UserModeIntention); SITL's heartbeat shows it.
        let boot = Vs::NAVIGATION_STATE_AUTO_LOITER;
        Self {
            status: Vs {
                arming_state: Vs::ARMING_STATE_DISARMED,
                nav_state: boot,
                nav_state_user_intention: boot,
                vehicle_type: Vs::VEHICLE_TYPE_ROTARY_WING,
                system_type: 2, // MAV_TYPE_QUADROTOR
                system_id,
                component_id: 1,
                pre_flight_checks_pass: true,
                ..Vs::default()
            },
            land: VehicleLandDetected {
                landed: true,
                maybe_landed: true,
                ground_contact: true,
                ..VehicleLandDetected::default()
            },
            battery: BatteryStatus::default(),
            offboard: None,
            last_setpoint_us: None,
            after_disarm: boot,
            rc_transmitter: false,
            last_manual_us: None,
            sticks_lost_at_arming: true,
            sticks_loss_since_us: None,
            sticks_present: false,
            hold_ned_m: [f32::NAN; 3],
            hold_yaw_rad: f32::NAN,
            takeoff_z_sp: 0.0,
            takeoff_target_z: 0.0,
            home_ned_m: [0.0; 3],
            rtl_phase: RtlPhase::Climb,
            contact_since_us: Some(0),
            landed_since_us: Some(0),
            took_off: false,
            armed_flight_s: 0.0,
            last_update_us: 0,
        }
    }

    pub fn armed(&self) -> bool {
        self.status.arming_state == Vs::ARMING_STATE_ARMED
    }

    pub fn nav_state(&self) -> u8 {
        self.status.nav_state
    }

    /// The mode the user last asked for (the failsafes may fly another).
    pub fn intended_nav_state(&self) -> u8 {
        self.status.nav_state_user_intention
    }

    /// Whether the offboard signal is there: PX4 v1.15 takes one setpoint no older than
    /// COM_OF_LOSS_T (offboardCheck.cpp); there is no warm-up rule.
    pub fn offboard_available(&self, now_us: u64, params: &Params) -> bool {
        let timeout_us = (params.f32("COM_OF_LOSS_T").max(0.0) * 1e6) as u64;
        self.last_setpoint_us
            .is_some_and(|last| now_us.saturating_sub(last) <= timeout_us)
    }

    /// Stick input is there: an RC transmitter, or MANUAL_CONTROL no older than COM_RC_LOSS_T.
    pub fn sticks(&self, now_us: u64, params: &Params) -> bool {
        let timeout_us = (params.f32("COM_RC_LOSS_T").max(0.0) * 1e6) as u64;
        self.rc_transmitter
            || self
                .last_manual_us
                .is_some_and(|last| now_us.saturating_sub(last) <= timeout_us)
    }

    /// An offboard setpoint arrived (SET_POSITION_TARGET_LOCAL_NED or SET_ATTITUDE_TARGET).
    pub fn offboard_setpoint(&mut self, setpoint: TrajectorySetpoint, mode: OffboardControlMode, now_us: u64) {
        self.last_setpoint_us = Some(now_us);
        self.offboard = Some((setpoint, mode));
    }

    /// A MANUAL_CONTROL message arrived (its stick positions are not flown: see the README's
    /// conformance table).
    pub fn manual_control(&mut self, now_us: u64) {
        self.last_manual_us = Some(now_us);
    }

    /// The simulated pilot flips the RC mode switch. Returns whether the mode changed.
    pub fn rc_switch(&mut self, to: RcSwitch, now_us: u64, st: &VehicleState, params: &Params) -> bool {
        self.rc_transmitter = true;
        let target = match to {
            RcSwitch::Position => Vs::NAVIGATION_STATE_POSCTL,
            RcSwitch::Offboard => Vs::NAVIGATION_STATE_OFFBOARD,
        };
        let before = self.status.nav_state;
        self.change_intention(target, now_us, params);
        self.update_nav_state(now_us, st, params);
        self.status.nav_state != before
    }

    /// Handles one vehicle command and returns its MAV_RESULT (as PX4's commander answers).
    pub fn handle_command(&mut self, cmd: &Cmd, now_us: u64, st: &VehicleState, params: &Params) -> u8 {
        let result = match u16::try_from(cmd.command).unwrap_or(u16::MAX) {
            Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM => {
                // PX4 runs the pre-arm checks on every external arm command, forced or not
                // (Commander::handle_command: arm(reason, from_external || !forced)).
                let forced = cmd.param2.round() as i32 == FORCE_MAGIC;
                match cmd.param1.round() as i32 {
                    1 => self.arm(now_us, st, params),
                    0 => self.disarm(forced, Vs::ARM_DISARM_REASON_COMMAND_EXTERNAL, now_us),
                    _ => Ack::VEHICLE_CMD_RESULT_UNSUPPORTED,
                }
            }
            Cmd::VEHICLE_CMD_DO_SET_MODE => match self.mode_of_set_mode(cmd) {
                Ok(Some(target)) => self.mode_result(target, now_us, params),
                // Neither a custom mode nor a base mode PX4 maps: nothing to change.
                Ok(None) => Ack::VEHICLE_CMD_RESULT_ACCEPTED,
                Err(result) => result,
            },
            Cmd::VEHICLE_CMD_NAV_TAKEOFF => self.mode_result(Vs::NAVIGATION_STATE_AUTO_TAKEOFF, now_us, params),
            Cmd::VEHICLE_CMD_NAV_LAND => self.mode_result(Vs::NAVIGATION_STATE_AUTO_LAND, now_us, params),
            Cmd::VEHICLE_CMD_NAV_RETURN_TO_LAUNCH => self.mode_result(Vs::NAVIGATION_STATE_AUTO_RTL, now_us, params),
            Cmd::VEHICLE_CMD_DO_FLIGHTTERMINATION => {
                // PX4 terminates only an armed vehicle, and answers DENIED otherwise.
                if cmd.param1 > 0.5 && self.armed() {
                    self.terminate(now_us);
                    Ack::VEHICLE_CMD_RESULT_ACCEPTED
                } else {
                    Ack::VEHICLE_CMD_RESULT_DENIED
                }
            }
            CMD_PREFLIGHT_REBOOT_SHUTDOWN => {
                // param1 0 is "do nothing". SITL is built without CONFIG_BOARDCTL_RESET, so it
                // denies a reboot and runs on; a Pixhawk reboots when disarmed (not modelled).
                if cmd.param1.round() as i32 == 0 {
                    Ack::VEHICLE_CMD_RESULT_ACCEPTED
                } else {
                    Ack::VEHICLE_CMD_RESULT_DENIED
                }
            }
            _ => Ack::VEHICLE_CMD_RESULT_UNSUPPORTED,
        };
        self.update_nav_state(now_us, st, params);
        result
    }

    /// DO_SET_MODE's target (PX4's Commander::handle_command): Ok(None) when the command names no
    /// mode, Err with the ack when it names one this autopilot does not have.
    fn mode_of_set_mode(&self, cmd: &Cmd) -> Result<Option<u8>, u8> {
        let base = cmd.param1.round() as i32;
        if base & MODE_FLAG_CUSTOM != 0 {
            let mode = Px4Mode::new(cmd.param2.round() as u8, cmd.param3.round() as u8);
            return match nav_state_from_px4_mode(mode) {
                Some(target) if self.supported(target) => Ok(Some(target)),
                _ => Err(Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED),
            };
        }
        if base & MODE_FLAG_AUTO != 0 {
            // AUTO_MISSION: the emulator flies no missions.
            Err(Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED)
        } else if base & MODE_FLAG_MANUAL_INPUT != 0 {
            Ok(Some(if base & MODE_FLAG_GUIDED != 0 {
                Vs::NAVIGATION_STATE_POSCTL
            } else if base & MODE_FLAG_STABILIZE != 0 {
                Vs::NAVIGATION_STATE_STAB
            } else {
                Vs::NAVIGATION_STATE_MANUAL
            }))
        } else {
            Ok(None)
        }
    }

    fn supported(&self, nav_state: u8) -> bool {
        matches!(
            nav_state,
            Vs::NAVIGATION_STATE_MANUAL
                | Vs::NAVIGATION_STATE_ALTCTL
                | Vs::NAVIGATION_STATE_POSCTL
                | Vs::NAVIGATION_STATE_STAB
                | Vs::NAVIGATION_STATE_OFFBOARD
                | Vs::NAVIGATION_STATE_AUTO_TAKEOFF
                | Vs::NAVIGATION_STATE_AUTO_LOITER
                | Vs::NAVIGATION_STATE_AUTO_LAND
                | Vs::NAVIGATION_STATE_AUTO_RTL
        )
    }

    fn mode_result(&mut self, target: u8, now_us: u64, params: &Params) -> u8 {
        if self.change_intention(target, now_us, params) {
            Ack::VEHICLE_CMD_RESULT_ACCEPTED
        } else {
            // PX4: "mode switch rejected" answers TEMPORARILY_REJECTED.
            Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED
        }
    }

    /// Whether the mode's requirements hold now (PX4's mode requirements, reduced).
    fn can_run(&self, nav_state: u8, now_us: u64, params: &Params) -> bool {
        match nav_state {
            Vs::NAVIGATION_STATE_OFFBOARD => self.offboard_available(now_us, params),
            s if needs_sticks(s) => self.sticks(now_us, params),
            _ => true,
        }
    }

    /// PX4's UserModeIntention::change: any mode while disarmed, one that can run while armed.
    fn change_intention(&mut self, target: u8, now_us: u64, params: &Params) -> bool {
        if self.status.nav_state == Vs::NAVIGATION_STATE_TERMINATION {
            return false;
        }
        if self.armed() && !self.can_run(target, now_us, params) {
            return false;
        }
        self.status.nav_state_user_intention = target;
        if !prevents_arming(target) {
            self.after_disarm = target;
        }
        // A mode switch is the pilot taking over from the stick-loss failsafe.
        self.sticks_loss_since_us = None;
        true
    }

    /// The mode flown: the intention, or the fallback a failsafe puts over it while its cause lasts.
    fn update_nav_state(&mut self, now_us: u64, st: &VehicleState, params: &Params) {
        if self.status.nav_state == Vs::NAVIGATION_STATE_TERMINATION {
            return;
        }
        let intended = self.status.nav_state_user_intention;
        let mut target = intended;
        let mut failsafe = false;
        if self.armed() {
            if let Some(since) = self.sticks_loss_since_us {
                // NAV_RCL_ACT after COM_FAIL_ACT_T in Hold: 1 Hold, 2 Return, 3 Land, 5 Terminate,
                // 6 Disarm.
                let delay_us = (params.f32("COM_FAIL_ACT_T").max(0.0) * 1e6) as u64;
                target = Vs::NAVIGATION_STATE_AUTO_LOITER;
                if now_us.saturating_sub(since) >= delay_us {
                    match params.i32("NAV_RCL_ACT") {
                        2 => target = Vs::NAVIGATION_STATE_AUTO_RTL,
                        3 => target = Vs::NAVIGATION_STATE_AUTO_LAND,
                        5 => {
                            self.terminate(now_us);
                            return;
                        }
                        6 => {
                            self.disarm(true, Vs::ARM_DISARM_REASON_FAILURE_DETECTOR, now_us);
                            return self.update_nav_state(now_us, st, params);
                        }
                        _ => {}
                    }
                }
                failsafe = true;
            } else if intended == Vs::NAVIGATION_STATE_OFFBOARD && !self.offboard_available(now_us, params) {
                // COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual (Stabilized), 3 Return, 4 Land,
                // 5 Hold, 6 Terminate, 7 Disarm. PX4's fallback chain does not ask for sticks, so
                // the manual ones are entered without them and fly PX4's Descend task (below).
                target = match params.i32("COM_OBL_RC_ACT") {
                    1 => Vs::NAVIGATION_STATE_ALTCTL,
                    2 => Vs::NAVIGATION_STATE_STAB,
                    3 => Vs::NAVIGATION_STATE_AUTO_RTL,
                    4 => Vs::NAVIGATION_STATE_AUTO_LAND,
                    5 => Vs::NAVIGATION_STATE_AUTO_LOITER,
                    6 => {
                        self.terminate(now_us);
                        return;
                    }
                    7 => {
                        self.disarm(true, Vs::ARM_DISARM_REASON_FAILURE_DETECTOR, now_us);
                        return self.update_nav_state(now_us, st, params);
                    }
                    _ => Vs::NAVIGATION_STATE_POSCTL,
                };
                failsafe = true;
            }
        }
        self.status.failsafe = failsafe;
        if target != self.status.nav_state {
            self.enter(target, now_us, st);
        }
    }

    fn enter(&mut self, target: u8, now_us: u64, st: &VehicleState) {
        self.status.nav_state = target;
        self.status.nav_state_timestamp = now_us;
        self.hold_ned_m = st.pos_ned_m;
        self.hold_yaw_rad = st.yaw_rad;
        match target {
            Vs::NAVIGATION_STATE_AUTO_TAKEOFF => {
                self.takeoff_z_sp = st.pos_ned_m[2];
                self.takeoff_target_z = f32::NAN;
            }
            Vs::NAVIGATION_STATE_AUTO_RTL => self.rtl_phase = RtlPhase::Climb,
            _ => {}
        }
    }

    fn arm(&mut self, now_us: u64, st: &VehicleState, params: &Params) -> u8 {
        if self.armed() {
            // PX4's arm() answers "not changed", which the commander acks as ACCEPTED.
            return Ack::VEHICLE_CMD_RESULT_ACCEPTED;
        }
        if !self.prearm_ok(now_us, params) {
            return Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED;
        }
        self.status.arming_state = Vs::ARMING_STATE_ARMED;
        self.status.armed_time = now_us;
        self.status.latest_arming_reason = Vs::ARM_DISARM_REASON_COMMAND_EXTERNAL;
        self.home_ned_m = st.pos_ned_m;
        self.took_off = !self.land.landed;
        self.landed_since_us = self.land.landed.then_some(now_us);
        self.sticks_lost_at_arming = !self.sticks(now_us, params);
        if self.status.nav_state == Vs::NAVIGATION_STATE_AUTO_TAKEOFF {
            self.enter(Vs::NAVIGATION_STATE_AUTO_TAKEOFF, now_us, st);
        }
        Ack::VEHICLE_CMD_RESULT_ACCEPTED
    }

    /// PX4's pre-arm checks as far as they apply here: not terminated, on the ground, battery
    /// above critical, and a mode that can arm: not one that prevents arming, and its
    /// requirements met (OFFBOARD its signal, the manual modes stick input).
    fn prearm_ok(&self, now_us: u64, params: &Params) -> bool {
        let nav = self.status.nav_state;
        let mode_ok = !prevents_arming(nav) && self.can_run(nav, now_us, params);
        mode_ok && self.land.landed && self.battery_remaining() > params.f32("BAT_CRIT_THR")
    }

    fn disarm(&mut self, forced: bool, reason: u8, now_us: u64) -> u8 {
        if !self.armed() {
            return Ack::VEHICLE_CMD_RESULT_ACCEPTED;
        }
        if !forced && !self.land.landed {
            // PX4: "Disarming denied: not landed".
            return Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED;
        }
        self.status.arming_state = Vs::ARMING_STATE_DISARMED;
        self.status.latest_disarming_reason = reason;
        self.status.timestamp = now_us;
        self.took_off = false;
        self.sticks_loss_since_us = None;
        // UserModeIntention::onDisarm; the next update flies it.
        self.status.nav_state_user_intention = self.after_disarm;
        Ack::VEHICLE_CMD_RESULT_ACCEPTED
    }

    /// Flight termination: motors off for good (PX4 needs a reboot to leave it).
    pub fn terminate(&mut self, now_us: u64) {
        self.status.nav_state = Vs::NAVIGATION_STATE_TERMINATION;
        self.status.nav_state_timestamp = now_us;
        self.status.arming_state = Vs::ARMING_STATE_DISARMED;
        self.status.latest_disarming_reason = Vs::ARM_DISARM_REASON_LOCKDOWN;
        self.status.failsafe = true;
    }

    fn battery_remaining(&self) -> f32 {
        (1.0 - self.armed_flight_s / BATTERY_ENDURANCE_S).clamp(0.0, 1.0)
    }

    /// Advances the commander to `now_us` and returns (armed, setpoint to fly).
    pub fn update(&mut self, now_us: u64, st: &VehicleState, params: &Params) -> (bool, TrajectorySetpoint) {
        let dt_s = now_us.saturating_sub(self.last_update_us) as f32 * 1e-6;
        self.last_update_us = now_us;
        self.status.timestamp = now_us;
        self.land_detector(now_us, st);
        if self.armed() {
            self.armed_flight_s += dt_s;
            if !self.land.landed {
                self.took_off = true;
            }
            self.auto_disarm(now_us, params);
        }
        self.sticks_update(now_us, params);
        self.update_nav_state(now_us, st, params);
        self.update_battery(now_us);
        let setpoint = self.mode_setpoint(now_us, st, params, dt_s);
        (self.armed(), setpoint)
    }

    /// Stick input's presence and its loss (PX4's manual_control_signal_lost failsafe, which does
    /// not fire when the input was already missing at arming).
    fn sticks_update(&mut self, now_us: u64, params: &Params) {
        let present = self.sticks(now_us, params);
        if present {
            self.sticks_lost_at_arming = false;
        } else if !self.armed() {
            self.sticks_lost_at_arming = true;
        }
        if self.sticks_present && !present && self.armed() && !self.sticks_lost_at_arming {
            self.sticks_loss_since_us = Some(now_us);
        }
        self.sticks_present = present;
    }

    fn land_detector(&mut self, now_us: u64, st: &VehicleState) {
        let contact = st.on_ground && st.vel_ned_m_s[2].abs() < 0.5;
        if contact {
            let since = *self.contact_since_us.get_or_insert(now_us);
            self.land.ground_contact = true;
            self.land.maybe_landed = now_us.saturating_sub(since) >= LANDED_AFTER_US / 2;
            if now_us.saturating_sub(since) >= LANDED_AFTER_US && !self.land.landed {
                self.land.landed = true;
                self.landed_since_us = Some(now_us);
            }
        } else {
            self.contact_since_us = None;
            self.land.ground_contact = false;
            self.land.maybe_landed = false;
            self.land.landed = false;
            self.landed_since_us = None;
        }
        self.land.timestamp = now_us;
        self.land.in_descend = st.vel_ned_m_s[2] > 0.3;
        self.land.vertical_movement = st.vel_ned_m_s[2].abs() > 0.5;
        self.land.at_rest = self.land.landed;
    }

    /// COM_DISARM_LAND after landing; COM_DISARM_PRFLT if armed and never took off.
    fn auto_disarm(&mut self, now_us: u64, params: &Params) {
        let Some(since) = self.landed_since_us else {
            return;
        };
        let (timeout_s, reason) = if self.took_off {
            (params.f32("COM_DISARM_LAND"), Vs::ARM_DISARM_REASON_AUTO_DISARM_LAND)
        } else {
            (
                params.f32("COM_DISARM_PRFLT"),
                Vs::ARM_DISARM_REASON_AUTO_DISARM_PREFLIGHT,
            )
        };
        if timeout_s > 0.0 && now_us.saturating_sub(since) as f32 * 1e-6 >= timeout_s {
            self.disarm(true, reason, now_us);
        }
    }

    fn update_battery(&mut self, now_us: u64) {
        let remaining = self.battery_remaining();
        let cell_v = 3.5 + 0.7 * remaining;
        self.battery = BatteryStatus {
            timestamp: now_us,
            connected: true,
            voltage_v: 4.0 * cell_v,
            voltage_filtered_v: 4.0 * cell_v,
            current_a: if self.armed() { 15.0 } else { 0.5 },
            current_filtered_a: if self.armed() { 15.0 } else { 0.5 },
            current_average_a: if self.armed() { 15.0 } else { 0.5 },
            discharged_mah: self.armed_flight_s * 15.0 / 3.6,
            remaining,
            scale: 1.0,
            time_remaining_s: (1.0 - remaining.min(1.0)).mul_add(-BATTERY_ENDURANCE_S, BATTERY_ENDURANCE_S),
            temperature: f32::NAN,
            cell_count: 4,
            capacity: 5000,
            voltage_cell_v: {
                let mut v = [0.0; 14];
                v[..4].fill(cell_v);
                v
            },
            ..BatteryStatus::default()
        };
    }

    fn hold(&self) -> TrajectorySetpoint {
        TrajectorySetpoint {
            position: self.hold_ned_m,
            velocity: [f32::NAN; 3],
            acceleration: [f32::NAN; 3],
            jerk: [f32::NAN; 3],
            yaw: self.hold_yaw_rad,
            yawspeed: f32::NAN,
            ..TrajectorySetpoint::default()
        }
    }

    fn descend(&self, speed_m_s: f32) -> TrajectorySetpoint {
        let mut sp = self.hold();
        sp.position[2] = f32::NAN;
        sp.velocity = [f32::NAN, f32::NAN, speed_m_s];
        sp
    }

    fn descend_level(&self, speed_m_s: f32) -> TrajectorySetpoint {
        TrajectorySetpoint {
            position: [f32::NAN; 3],
            velocity: [f32::NAN, f32::NAN, speed_m_s],
            acceleration: [0.0, 0.0, f32::NAN],
            jerk: [f32::NAN; 3],
            yaw: self.hold_yaw_rad,
            yawspeed: f32::NAN,
            ..TrajectorySetpoint::default()
        }
    }

    fn mode_setpoint(&mut self, now_us: u64, st: &VehicleState, params: &Params, dt_s: f32) -> TrajectorySetpoint {
        if self.hold_ned_m[0].is_nan() {
            self.hold_ned_m = st.pos_ned_m;
            self.hold_yaw_rad = st.yaw_rad;
        }
        let mut sp = match self.status.nav_state {
            Vs::NAVIGATION_STATE_OFFBOARD => match self.offboard {
                Some((sp, _)) => sp,
                None => self.hold(),
            },
            Vs::NAVIGATION_STATE_AUTO_TAKEOFF => {
                if self.takeoff_target_z.is_nan() {
                    self.takeoff_target_z = st.pos_ned_m[2] - params.f32("MIS_TAKEOFF_ALT");
                    self.takeoff_z_sp = st.pos_ned_m[2];
                }
                if self.armed() {
                    let step = params.f32("MPC_TKO_SPEED") * dt_s;
                    self.takeoff_z_sp = (self.takeoff_z_sp - step).max(self.takeoff_target_z);
                }
                let mut sp = self.hold();
                sp.position[2] = self.takeoff_z_sp;
                if self.armed() && (st.pos_ned_m[2] - self.takeoff_target_z).abs() < TAKEOFF_ACCEPT_M {
                    // PX4's navigator holds once the takeoff altitude is reached.
                    self.enter(Vs::NAVIGATION_STATE_AUTO_LOITER, now_us, st);
                    self.hold_ned_m[2] = self.takeoff_target_z;
                    self.status.nav_state_user_intention = Vs::NAVIGATION_STATE_AUTO_LOITER;
                    self.after_disarm = Vs::NAVIGATION_STATE_AUTO_LOITER;
                }
                sp
            }
            Vs::NAVIGATION_STATE_AUTO_LAND => self.descend(params.f32("MPC_LAND_SPEED")),
            Vs::NAVIGATION_STATE_AUTO_RTL => self.rtl(st, params),
            // Without sticks PX4's manual flight tasks cannot run and its flight mode manager
            // falls back to the Descend task: MPC_LAND_SPEED down, level, no position hold.
            s if needs_sticks(s) && !self.sticks(now_us, params) && !self.land.landed => {
                self.descend_level(params.f32("MPC_LAND_SPEED"))
            }
            _ => self.hold(),
        };
        sp.timestamp = now_us;
        sp
    }

    fn rtl(&mut self, st: &VehicleState, params: &Params) -> TrajectorySetpoint {
        let home = self.home_ned_m;
        let return_z = home[2] - params.f32("RTL_RETURN_ALT");
        let cruise_z = st.pos_ned_m[2].min(return_z).min(self.hold_ned_m[2]);
        let dxy = ((st.pos_ned_m[0] - home[0]).powi(2) + (st.pos_ned_m[1] - home[1]).powi(2)).sqrt();
        match self.rtl_phase {
            RtlPhase::Climb => {
                self.hold_ned_m[2] = cruise_z;
                if (st.pos_ned_m[2] - cruise_z).abs() < TAKEOFF_ACCEPT_M {
                    self.rtl_phase = RtlPhase::Return;
                }
                self.hold()
            }
            RtlPhase::Return => {
                self.hold_ned_m[0] = home[0];
                self.hold_ned_m[1] = home[1];
                if dxy < RTL_ACCEPT_M {
                    self.rtl_phase = RtlPhase::Descend;
                }
                self.hold()
            }
            RtlPhase::Descend => self.descend(params.f32("MPC_LAND_SPEED")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::ControllerParams;

    fn params() -> Params {
        Params::px4_default(
            1,
            &ControllerParams::px4_default(),
            &crate::world::drone::DroneParams::x500(),
        )
    }

    fn ground() -> VehicleState {
        VehicleState {
            on_ground: true,
            ..VehicleState::default()
        }
    }

    fn command(id: u16, p1: f32, p2: f32, p3: f32) -> Cmd {
        Cmd {
            command: u32::from(id),
            param1: p1,
            param2: p2,
            param3: p3,
            ..Cmd::default()
        }
    }

    fn stream(c: &mut Commander, from_us: u64, to_us: u64, every_us: u64) {
        let mut t = from_us;
        while t <= to_us {
            let sp = TrajectorySetpoint {
                position: [0.0, 0.0, -1.0],
                ..TrajectorySetpoint::default()
            };
            c.offboard_setpoint(
                sp,
                OffboardControlMode {
                    position: true,
                    ..Default::default()
                },
                t,
            );
            t += every_us;
        }
    }

    #[test]
    fn arming_twice_is_accepted_and_disarming_in_air_is_rejected() {
        let p = params();
        let mut c = Commander::new(1);
        c.update(1_000_000, &ground(), &p);
        let arm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        assert_eq!(
            c.handle_command(&arm, 1_000_000, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_ACCEPTED
        );
        assert_eq!(
            c.handle_command(&arm, 1_100_000, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_ACCEPTED
        );
        let air = VehicleState {
            on_ground: false,
            ..ground()
        };
        c.update(1_200_000, &air, &p);
        let disarm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, 0.0);
        assert_eq!(
            c.handle_command(&disarm, 1_200_000, &air, &p),
            Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED
        );
        let forced = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0, 0.0);
        assert_eq!(
            c.handle_command(&forced, 1_200_000, &air, &p),
            Ack::VEHICLE_CMD_RESULT_ACCEPTED
        );
        assert!(!c.armed());
    }

    fn air() -> VehicleState {
        VehicleState {
            pos_ned_m: [0.0, 0.0, -2.0],
            on_ground: false,
            ..VehicleState::default()
        }
    }

    const ACCEPTED: u8 = Ack::VEHICLE_CMD_RESULT_ACCEPTED;
    const REJECTED: u8 = Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED;

    fn set_mode(main: f32, sub: f32) -> Cmd {
        command(Cmd::VEHICLE_CMD_DO_SET_MODE, 1.0, main, sub)
    }

    /// Armed in OFFBOARD at `t_us` with a setpoint just sent, then in the air.
    fn flying_offboard(p: &Params, t_us: u64) -> Commander {
        let mut c = Commander::new(1);
        c.update(t_us, &ground(), p);
        stream(&mut c, t_us, t_us, 1);
        let arm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        assert_eq!(c.handle_command(&set_mode(6.0, 0.0), t_us, &ground(), p), ACCEPTED);
        assert_eq!(c.handle_command(&arm, t_us, &ground(), p), ACCEPTED);
        c.update(t_us + 100_000, &air(), p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
        c
    }

    #[test]
    fn any_mode_is_taken_while_disarmed_but_arming_checks_the_modes_requirements() {
        let p = params();
        let mut c = Commander::new(1);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_LOITER, "PX4 boots in Hold");
        // OFFBOARD with no setpoint at all: taken while disarmed, refused for arming.
        assert_eq!(c.handle_command(&set_mode(6.0, 0.0), 0, &ground(), &p), ACCEPTED);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
        let arm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        let forced = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0, 0.0);
        assert_eq!(c.handle_command(&arm, 0, &ground(), &p), REJECTED);
        assert_eq!(
            c.handle_command(&forced, 0, &ground(), &p),
            REJECTED,
            "MAVLink arming is checked"
        );
        // Position mode needs sticks to arm; Land never arms.
        assert_eq!(c.handle_command(&set_mode(3.0, 0.0), 0, &ground(), &p), ACCEPTED);
        assert_eq!(c.handle_command(&arm, 0, &ground(), &p), REJECTED);
        c.manual_control(10_000);
        assert_eq!(c.handle_command(&arm, 20_000, &ground(), &p), ACCEPTED);
        let disarm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, 0.0);
        assert_eq!(c.handle_command(&disarm, 30_000, &ground(), &p), ACCEPTED);
        assert_eq!(c.handle_command(&set_mode(4.0, 6.0), 30_000, &ground(), &p), ACCEPTED);
        assert_eq!(c.handle_command(&arm, 30_000, &ground(), &p), REJECTED);
        // One setpoint no older than COM_OF_LOSS_T is OFFBOARD's whole requirement.
        assert_eq!(c.handle_command(&set_mode(6.0, 0.0), 40_000, &ground(), &p), ACCEPTED);
        stream(&mut c, 50_000, 50_000, 1);
        assert_eq!(c.handle_command(&arm, 1_000_000, &ground(), &p), ACCEPTED);
    }

    #[test]
    fn armed_modes_need_their_signal_and_disarming_returns_to_the_last_armable_one() {
        let p = params();
        let mut c = flying_offboard(&p, 1_000_000);
        // No sticks: Position mode is refused in the air.
        assert_eq!(c.handle_command(&set_mode(3.0, 0.0), 1_200_000, &air(), &p), REJECTED);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
        let land = command(Cmd::VEHICLE_CMD_NAV_LAND, 0.0, 0.0, 0.0);
        assert_eq!(c.handle_command(&land, 1_200_000, &air(), &p), ACCEPTED);
        // Landed and auto-disarmed: Land prevents arming, so OFFBOARD is the mode again.
        for t in (1_300_000..4_000_000).step_by(100_000) {
            c.update(t, &ground(), &p);
        }
        assert!(!c.armed());
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
    }

    #[test]
    fn offboard_loss_without_sticks_descends_in_position_mode_until_setpoints_return() {
        let p = params();
        let mut c = flying_offboard(&p, 1_000_000);
        c.update(1_990_000, &air(), &p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
        // COM_OF_LOSS_T (1 s) after the last setpoint, COM_OBL_RC_ACT 0: Position mode, which
        // without sticks flies PX4's Descend task.
        let (_, sp) = c.update(2_010_000, &air(), &p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_POSCTL);
        assert!(c.status.failsafe);
        assert_eq!(sp.velocity[2], p.f32("MPC_LAND_SPEED"));
        assert!(sp.position.iter().all(|v| v.is_nan()));
        assert_eq!(c.intended_nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
        stream(&mut c, 2_500_000, 2_500_000, 1);
        c.update(2_504_000, &air(), &p);
        assert_eq!(
            c.nav_state(),
            Vs::NAVIGATION_STATE_OFFBOARD,
            "the fallback clears with its cause"
        );
        assert!(!c.status.failsafe);
    }

    #[test]
    fn stick_input_loss_holds_for_com_fail_act_t_then_returns() {
        let p = params();
        let mut c = flying_offboard(&p, 1_000_000);
        stream(&mut c, 1_100_000, 9_000_000, 50_000);
        c.manual_control(1_100_000);
        c.update(1_200_000, &air(), &p);
        assert_eq!(c.handle_command(&set_mode(3.0, 0.0), 1_200_000, &air(), &p), ACCEPTED);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_POSCTL);
        assert_eq!(c.handle_command(&set_mode(6.0, 0.0), 1_300_000, &air(), &p), ACCEPTED);
        // COM_RC_LOSS_T (0.5 s) after the last MANUAL_CONTROL: Hold, then NAV_RCL_ACT 2 (Return)
        // after COM_FAIL_ACT_T (5 s).
        c.update(1_700_000, &air(), &p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_LOITER);
        c.update(6_600_000, &air(), &p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_LOITER);
        c.update(6_800_000, &air(), &p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_RTL);
        // A mode switch is the pilot taking over.
        assert_eq!(c.handle_command(&set_mode(6.0, 0.0), 6_900_000, &air(), &p), ACCEPTED);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
    }

    #[test]
    fn unknown_command_is_unsupported() {
        let mut c = Commander::new(1);
        for id in [31_000, Cmd::VEHICLE_CMD_NAV_LOITER_UNLIM] {
            assert_eq!(
                c.handle_command(&command(id, 0.0, 0.0, 0.0), 0, &ground(), &params()),
                Ack::VEHICLE_CMD_RESULT_UNSUPPORTED
            );
        }
    }

    #[test]
    fn sitl_denies_a_reboot_and_a_set_mode_without_a_mode_changes_nothing() {
        let p = params();
        let mut c = Commander::new(1);
        let reboot = |p1| command(CMD_PREFLIGHT_REBOOT_SHUTDOWN, p1, 0.0, 0.0);
        assert_eq!(c.handle_command(&reboot(0.0), 0, &ground(), &p), ACCEPTED);
        assert_eq!(
            c.handle_command(&reboot(1.0), 0, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_DENIED
        );
        let no_mode = command(Cmd::VEHICLE_CMD_DO_SET_MODE, 0.0, 6.0, 0.0);
        assert_eq!(c.handle_command(&no_mode, 0, &ground(), &p), ACCEPTED);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_LOITER);
    }

    #[test]
    fn termination_needs_an_armed_vehicle_and_then_refuses_arming_and_modes() {
        let p = params();
        let mut c = Commander::new(1);
        let terminate = command(Cmd::VEHICLE_CMD_DO_FLIGHTTERMINATION, 1.0, 0.0, 0.0);
        assert_eq!(
            c.handle_command(&terminate, 0, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_DENIED
        );
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_LOITER);
        let arm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        assert_eq!(c.handle_command(&arm, 0, &ground(), &p), ACCEPTED);
        assert_eq!(c.handle_command(&terminate, 0, &ground(), &p), ACCEPTED);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_TERMINATION);
        assert_eq!(c.handle_command(&arm, 0, &ground(), &p), REJECTED);
        let land = command(Cmd::VEHICLE_CMD_NAV_LAND, 0.0, 0.0, 0.0);
        assert_eq!(c.handle_command(&land, 0, &ground(), &p), REJECTED);
    }

    #[test]
    fn armed_on_the_ground_disarms_after_com_disarm_prflt() {
        let p = params();
        let mut c = Commander::new(1);
        c.update(1_000_000, &ground(), &p);
        c.handle_command(
            &command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0),
            1_000_000,
            &ground(),
            &p,
        );
        c.update(10_900_000, &ground(), &p);
        assert!(c.armed());
        c.update(11_000_000, &ground(), &p);
        assert!(!c.armed());
        assert_eq!(
            c.status.latest_disarming_reason,
            Vs::ARM_DISARM_REASON_AUTO_DISARM_PREFLIGHT
        );
    }
}
