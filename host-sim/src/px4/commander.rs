//! PX4's commander and navigator, reduced to what a companion computer sees: modes, arming with
//! pre-arm checks, offboard signal and its loss, land detector, auto-disarm, flight termination,
//! the RC mode switch, and the setpoint each mode flies.
//!
//! Sans-I/O: the caller feeds commands, offboard setpoints and the vehicle's state with the time,
//! and takes out `VehicleStatus`, `VehicleLandDetected` and the `TrajectorySetpoint` to fly.

use slung_proto::mavlink_map::{Px4Mode, nav_state_from_px4_mode};
use slung_proto::msg::{
    BatteryStatus, OffboardControlMode, TrajectorySetpoint, VehicleCommand as Cmd, VehicleCommandAck as Ack,
    VehicleLandDetected, VehicleStatus as Vs,
};

use super::params::Params;

/// PX4's magic param2 of COMPONENT_ARM_DISARM that skips the checks.
const FORCE_MAGIC: i32 = 21196;
/// Setpoints closer together than this count as one stream (the ">2 Hz" rule).
const STREAM_GAP_US: u64 = 500_000;
/// How long the stream must have run before OFFBOARD is accepted.
const STREAM_MIN_US: u64 = 1_000_000;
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

/// One vehicle's commander.
#[derive(Debug, Clone)]
pub struct Commander {
    pub status: Vs,
    pub land: VehicleLandDetected,
    pub battery: BatteryStatus,
    offboard: Option<(TrajectorySetpoint, OffboardControlMode)>,
    last_setpoint_us: Option<u64>,
    stream_start_us: u64,
    rc_connected: bool,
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
        Self {
            status: Vs {
                arming_state: Vs::ARMING_STATE_DISARMED,
                nav_state: Vs::NAVIGATION_STATE_POSCTL,
                nav_state_user_intention: Vs::NAVIGATION_STATE_POSCTL,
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
            stream_start_us: 0,
            rc_connected: false,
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

    /// Whether an offboard setpoint stream above 2 Hz has run for about a second.
    pub fn offboard_available(&self, now_us: u64) -> bool {
        match self.last_setpoint_us {
            Some(last) => {
                now_us.saturating_sub(last) <= STREAM_GAP_US
                    && last.saturating_sub(self.stream_start_us) >= STREAM_MIN_US
            }
            None => false,
        }
    }

    /// An offboard setpoint arrived (SET_POSITION_TARGET_LOCAL_NED or SET_ATTITUDE_TARGET).
    pub fn offboard_setpoint(&mut self, setpoint: TrajectorySetpoint, mode: OffboardControlMode, now_us: u64) {
        let gap = self
            .last_setpoint_us
            .is_none_or(|last| now_us.saturating_sub(last) > STREAM_GAP_US);
        if gap {
            self.stream_start_us = now_us;
        }
        self.last_setpoint_us = Some(now_us);
        self.offboard = Some((setpoint, mode));
    }

    /// The simulated pilot flips the RC mode switch. Returns whether the mode changed.
    pub fn rc_switch(&mut self, to: RcSwitch, now_us: u64, st: &VehicleState) -> bool {
        self.rc_connected = true;
        let target = match to {
            RcSwitch::Position => Vs::NAVIGATION_STATE_POSCTL,
            RcSwitch::Offboard => Vs::NAVIGATION_STATE_OFFBOARD,
        };
        self.request_nav_state(target, now_us, st)
    }

    /// Handles one vehicle command and returns its MAV_RESULT (as PX4's commander answers).
    pub fn handle_command(&mut self, cmd: &Cmd, now_us: u64, st: &VehicleState, params: &Params) -> u8 {
        match u16::try_from(cmd.command).unwrap_or(u16::MAX) {
            Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM => {
                let forced = cmd.param2.round() as i32 == FORCE_MAGIC;
                match cmd.param1.round() as i32 {
                    1 => self.arm(forced, now_us, st, params),
                    0 => self.disarm(forced, Vs::ARM_DISARM_REASON_COMMAND_EXTERNAL, now_us),
                    _ => Ack::VEHICLE_CMD_RESULT_UNSUPPORTED,
                }
            }
            Cmd::VEHICLE_CMD_DO_SET_MODE => {
                // param1 = base mode (CUSTOM_MODE_ENABLED = 1), param2 main mode, param3 sub mode.
                if (cmd.param1.round() as i32) & 1 == 0 {
                    return Ack::VEHICLE_CMD_RESULT_UNSUPPORTED;
                }
                let mode = Px4Mode::new(cmd.param2.round() as u8, cmd.param3.round() as u8);
                match nav_state_from_px4_mode(mode) {
                    Some(target) if self.supported(target) => self.mode_result(target, now_us, st),
                    _ => Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED,
                }
            }
            Cmd::VEHICLE_CMD_NAV_TAKEOFF => self.mode_result(Vs::NAVIGATION_STATE_AUTO_TAKEOFF, now_us, st),
            Cmd::VEHICLE_CMD_NAV_LAND => self.mode_result(Vs::NAVIGATION_STATE_AUTO_LAND, now_us, st),
            Cmd::VEHICLE_CMD_NAV_RETURN_TO_LAUNCH => self.mode_result(Vs::NAVIGATION_STATE_AUTO_RTL, now_us, st),
            Cmd::VEHICLE_CMD_NAV_LOITER_UNLIM => self.mode_result(Vs::NAVIGATION_STATE_AUTO_LOITER, now_us, st),
            Cmd::VEHICLE_CMD_DO_FLIGHTTERMINATION => {
                if cmd.param1 > 0.5 {
                    self.terminate(now_us);
                }
                Ack::VEHICLE_CMD_RESULT_ACCEPTED
            }
            _ => Ack::VEHICLE_CMD_RESULT_UNSUPPORTED,
        }
    }

    fn supported(&self, nav_state: u8) -> bool {
        matches!(
            nav_state,
            Vs::NAVIGATION_STATE_MANUAL
                | Vs::NAVIGATION_STATE_ALTCTL
                | Vs::NAVIGATION_STATE_POSCTL
                | Vs::NAVIGATION_STATE_OFFBOARD
                | Vs::NAVIGATION_STATE_AUTO_TAKEOFF
                | Vs::NAVIGATION_STATE_AUTO_LOITER
                | Vs::NAVIGATION_STATE_AUTO_LAND
                | Vs::NAVIGATION_STATE_AUTO_RTL
        )
    }

    fn mode_result(&mut self, target: u8, now_us: u64, st: &VehicleState) -> u8 {
        if self.request_nav_state(target, now_us, st) || self.status.nav_state == target {
            Ack::VEHICLE_CMD_RESULT_ACCEPTED
        } else {
            // PX4: "mode switch rejected" answers TEMPORARILY_REJECTED.
            Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED
        }
    }

    /// Whether the mode's requirements hold now (PX4's mode requirements, reduced).
    fn can_run(&self, nav_state: u8, now_us: u64) -> bool {
        if self.status.nav_state == Vs::NAVIGATION_STATE_TERMINATION {
            return false;
        }
        match nav_state {
            Vs::NAVIGATION_STATE_OFFBOARD => self.offboard_available(now_us),
            // Manual modes need a pilot: without RC PX4 refuses them.
            Vs::NAVIGATION_STATE_MANUAL | Vs::NAVIGATION_STATE_ALTCTL | Vs::NAVIGATION_STATE_POSCTL => {
                self.rc_connected || !self.armed()
            }
            _ => true,
        }
    }

    /// Switches mode if its requirements hold; returns whether the mode changed.
    fn request_nav_state(&mut self, target: u8, now_us: u64, st: &VehicleState) -> bool {
        if !self.can_run(target, now_us) {
            return false;
        }
        self.status.nav_state_user_intention = target;
        if self.status.nav_state == target {
            return false;
        }
        self.enter(target, now_us, st);
        self.status.failsafe = false;
        true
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

    fn arm(&mut self, forced: bool, now_us: u64, st: &VehicleState, params: &Params) -> u8 {
        if self.armed() {
            // PX4's arm() answers "not changed", which the commander acks as ACCEPTED.
            return Ack::VEHICLE_CMD_RESULT_ACCEPTED;
        }
        if !forced && !self.prearm_ok(now_us, params) {
            return Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED;
        }
        self.status.arming_state = Vs::ARMING_STATE_ARMED;
        self.status.armed_time = now_us;
        self.status.latest_arming_reason = Vs::ARM_DISARM_REASON_COMMAND_EXTERNAL;
        self.home_ned_m = st.pos_ned_m;
        self.took_off = !self.land.landed;
        self.landed_since_us = self.land.landed.then_some(now_us);
        if self.status.nav_state == Vs::NAVIGATION_STATE_AUTO_TAKEOFF {
            self.enter(Vs::NAVIGATION_STATE_AUTO_TAKEOFF, now_us, st);
        }
        Ack::VEHICLE_CMD_RESULT_ACCEPTED
    }

    /// PX4's pre-arm checks as far as they apply here: not terminated, on the ground, battery
    /// above critical, and a mode that can arm (not LAND or RTL; OFFBOARD only with its stream).
    fn prearm_ok(&self, now_us: u64, params: &Params) -> bool {
        let mode_ok = match self.status.nav_state {
            Vs::NAVIGATION_STATE_AUTO_LAND | Vs::NAVIGATION_STATE_AUTO_RTL | Vs::NAVIGATION_STATE_TERMINATION => false,
            Vs::NAVIGATION_STATE_OFFBOARD => self.offboard_available(now_us),
            _ => true,
        };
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
        self.offboard_loss(now_us, st, params);
        self.update_battery(now_us);
        let setpoint = self.mode_setpoint(now_us, st, params, dt_s);
        (self.armed(), setpoint)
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

    /// After COM_OF_LOSS_T without setpoints in OFFBOARD, COM_OBL_RC_ACT.
    fn offboard_loss(&mut self, now_us: u64, st: &VehicleState, params: &Params) {
        if self.status.nav_state != Vs::NAVIGATION_STATE_OFFBOARD {
            return;
        }
        let timeout_us = (params.f32("COM_OF_LOSS_T").max(0.0) * 1e6) as u64;
        let last = self.last_setpoint_us.unwrap_or(0);
        if now_us.saturating_sub(last) <= timeout_us {
            return;
        }
        // 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm.
        // The manual modes need RC; without it PX4 falls back to Hold.
        let manual = |s| {
            if self.rc_connected {
                s
            } else {
                Vs::NAVIGATION_STATE_AUTO_LOITER
            }
        };
        let action = params.i32("COM_OBL_RC_ACT");
        let target = match action {
            0 => manual(Vs::NAVIGATION_STATE_POSCTL),
            1 => manual(Vs::NAVIGATION_STATE_ALTCTL),
            2 => manual(Vs::NAVIGATION_STATE_MANUAL),
            3 => Vs::NAVIGATION_STATE_AUTO_RTL,
            4 => Vs::NAVIGATION_STATE_AUTO_LAND,
            6 => {
                self.terminate(now_us);
                return;
            }
            7 => {
                self.disarm(true, Vs::ARM_DISARM_REASON_FAILURE_DETECTOR, now_us);
                Vs::NAVIGATION_STATE_AUTO_LOITER
            }
            _ => Vs::NAVIGATION_STATE_AUTO_LOITER,
        };
        self.enter(target, now_us, st);
        self.status.failsafe = true;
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
                }
                sp
            }
            Vs::NAVIGATION_STATE_AUTO_LAND => self.descend(params.f32("MPC_LAND_SPEED")),
            Vs::NAVIGATION_STATE_AUTO_RTL => self.rtl(st, params),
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

    #[test]
    fn offboard_needs_a_stream_above_2_hz_for_a_second() {
        let p = params();
        let mut c = Commander::new(1);
        let set_offboard = command(Cmd::VEHICLE_CMD_DO_SET_MODE, 1.0, 6.0, 0.0);
        let rejected = Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED;
        assert_eq!(c.handle_command(&set_offboard, 0, &ground(), &p), rejected);
        // 1 Hz is too slow however long it runs.
        stream(&mut c, 0, 3_000_000, 1_000_000);
        assert_eq!(c.handle_command(&set_offboard, 3_000_000, &ground(), &p), rejected);
        // 10 Hz for half a second is too short.
        stream(&mut c, 4_000_000, 4_500_000, 100_000);
        assert_eq!(c.handle_command(&set_offboard, 4_500_000, &ground(), &p), rejected);
        stream(&mut c, 4_600_000, 5_100_000, 100_000);
        assert_eq!(
            c.handle_command(&set_offboard, 5_100_000, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_ACCEPTED
        );
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
    }

    #[test]
    fn offboard_loss_holds_after_com_of_loss_t() {
        let p = params();
        let mut c = Commander::new(1);
        stream(&mut c, 0, 1_500_000, 50_000);
        c.handle_command(
            &command(Cmd::VEHICLE_CMD_DO_SET_MODE, 1.0, 6.0, 0.0),
            1_500_000,
            &ground(),
            &p,
        );
        c.update(2_400_000, &ground(), &p);
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_OFFBOARD);
        c.update(2_510_000, &ground(), &p);
        // COM_OBL_RC_ACT 0 is Position mode, which without RC becomes Hold.
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_AUTO_LOITER);
        assert!(c.status.failsafe);
    }

    #[test]
    fn unknown_command_is_unsupported() {
        let mut c = Commander::new(1);
        assert_eq!(
            c.handle_command(&command(31_000, 0.0, 0.0, 0.0), 0, &ground(), &params()),
            Ack::VEHICLE_CMD_RESULT_UNSUPPORTED
        );
    }

    #[test]
    fn termination_refuses_arming_and_modes() {
        let p = params();
        let mut c = Commander::new(1);
        c.handle_command(
            &command(Cmd::VEHICLE_CMD_DO_FLIGHTTERMINATION, 1.0, 0.0, 0.0),
            0,
            &ground(),
            &p,
        );
        assert_eq!(c.nav_state(), Vs::NAVIGATION_STATE_TERMINATION);
        let arm = command(Cmd::VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0);
        assert_eq!(
            c.handle_command(&arm, 0, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED
        );
        let land = command(Cmd::VEHICLE_CMD_NAV_LAND, 0.0, 0.0, 0.0);
        assert_eq!(
            c.handle_command(&land, 0, &ground(), &p),
            Ack::VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED
        );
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
