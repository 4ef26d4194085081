//! The session with one autopilot (PX4): heartbeats, stream requests, the setpoint stream,
//! mode switches and arming, commands matched to their acks with timeouts and retries, and
//! detection of a reboot, a mode change made from the RC, and link loss.
//!
//! It speaks PX4's uORB/uXRCE-DDS offboard topics (`VehicleCommand`, `OffboardControlMode`,
//! `TrajectorySetpoint`); the daemon maps them to MAVLink where the link is MAVLink.

use heapless::Deque;

use crate::cadence::Cadence;
use crate::config::{CoreConfig, MAX_STREAMS, StreamRequest, secs_to_us};
use crate::core::Outputs;
use crate::log::Event;
use crate::phase::AutopilotIntent;
use crate::proto::msg::{OffboardControlMode, TrajectorySetpoint, VehicleCommand, VehicleCommandAck, VehicleStatus};

/// MAV_CMD_SET_MESSAGE_INTERVAL (not among PX4's VehicleCommand constants).
pub const MAV_CMD_SET_MESSAGE_INTERVAL: u32 = 511;
/// DO_SET_MODE param1: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
const MODE_FLAG_CUSTOM: f32 = 1.0;
/// PX4 main modes and AUTO sub-modes (px4_custom_mode.h), for DO_SET_MODE param2 and param3.
pub const PX4_MAIN_MODE_AUTO: u8 = 4;
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;
pub const PX4_SUB_MODE_AUTO_LAND: u8 = 6;
/// Commands waiting for their turn; one is in flight at a time.
const QUEUE_LEN: usize = MAX_STREAMS + 6;

#[derive(Debug, Clone, Copy, PartialEq)]
struct InFlight {
    command: VehicleCommand,
    sent_us: u64,
    attempts: u8,
}

/// Things that happened since the core last asked; each is reported once.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionEdges {
    pub rebooted: bool,
    pub link_lost: bool,
    pub link_restored: bool,
    /// The autopilot left OFFBOARD without our asking (RC switch or its own failsafe).
    pub mode_taken: bool,
    /// It is back in OFFBOARD after that.
    pub offboard_restored: bool,
}

/// The offboard session.
#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    system_id: u8,
    source_component: u16,
    target_component: u8,
    heartbeat_period_us: u64,
    warmup_us: u64,
    ack_timeout_us: u64,
    max_attempts: u8,
    reconcile_us: u64,
    reboot_backstep_us: u64,
    link_timeout_us: u64,
    streams: heapless::Vec<StreamRequest, MAX_STREAMS>,

    last_rx_us: Option<u64>,
    link_lost: bool,
    /// The link went silent since the last status: a mode change it shows is PX4's doing.
    silent_since_status: bool,
    autopilot_clock_us: Option<u64>,
    status_seen: bool,
    armed: bool,
    nav_state: u8,
    /// The navigation state we last asked for.
    requested_nav: Option<u8>,
    /// Left OFFBOARD without our asking, and not back yet.
    taken: bool,
    terminated: bool,
    streams_pending: bool,

    stream_since_us: Option<u64>,
    /// The setpoint stream's schedule.
    setpoints: Cadence,
    next_heartbeat_us: u64,
    queue: Deque<VehicleCommand, QUEUE_LEN>,
    in_flight: Option<InFlight>,
    last_arm_us: Option<u64>,
    last_mode_us: Option<u64>,
    last_disarm_us: Option<u64>,
    last_terminate_us: Option<u64>,
    last_rejection: Option<(u32, u8)>,
    edges: SessionEdges,
}

fn due(last: Option<u64>, now_us: u64, interval_us: u64) -> bool {
    last.is_none_or(|t| now_us.saturating_sub(t) >= interval_us)
}

impl Session {
    pub fn new(config: &CoreConfig) -> Self {
        let o = &config.offboard;
        Self {
            system_id: config.drone_id,
            source_component: o.source_component,
            target_component: o.target_component,
            heartbeat_period_us: secs_to_us(o.heartbeat_period_s).max(1),
            warmup_us: secs_to_us(o.offboard_warmup_s),
            ack_timeout_us: secs_to_us(o.ack_timeout_s).max(1),
            max_attempts: o.max_attempts.max(1),
            reconcile_us: secs_to_us(o.reconcile_interval_s),
            reboot_backstep_us: secs_to_us(o.reboot_backstep_s),
            link_timeout_us: secs_to_us(config.safety.autopilot_link_timeout_s),
            streams: o.streams.clone(),
            last_rx_us: None,
            link_lost: false,
            silent_since_status: false,
            autopilot_clock_us: None,
            status_seen: false,
            armed: false,
            nav_state: 0,
            requested_nav: None,
            taken: false,
            terminated: false,
            streams_pending: true,
            stream_since_us: None,
            setpoints: Cadence::at_hz(f64::from(o.setpoint_rate_hz.max(1.0))),
            next_heartbeat_us: 0,
            queue: Deque::new(),
            in_flight: None,
            last_arm_us: None,
            last_mode_us: None,
            last_disarm_us: None,
            last_terminate_us: None,
            last_rejection: None,
            edges: SessionEdges::default(),
        }
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn nav_state(&self) -> u8 {
        self.nav_state
    }

    pub fn in_offboard(&self) -> bool {
        self.status_seen && self.nav_state == VehicleStatus::NAVIGATION_STATE_OFFBOARD
    }

    /// Heard from the autopilot within the link timeout.
    pub fn link_up(&self, now_us: u64) -> bool {
        self.last_rx_us
            .is_some_and(|t| now_us.saturating_sub(t) <= self.link_timeout_us)
    }

    /// Heard from the autopilot at all.
    pub fn connected(&self) -> bool {
        self.last_rx_us.is_some()
    }

    /// Left OFFBOARD without our asking and not back in it.
    pub fn taken_over(&self) -> bool {
        self.taken
    }

    /// The latest rejected command and its result.
    pub fn last_rejection(&self) -> Option<(u32, u8)> {
        self.last_rejection
    }

    /// How long setpoints have been streaming without a break.
    pub fn stream_age_us(&self, now_us: u64) -> u64 {
        self.stream_since_us.map_or(0, |t| now_us.saturating_sub(t))
    }

    pub fn take_edges(&mut self) -> SessionEdges {
        core::mem::take(&mut self.edges)
    }

    fn heard(&mut self, now_us: u64, out: &mut Outputs) {
        if self.link_lost {
            self.link_lost = false;
            self.edges.link_restored = true;
            // It may have rebooted during the silence; asking again is harmless.
            self.streams_pending = true;
            out.event(Event::AutopilotLinkRestored);
        }
        self.last_rx_us = Some(now_us);
    }

    /// Any message stamped by the autopilot's clock (boot-relative, as PX4's hrt and
    /// MAVLink's time_boot_ms are): a clock that goes back means a reboot.
    pub fn handle_telemetry(&mut self, now_us: u64, autopilot_timestamp_us: u64, out: &mut Outputs) {
        self.heard(now_us, out);
        if autopilot_timestamp_us == 0 {
            return;
        }
        if let Some(last) = self.autopilot_clock_us
            && autopilot_timestamp_us + self.reboot_backstep_us < last
        {
            self.rebooted(out);
        }
        self.autopilot_clock_us = Some(autopilot_timestamp_us);
    }

    fn rebooted(&mut self, out: &mut Outputs) {
        out.event(Event::AutopilotRebooted);
        self.edges.rebooted = true;
        // The mode it reboots into is not the pilot's doing.
        self.edges.mode_taken = false;
        self.edges.offboard_restored = false;
        self.status_seen = false;
        self.armed = false;
        self.taken = false;
        self.terminated = false;
        self.requested_nav = None;
        self.queue.clear();
        self.in_flight = None;
        self.streams_pending = true;
        // PX4 counts the setpoint stream from its own boot.
        self.stream_since_us = None;
        self.last_arm_us = None;
        self.last_mode_us = None;
    }

    /// The autopilot's status (from HEARTBEAT over MAVLink).
    pub fn handle_status(&mut self, now_us: u64, status: &VehicleStatus, out: &mut Outputs) {
        let after_silence = core::mem::take(&mut self.silent_since_status);
        self.heard(now_us, out);
        let was_offboard = self.in_offboard();
        self.armed = status.arming_state == VehicleStatus::ARMING_STATE_ARMED;
        self.nav_state = status.nav_state;
        self.status_seen = true;
        let offboard = self.in_offboard();
        let wanted_offboard = self.requested_nav == Some(VehicleStatus::NAVIGATION_STATE_OFFBOARD);
        let left_unasked = was_offboard && !offboard && wanted_offboard && !self.taken;
        if left_unasked && after_silence {
            // Not taken: the Offboard intent asks for OFFBOARD again once the stream has warmed up.
            out.event(Event::FailsafeModeAfterLinkLoss {
                nav_state: status.nav_state,
            });
        } else if left_unasked {
            self.taken = true;
            self.edges.mode_taken = true;
            out.event(Event::ModeChangedExternally {
                nav_state: status.nav_state,
            });
        } else if offboard && self.taken {
            self.taken = false;
            self.edges.offboard_restored = true;
            out.event(Event::OffboardRestored);
        }
    }

    /// An ack: matched to the command in flight by its id.
    pub fn handle_ack(&mut self, now_us: u64, ack: &VehicleCommandAck, out: &mut Outputs) {
        self.heard(now_us, out);
        // Acks to other clients on the same link (a ground station) are not ours.
        if ack.target_system != 0 && ack.target_system != self.system_id {
            return;
        }
        let Some(f) = self.in_flight else {
            return;
        };
        if f.command.command != ack.command {
            return;
        }
        match ack.result {
            VehicleCommandAck::VEHICLE_CMD_RESULT_ACCEPTED => {
                if f.command.command == u32::from(VehicleCommand::VEHICLE_CMD_DO_FLIGHTTERMINATION) {
                    self.terminated = true;
                }
                out.event(Event::CommandAccepted { command: ack.command });
                self.in_flight = None;
            }
            // Still working on it: wait a full timeout more before resending.
            VehicleCommandAck::VEHICLE_CMD_RESULT_IN_PROGRESS => {
                self.in_flight = Some(InFlight { sent_us: now_us, ..f });
            }
            result => {
                self.last_rejection = Some((ack.command, result));
                out.event(Event::CommandRejected {
                    command: ack.command,
                    result,
                });
                self.in_flight = None;
            }
        }
    }

    fn command(&self, command: u32, params: [f32; 3]) -> VehicleCommand {
        VehicleCommand {
            command,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            target_system: self.system_id,
            target_component: self.target_component,
            source_system: self.system_id,
            source_component: self.source_component,
            confirmation: 0,
            from_external: true,
            ..VehicleCommand::default()
        }
    }

    fn pending(&self, command: u32) -> bool {
        self.in_flight.is_some_and(|f| f.command.command == command) || self.queue.iter().any(|c| c.command == command)
    }

    /// Queues a command; it is sent when the one in flight is done.
    pub fn submit(&mut self, command: VehicleCommand, out: &mut Outputs) {
        if self.queue.push_back(command).is_err() {
            out.event(Event::CommandDropped {
                command: command.command,
            });
        }
    }

    fn request_mode(&mut self, now_us: u64, nav: u8, main: u8, sub: u8, out: &mut Outputs) {
        let id = u32::from(VehicleCommand::VEHICLE_CMD_DO_SET_MODE);
        if self.pending(id) || !due(self.last_mode_us, now_us, self.reconcile_us) {
            return;
        }
        self.last_mode_us = Some(now_us);
        self.requested_nav = Some(nav);
        self.submit(
            self.command(id, [MODE_FLAG_CUSTOM, f32::from(main), f32::from(sub)]),
            out,
        );
    }

    fn request_arming(&mut self, now_us: u64, arm: bool, out: &mut Outputs) {
        let id = u32::from(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM);
        let last = if arm { self.last_arm_us } else { self.last_disarm_us };
        if self.pending(id) || !due(last, now_us, self.reconcile_us) {
            return;
        }
        if arm {
            self.last_arm_us = Some(now_us);
        } else {
            self.last_disarm_us = Some(now_us);
        }
        self.submit(self.command(id, [if arm { 1.0 } else { 0.0 }, 0.0, 0.0]), out);
    }

    fn reconcile(&mut self, now_us: u64, intent: AutopilotIntent, landed: bool, out: &mut Outputs) {
        if !self.status_seen || !self.link_up(now_us) {
            return;
        }
        let warm = self.stream_age_us(now_us) >= self.warmup_us;
        let offboard = VehicleStatus::NAVIGATION_STATE_OFFBOARD;
        match intent {
            AutopilotIntent::Idle | AutopilotIntent::Keep => {}
            AutopilotIntent::ArmAndOffboard => {
                if !self.armed {
                    self.request_arming(now_us, true, out);
                } else if !self.in_offboard() && warm {
                    self.taken = false;
                    self.request_mode(now_us, offboard, PX4_MAIN_MODE_OFFBOARD, 0, out);
                }
            }
            AutopilotIntent::Offboard => {
                if self.armed && !self.in_offboard() && !self.taken && warm {
                    self.request_mode(now_us, offboard, PX4_MAIN_MODE_OFFBOARD, 0, out);
                }
            }
            AutopilotIntent::Land => {
                let land = VehicleStatus::NAVIGATION_STATE_AUTO_LAND;
                if landed {
                    if self.armed {
                        self.request_arming(now_us, false, out);
                    }
                } else if self.nav_state != land && self.armed {
                    self.request_mode(now_us, land, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND, out);
                }
            }
            AutopilotIntent::Terminate => {
                let id = u32::from(VehicleCommand::VEHICLE_CMD_DO_FLIGHTTERMINATION);
                if !self.terminated && !self.pending(id) && due(self.last_terminate_us, now_us, self.reconcile_us) {
                    self.last_terminate_us = Some(now_us);
                    self.requested_nav = Some(VehicleStatus::NAVIGATION_STATE_TERMINATION);
                    self.submit(self.command(id, [1.0, 0.0, 0.0]), out);
                }
            }
        }
    }

    fn send_commands(&mut self, now_us: u64, out: &mut Outputs) {
        if let Some(f) = self.in_flight
            && now_us.saturating_sub(f.sent_us) >= self.ack_timeout_us
        {
            if f.attempts >= self.max_attempts {
                out.event(Event::CommandTimedOut {
                    command: f.command.command,
                    attempts: f.attempts,
                });
                self.in_flight = None;
            } else {
                // MAVLink's retry rule: same command, confirmation + 1.
                let command = VehicleCommand {
                    confirmation: f.attempts,
                    timestamp: now_us,
                    ..f.command
                };
                out.command(command);
                self.in_flight = Some(InFlight {
                    command,
                    sent_us: now_us,
                    attempts: f.attempts + 1,
                });
            }
        }
        if self.in_flight.is_none()
            && let Some(c) = self.queue.pop_front()
        {
            let command = VehicleCommand {
                timestamp: now_us,
                confirmation: 0,
                ..c
            };
            out.command(command);
            self.in_flight = Some(InFlight {
                command,
                sent_us: now_us,
                attempts: 1,
            });
        }
    }

    /// Runs the session: `intent` is the phase's wish, `setpoint` the position to stream.
    pub fn poll(
        &mut self,
        now_us: u64,
        intent: AutopilotIntent,
        setpoint: Option<&TrajectorySetpoint>,
        landed: bool,
        out: &mut Outputs,
    ) {
        if self.last_rx_us.is_some() && !self.link_up(now_us) && !self.link_lost {
            self.link_lost = true;
            self.silent_since_status = true;
            self.edges.link_lost = true;
            out.event(Event::AutopilotLinkLost);
        }
        if now_us >= self.next_heartbeat_us {
            out.heartbeat = true;
            self.next_heartbeat_us = now_us + self.heartbeat_period_us;
        }
        if self.streams_pending && self.link_up(now_us) {
            self.streams_pending = false;
            for s in self.streams.clone() {
                // MAVLink's interval -1 stops a stream.
                let interval_us = if s.rate_hz > 0.0 { 1e6 / s.rate_hz } else { -1.0 };
                self.submit(
                    self.command(
                        MAV_CMD_SET_MESSAGE_INTERVAL,
                        [f32::from(s.message_id), interval_us, 0.0],
                    ),
                    out,
                );
            }
        }
        match setpoint {
            Some(sp) => {
                if self.stream_since_us.is_none() {
                    self.stream_since_us = Some(now_us);
                    self.setpoints.restart();
                }
                if self.setpoints.take(now_us) {
                    out.offboard_control_mode = Some(OffboardControlMode {
                        timestamp: now_us,
                        position: true,
                        ..OffboardControlMode::default()
                    });
                    out.trajectory_setpoint = Some(TrajectorySetpoint {
                        timestamp: now_us,
                        ..*sp
                    });
                }
            }
            None => self.stream_since_us = None,
        }
        self.reconcile(now_us, intent, landed, out);
        self.send_commands(now_us, out);
        let mut wake = self.next_heartbeat_us;
        if self.stream_since_us.is_some() {
            wake = wake.min(self.setpoints.deadline_us());
        }
        if let Some(f) = self.in_flight {
            wake = wake.min(f.sent_us + self.ack_timeout_us);
        }
        if let Some(t) = self.last_rx_us
            && !self.link_lost
        {
            wake = wake.min(t + self.link_timeout_us + 1);
        }
        out.wake_at(wake);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::proto::msg::VehicleCommandAck as Ack;

    /// A scripted PX4: answers commands, enforces the OFFBOARD setpoint rule, reboots, loses
    /// acks, lets the RC switch modes, and goes silent on request.
    pub(crate) struct FakePx4 {
        pub sysid: u8,
        pub clock_us: u64,
        pub armed: bool,
        pub nav_state: u8,
        pub deny_arms: u32,
        pub drop_acks: u32,
        pub silent: bool,
        pub setpoints: heapless::Deque<u64, 64>,
        pub received: heapless::Vec<VehicleCommand, 64>,
    }

    impl FakePx4 {
        pub(crate) fn new(sysid: u8) -> Self {
            Self {
                sysid,
                clock_us: 5_000_000,
                armed: false,
                nav_state: VehicleStatus::NAVIGATION_STATE_POSCTL,
                deny_arms: 0,
                drop_acks: 0,
                silent: false,
                setpoints: heapless::Deque::new(),
                received: heapless::Vec::new(),
            }
        }

        fn ack(&mut self, command: u32, result: u8) -> Option<Ack> {
            if self.drop_acks > 0 {
                self.drop_acks -= 1;
                return None;
            }
            Some(Ack {
                timestamp: self.clock_us,
                command,
                result,
                target_system: self.sysid,
                ..Ack::default()
            })
        }

        /// PX4: setpoints at more than 2 Hz over the last second.
        fn stream_ok(&self) -> bool {
            let recent = self
                .setpoints
                .iter()
                .filter(|t| self.clock_us.saturating_sub(**t) <= 1_000_000)
                .count();
            recent > 2 && self.setpoints.front().is_some_and(|t| self.clock_us - t >= 1_000_000)
        }

        /// One tick: takes the session's outputs, returns the acks.
        pub(crate) fn exchange(&mut self, dt_us: u64, out: &Outputs) -> heapless::Vec<Ack, 8> {
            self.clock_us += dt_us;
            let mut acks = heapless::Vec::new();
            if out.trajectory_setpoint.is_some() {
                if self.setpoints.is_full() {
                    self.setpoints.pop_front();
                }
                let _ = self.setpoints.push_back(self.clock_us);
            }
            if self.silent {
                return acks;
            }
            for c in &out.vehicle_commands {
                let _ = self.received.push(*c);
                let result = if c.command == u32::from(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM) {
                    if c.param1 == 1.0 && self.deny_arms > 0 {
                        self.deny_arms -= 1;
                        Ack::VEHICLE_CMD_RESULT_DENIED
                    } else {
                        self.armed = c.param1 == 1.0;
                        Ack::VEHICLE_CMD_RESULT_ACCEPTED
                    }
                } else if c.command == u32::from(VehicleCommand::VEHICLE_CMD_DO_SET_MODE) {
                    match (c.param2 as u8, c.param3 as u8) {
                        (PX4_MAIN_MODE_OFFBOARD, _) if self.stream_ok() => {
                            self.nav_state = VehicleStatus::NAVIGATION_STATE_OFFBOARD;
                            Ack::VEHICLE_CMD_RESULT_ACCEPTED
                        }
                        (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND) => {
                            self.nav_state = VehicleStatus::NAVIGATION_STATE_AUTO_LAND;
                            Ack::VEHICLE_CMD_RESULT_ACCEPTED
                        }
                        _ => Ack::VEHICLE_CMD_RESULT_DENIED,
                    }
                } else {
                    Ack::VEHICLE_CMD_RESULT_ACCEPTED
                };
                if let Some(a) = self.ack(c.command, result) {
                    let _ = acks.push(a);
                }
            }
            acks
        }

        pub(crate) fn status(&self) -> VehicleStatus {
            VehicleStatus {
                timestamp: self.clock_us,
                arming_state: if self.armed {
                    VehicleStatus::ARMING_STATE_ARMED
                } else {
                    VehicleStatus::ARMING_STATE_DISARMED
                },
                nav_state: self.nav_state,
                system_id: self.sysid,
                ..VehicleStatus::default()
            }
        }

        pub(crate) fn reboot(&mut self) {
            self.clock_us = 1_000_000;
            self.armed = false;
            self.nav_state = VehicleStatus::NAVIGATION_STATE_POSCTL;
            self.setpoints.clear();
        }
    }

    struct Rig {
        session: Session,
        px4: FakePx4,
        now_us: u64,
        out: Outputs,
        log: heapless::Vec<Event, 128>,
        sent: heapless::Vec<VehicleCommand, 128>,
    }

    impl Rig {
        fn new() -> Self {
            Self {
                session: Session::new(&CoreConfig::default()),
                px4: FakePx4::new(1),
                now_us: 0,
                out: Outputs::default(),
                log: heapless::Vec::new(),
                sent: heapless::Vec::new(),
            }
        }

        /// One 10 ms tick of autopilot -> session -> autopilot.
        fn tick(&mut self, intent: AutopilotIntent, landed: bool) {
            let dt_us = 10_000;
            self.now_us += dt_us;
            let acks = self.px4.exchange(dt_us, &self.out);
            self.out.clear();
            if !self.px4.silent {
                let status = self.px4.status();
                self.session
                    .handle_telemetry(self.now_us, self.px4.clock_us, &mut self.out);
                self.session.handle_status(self.now_us, &status, &mut self.out);
                for a in &acks {
                    self.session.handle_ack(self.now_us, a, &mut self.out);
                }
            }
            let sp = TrajectorySetpoint::default();
            let stream = !matches!(
                intent,
                AutopilotIntent::Idle | AutopilotIntent::Land | AutopilotIntent::Terminate
            );
            self.session
                .poll(self.now_us, intent, stream.then_some(&sp), landed, &mut self.out);
            for e in &self.out.events {
                let _ = self.log.push(*e);
            }
            for c in &self.out.vehicle_commands {
                let _ = self.sent.push(*c);
            }
        }

        fn run(&mut self, seconds: f32, intent: AutopilotIntent) {
            for _ in 0..(seconds * 100.0) as usize {
                self.tick(intent, false);
            }
        }

        fn count(&self, command: u16) -> usize {
            self.sent.iter().filter(|c| c.command == u32::from(command)).count()
        }
    }

    #[test]
    fn requests_streams_and_sends_heartbeats_once_connected() {
        let mut r = Rig::new();
        r.run(2.0, AutopilotIntent::Idle);
        let intervals: heapless::Vec<(f32, f32), MAX_STREAMS> = r
            .sent
            .iter()
            .filter(|c| c.command == MAV_CMD_SET_MESSAGE_INTERVAL)
            .map(|c| (c.param1, c.param2))
            .collect();
        assert_eq!(
            intervals.as_slice(),
            &[
                (331.0, 20_000.0),
                (30.0, -1.0),
                (31.0, -1.0),
                (32.0, -1.0),
                (245.0, 200_000.0),
                (147.0, 1_000_000.0),
                (105.0, -1.0),
                (1.0, -1.0),
                (2.0, -1.0),
                (111.0, -1.0)
            ]
        );
        assert!(r.session.link_up(r.now_us));
    }

    #[test]
    fn streams_setpoints_at_the_configured_rate() {
        let mut r = Rig::new();
        let mut n = 0;
        for _ in 0..300 {
            r.tick(AutopilotIntent::Keep, false);
            n += usize::from(r.out.trajectory_setpoint.is_some());
            assert_eq!(
                r.out.trajectory_setpoint.is_some(),
                r.out.offboard_control_mode.is_some()
            );
        }
        // 30 Hz for 3 s on 10 ms ticks: each goes with the tick up to 8 ms before it is due, so the
        // rate holds.
        assert!((89..=91).contains(&n), "{n} setpoints in 3 s");
        assert!(r.out.offboard_control_mode.is_none_or(|m| m.position && !m.velocity));
    }

    #[test]
    fn arming_refused_then_accepted_and_offboard_after_warmup() {
        let mut r = Rig::new();
        r.px4.deny_arms = 2;
        r.run(4.0, AutopilotIntent::ArmAndOffboard);
        assert!(r.session.armed() && r.session.in_offboard());
        let arms = r.count(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM);
        assert_eq!(arms, 3, "two refusals, then accepted");
        assert_eq!(
            r.session.last_rejection(),
            Some((
                u32::from(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM),
                Ack::VEHICLE_CMD_RESULT_DENIED
            ))
        );
        let mode = r
            .sent
            .iter()
            .find(|c| c.command == u32::from(VehicleCommand::VEHICLE_CMD_DO_SET_MODE));
        // DO_SET_MODE: param1 custom-mode flag, param2 main mode, param3 sub mode.
        assert_eq!(mode.map(|c| (c.param1, c.param2, c.param3)), Some((1.0, 6.0, 0.0)));
    }

    #[test]
    fn offboard_is_not_requested_before_the_stream_has_run() {
        let mut r = Rig::new();
        r.run(1.0, AutopilotIntent::ArmAndOffboard);
        assert_eq!(r.count(VehicleCommand::VEHICLE_CMD_DO_SET_MODE), 0);
        assert!(r.session.armed() && !r.session.in_offboard());
    }

    #[test]
    fn lost_ack_is_retried_with_confirmation_incremented() {
        let mut r = Rig::new();
        r.run(0.5, AutopilotIntent::Idle);
        r.sent.clear();
        r.px4.drop_acks = 1;
        r.run(2.0, AutopilotIntent::ArmAndOffboard);
        let arms: heapless::Vec<&VehicleCommand, 8> = r
            .sent
            .iter()
            .filter(|c| c.command == u32::from(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM))
            .collect();
        assert_eq!(arms.len(), 2);
        assert_eq!((arms[0].confirmation, arms[1].confirmation), (0, 1));
        // Resent after the 0.5 s ack timeout.
        assert_eq!(arms[1].timestamp - arms[0].timestamp, 500_000);
        assert!(r.session.armed());
    }

    #[test]
    fn command_gives_up_after_max_attempts() {
        let mut r = Rig::new();
        r.run(0.2, AutopilotIntent::Idle);
        r.px4.drop_acks = 100;
        r.run(4.0, AutopilotIntent::ArmAndOffboard);
        assert!(
            r.log
                .iter()
                .any(|e| matches!(e, Event::CommandTimedOut { attempts: 5, .. }))
        );
    }

    #[test]
    fn reboot_is_detected_and_streams_are_requested_again() {
        let mut r = Rig::new();
        r.run(3.0, AutopilotIntent::ArmAndOffboard);
        assert!(r.session.in_offboard());
        r.session.take_edges();
        r.sent.clear();
        r.px4.reboot();
        r.tick(AutopilotIntent::ArmAndOffboard, false);
        assert!(r.session.take_edges().rebooted);
        assert!(r.log.contains(&Event::AutopilotRebooted));
        assert!(!r.session.armed());
        r.run(0.5, AutopilotIntent::Keep);
        assert_eq!(
            r.sent
                .iter()
                .filter(|c| c.command == MAV_CMD_SET_MESSAGE_INTERVAL)
                .count(),
            crate::config::DEFAULT_STREAMS.len()
        );
    }

    #[test]
    fn rc_mode_change_is_detected_and_not_fought() {
        let mut r = Rig::new();
        r.run(3.0, AutopilotIntent::ArmAndOffboard);
        r.session.take_edges();
        r.sent.clear();
        r.px4.nav_state = VehicleStatus::NAVIGATION_STATE_POSCTL;
        r.tick(AutopilotIntent::Offboard, false);
        assert!(r.session.take_edges().mode_taken);
        assert!(r.session.taken_over());
        r.run(3.0, AutopilotIntent::Offboard);
        assert_eq!(
            r.count(VehicleCommand::VEHICLE_CMD_DO_SET_MODE),
            0,
            "the pilot has control"
        );
        r.px4.nav_state = VehicleStatus::NAVIGATION_STATE_OFFBOARD;
        r.tick(AutopilotIntent::Keep, false);
        assert!(r.session.take_edges().offboard_restored);
        assert!(r.log.contains(&Event::OffboardRestored));
    }

    #[test]
    fn commanded_landing_is_not_mistaken_for_the_rc() {
        let mut r = Rig::new();
        r.run(3.0, AutopilotIntent::ArmAndOffboard);
        r.session.take_edges();
        r.run(1.0, AutopilotIntent::Land);
        assert_eq!(r.session.nav_state(), VehicleStatus::NAVIGATION_STATE_AUTO_LAND);
        assert!(!r.session.take_edges().mode_taken);
        let land = r
            .sent
            .iter()
            .rev()
            .find(|c| c.command == u32::from(VehicleCommand::VEHICLE_CMD_DO_SET_MODE));
        assert_eq!(land.map(|c| (c.param2, c.param3)), Some((4.0, 6.0)));
        for _ in 0..200 {
            r.tick(AutopilotIntent::Land, true);
        }
        assert!(!r.session.armed(), "disarmed once landed");
    }

    #[test]
    fn link_loss_is_detected_and_restored() {
        let mut r = Rig::new();
        r.run(1.0, AutopilotIntent::Keep);
        r.session.take_edges();
        r.px4.silent = true;
        r.run(0.9, AutopilotIntent::Keep);
        assert!(!r.session.take_edges().link_lost);
        r.run(0.2, AutopilotIntent::Keep);
        assert!(r.session.take_edges().link_lost);
        assert!(!r.session.link_up(r.now_us));
        r.px4.silent = false;
        r.tick(AutopilotIntent::Keep, false);
        assert!(r.session.take_edges().link_restored);
    }

    #[test]
    fn failsafe_mode_after_a_link_loss_is_not_a_takeover_and_offboard_is_asked_again() {
        let mut r = Rig::new();
        r.run(3.0, AutopilotIntent::ArmAndOffboard);
        assert!(r.session.in_offboard());
        r.session.take_edges();
        // The link goes silent; PX4's offboard-loss failsafe switches to Hold meanwhile.
        r.px4.silent = true;
        r.run(1.5, AutopilotIntent::Offboard);
        r.px4.nav_state = VehicleStatus::NAVIGATION_STATE_AUTO_LOITER;
        r.px4.silent = false;
        let modes_before = r.count(VehicleCommand::VEHICLE_CMD_DO_SET_MODE);
        r.run(2.0, AutopilotIntent::Offboard);
        let edges = r.session.take_edges();
        assert!(edges.link_lost && edges.link_restored && !edges.mode_taken);
        assert!(!r.session.taken_over());
        assert!(r.count(VehicleCommand::VEHICLE_CMD_DO_SET_MODE) > modes_before);
        assert!(r.session.in_offboard());
        // Without a silence, the same change is the pilot's.
        r.px4.nav_state = VehicleStatus::NAVIGATION_STATE_POSCTL;
        r.run(0.5, AutopilotIntent::Offboard);
        assert!(r.session.take_edges().mode_taken && r.session.taken_over());
    }

    #[test]
    fn termination_is_sent_until_accepted() {
        let mut r = Rig::new();
        r.run(0.5, AutopilotIntent::Idle);
        r.px4.drop_acks = 2;
        r.run(3.0, AutopilotIntent::Terminate);
        let t = r.count(VehicleCommand::VEHICLE_CMD_DO_FLIGHTTERMINATION);
        assert_eq!(t, 3);
        assert!(r.log.contains(&Event::CommandAccepted { command: 185 }));
    }

    #[test]
    fn acks_for_other_clients_are_ignored() {
        let mut r = Rig::new();
        r.run(0.2, AutopilotIntent::Idle);
        r.px4.drop_acks = 100;
        r.tick(AutopilotIntent::ArmAndOffboard, false);
        let arm = u32::from(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM);
        let foreign = Ack {
            command: arm,
            result: Ack::VEHICLE_CMD_RESULT_DENIED,
            target_system: 255,
            ..Ack::default()
        };
        r.session.handle_ack(r.now_us, &foreign, &mut r.out);
        assert_eq!(r.session.last_rejection(), None);
        let ours = Ack {
            target_system: 1,
            ..foreign
        };
        r.session.handle_ack(r.now_us, &ours, &mut r.out);
        assert_eq!(r.session.last_rejection(), Some((arm, Ack::VEHICLE_CMD_RESULT_DENIED)));
    }
}
