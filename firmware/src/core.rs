//! [`Core`]: the phases, formation, trajectory, offboard session, coordination and failsafes
//! joined into one sans-I/O step: `step(now_us, &inputs) -> &outputs`.
//!
//! The core reads no clock and does no I/O; the caller feeds it messages and the time and
//! sends what comes out. Same inputs at the same times give the same outputs, bit for bit,
//! which is what log replay and lockstep simulation rely on.

use embedded_hal::digital::OutputPin;
use nalgebra::Vector3;

use crate::cadence::Cadence;
use crate::config::{ConfigError, CoreConfig, secs_to_us};
use crate::coordination::Peers;
use crate::formation::{DroneSetpoint, Formation, LoadReference, clamp_min_height, distance_violation};
use crate::log::Event;
use crate::offboard::Session;
use crate::phase::{Guards, Phase, PhaseMachine, SetpointSource, Transition};
use crate::proto::msg::{
    AnyMessage, BatteryStatus, FlightPhase, FormationReference, GroundCommand as GroundCommandMsg, LoadPoseEstimate,
    OffboardControlMode, PeerStatus, TrajectorySetpoint, VehicleAttitude, VehicleCommand, VehicleCommandAck,
    VehicleLandDetected, VehicleLocalPosition, VehicleOdometry, VehicleStatus,
};
use crate::safety::{Alarms, Safety};
use crate::trajectory::Trajectory;

pub const MAX_PEER_INPUTS: usize = 16;
pub const MAX_ACK_INPUTS: usize = 8;
pub const MAX_GROUND_INPUTS: usize = 4;
pub const MAX_COMMAND_OUTPUTS: usize = 8;
pub const MAX_EVENT_OUTPUTS: usize = 16;
/// Lift of the load reference over which the cable-pull feed-forward ramps in.
const CABLE_TAKEUP_M: f32 = 0.2;
/// A longer gap between steps (a stalled caller) advances the references by this much only.
const MAX_DT_S: f32 = 0.5;

/// What the ground station (or a pilot's switch) asks of the formation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum GroundCommand {
    /// Leave Setup: arm and take off.
    Start,
    /// Fly the configured trajectory (from Hover).
    Mission,
    /// Stop the trajectory and hover.
    StopMission,
    /// Lower the load and land.
    Land,
    Hold,
    /// Leave Hold for the interrupted phase.
    Resume,
    Kill,
}

impl GroundCommand {
    pub const ALL: [GroundCommand; 7] = [
        GroundCommand::Start,
        GroundCommand::Mission,
        GroundCommand::StopMission,
        GroundCommand::Land,
        GroundCommand::Hold,
        GroundCommand::Resume,
        GroundCommand::Kill,
    ];

    /// The `GroundCommand::COMMAND_*` code of the proto message that carries it.
    pub fn code(self) -> u8 {
        match self {
            GroundCommand::Start => GroundCommandMsg::COMMAND_START,
            GroundCommand::Mission => GroundCommandMsg::COMMAND_MISSION,
            GroundCommand::StopMission => GroundCommandMsg::COMMAND_STOP_MISSION,
            GroundCommand::Land => GroundCommandMsg::COMMAND_LAND,
            GroundCommand::Hold => GroundCommandMsg::COMMAND_HOLD,
            GroundCommand::Resume => GroundCommandMsg::COMMAND_RESUME,
            GroundCommand::Kill => GroundCommandMsg::COMMAND_KILL,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.code() == code)
    }
}

/// Everything that arrived since the last step; `None` or empty where nothing did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Inputs {
    pub vehicle_status: Option<VehicleStatus>,
    pub local_position: Option<VehicleLocalPosition>,
    pub odometry: Option<VehicleOdometry>,
    pub attitude: Option<VehicleAttitude>,
    pub land_detected: Option<VehicleLandDetected>,
    pub battery: Option<BatteryStatus>,
    pub command_acks: heapless::Vec<VehicleCommandAck, MAX_ACK_INPUTS>,
    pub peers: heapless::Vec<PeerStatus, MAX_PEER_INPUTS>,
    pub ground: heapless::Vec<GroundCommand, MAX_GROUND_INPUTS>,
    pub load_estimate: Option<LoadPoseEstimate>,
    /// The hardware kill switch (see [`crate::safety::KillSwitch`]).
    pub kill_switch: bool,
}

/// What [`Inputs::accept`] did with a received message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// It goes into the next step.
    Taken,
    /// Not an input of the core: an output, a marker observation, a peer's phase, our own echo.
    NotAnInput,
    /// A ground command for another drone.
    NotForUs,
    /// A ground command code the core does not know.
    UnknownCommand(u8),
    /// The next step's list of these is full: dropped.
    Full,
}

impl Inputs {
    /// Files one received message where the next step reads it (the latest of each telemetry
    /// topic wins). The daemon and the replay of its log both go through here, so they build the
    /// same steps from the same messages.
    pub fn accept(&mut self, message: &AnyMessage, drone_id: u8) -> Accepted {
        match *message {
            AnyMessage::VehicleStatus(s) => self.vehicle_status = Some(s),
            AnyMessage::VehicleLocalPosition(p) => self.local_position = Some(p),
            AnyMessage::VehicleOdometry(o) => self.odometry = Some(o),
            AnyMessage::VehicleAttitude(a) => self.attitude = Some(a),
            AnyMessage::VehicleLandDetected(l) => self.land_detected = Some(l),
            AnyMessage::BatteryStatus(b) => self.battery = Some(b),
            AnyMessage::LoadPoseEstimate(e) => self.load_estimate = Some(e),
            AnyMessage::VehicleCommandAck(a) => return taken_unless_full(self.command_acks.push(a)),
            AnyMessage::PeerStatus(p) if p.drone_id != drone_id => return taken_unless_full(self.peers.push(p)),
            AnyMessage::GroundCommand(g) => {
                if g.target_drone != 0 && g.target_drone != drone_id {
                    return Accepted::NotForUs;
                }
                let Some(command) = GroundCommand::from_code(g.command) else {
                    return Accepted::UnknownCommand(g.command);
                };
                return taken_unless_full(self.ground.push(command));
            }
            _ => return Accepted::NotAnInput,
        }
        Accepted::Taken
    }
}

fn taken_unless_full<T>(pushed: Result<(), T>) -> Accepted {
    if pushed.is_ok() {
        Accepted::Taken
    } else {
        Accepted::Full
    }
}

/// What to send after a step; `None` or empty where there is nothing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    /// To the autopilot (COMMAND_LONG over MAVLink).
    pub vehicle_commands: heapless::Vec<VehicleCommand, MAX_COMMAND_OUTPUTS>,
    /// To the autopilot with every setpoint (SET_POSITION_TARGET_LOCAL_NED over MAVLink).
    pub offboard_control_mode: Option<OffboardControlMode>,
    /// In the autopilot's local NED frame.
    pub trajectory_setpoint: Option<TrajectorySetpoint>,
    /// Time to send our HEARTBEAT to the autopilot.
    pub heartbeat: bool,
    /// To the peers.
    pub peer_status: Option<PeerStatus>,
    /// To the peers and the log, on every phase change.
    pub flight_phase: Option<FlightPhase>,
    /// To the log, with every setpoint (world frame).
    pub formation_reference: Option<FormationReference>,
    pub events: heapless::Vec<Event, MAX_EVENT_OUTPUTS>,
    /// Call `step` again by this time at the latest.
    pub next_wake_us: u64,
    /// Events that did not fit in `events`.
    pub events_dropped: u16,
}

impl Outputs {
    pub fn clear(&mut self) {
        self.vehicle_commands.clear();
        self.offboard_control_mode = None;
        self.trajectory_setpoint = None;
        self.heartbeat = false;
        self.peer_status = None;
        self.flight_phase = None;
        self.formation_reference = None;
        self.events.clear();
        self.next_wake_us = u64::MAX;
        self.events_dropped = 0;
    }

    /// The step's messages in the one order they are sent and logged (the daemon, a log's
    /// replay and a lockstep flight alike): vehicle commands, offboard control mode (before the
    /// setpoint it goes with), trajectory setpoint, peer status, flight phase, formation reference.
    pub fn messages(&self) -> impl Iterator<Item = AnyMessage> + '_ {
        self.vehicle_commands
            .iter()
            .map(|&c| AnyMessage::VehicleCommand(c))
            .chain(self.offboard_control_mode.map(AnyMessage::OffboardControlMode))
            .chain(self.trajectory_setpoint.map(AnyMessage::TrajectorySetpoint))
            .chain(self.peer_status.map(AnyMessage::PeerStatus))
            .chain(self.flight_phase.map(AnyMessage::FlightPhase))
            .chain(self.formation_reference.map(AnyMessage::FormationReference))
    }

    pub fn event(&mut self, event: Event) {
        if self.events.push(event).is_err() {
            self.events_dropped = self.events_dropped.saturating_add(1);
        }
    }

    pub(crate) fn command(&mut self, command: VehicleCommand) {
        if self.vehicle_commands.push(command).is_err() {
            self.event(Event::CommandDropped {
                command: command.command,
            });
        }
    }

    pub(crate) fn wake_at(&mut self, t_us: u64) {
        self.next_wake_us = self.next_wake_us.min(t_us);
    }
}

/// Ground commands waiting for their guard; all but Kill are dropped on a phase change.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Requests {
    start: bool,
    mission: bool,
    stop_mission: bool,
    land: bool,
    hold: bool,
    resume: bool,
    kill: bool,
}

/// One drone's portable flight core.
#[derive(Debug, Clone, PartialEq)]
pub struct Core {
    config: CoreConfig,
    slot: u8,
    origin_ned: Vector3<f32>,
    machine: PhaseMachine,
    session: Session,
    peers: Peers,
    safety: Safety,
    formation: Formation,
    trajectory: Trajectory,
    requests: Requests,
    ready: u16,
    position_ned: Option<Vector3<f32>>,
    velocity_ned: Vector3<f32>,
    yaw_rad: f32,
    /// The autopilot's attitude (w, x, y, z), once it has sent one: the peers' estimators place
    /// this drone's marker observations with it.
    attitude_q: Option<[f32; 4]>,
    landed: bool,
    battery_remaining: f32,
    alarms: Alarms,
    load_start: Option<(Vector3<f32>, f32)>,
    load_ref: LoadReference,
    slack_m: f32,
    slack_rate_m_s: f32,
    reference_stopped: bool,
    height_clamped: bool,
    arming_setpoint: Option<TrajectorySetpoint>,
    hold_setpoint: Option<TrajectorySetpoint>,
    last_setpoint: Option<TrajectorySetpoint>,
    last_step_us: Option<u64>,
    sequence: u32,
    status: Cadence,
    outputs: Outputs,
}

fn yaw_of(q: &[f32; 4]) -> f32 {
    let [w, x, y, z] = *q;
    libm::atan2f(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
}

fn finite3(v: &[f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Core {
    /// A core for one drone; the configuration is validated first.
    pub fn new(config: CoreConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let formation = Formation::new(&config.formation, config.drones);
        let load_ref = LoadReference::at_rest(Vector3::zeros(), 0.0);
        Ok(Self {
            slot: config.drone_id - 1,
            origin_ned: Vector3::from(config.mission.local_origin_ned_m),
            machine: PhaseMachine::new(),
            session: Session::new(&config),
            peers: Peers::new(&config),
            safety: Safety::new(&config),
            formation,
            trajectory: Trajectory::new(&config.trajectory),
            requests: Requests::default(),
            ready: 0,
            position_ned: None,
            velocity_ned: Vector3::zeros(),
            yaw_rad: 0.0,
            attitude_q: None,
            landed: true,
            battery_remaining: -1.0,
            alarms: Alarms::default(),
            load_start: None,
            load_ref,
            slack_m: 0.0,
            slack_rate_m_s: 0.0,
            reference_stopped: false,
            height_clamped: false,
            arming_setpoint: None,
            hold_setpoint: None,
            last_setpoint: None,
            last_step_us: None,
            sequence: 0,
            status: Cadence::new(secs_to_us(config.coordination.status_period_s)),
            outputs: Outputs::default(),
            config,
        })
    }

    pub fn config(&self) -> &CoreConfig {
        &self.config
    }

    pub fn phase(&self) -> Phase {
        self.machine.phase()
    }

    pub fn phase_machine(&self) -> &PhaseMachine {
        &self.machine
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Armed and not landed, as the autopilot last reported (what a shutdown policy asks).
    pub fn airborne(&self) -> bool {
        self.session.armed() && !self.landed
    }

    pub fn peers(&self) -> &Peers {
        &self.peers
    }

    /// This drone's `PeerStatus::READY_*` flags.
    pub fn ready_flags(&self) -> u16 {
        self.ready
    }

    /// The load reference the formation follows (world frame).
    pub fn load_reference(&self) -> &LoadReference {
        &self.load_ref
    }

    /// The outputs of the last step.
    pub fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    /// The load estimate in use: the estimator's, or the quasi-static one (the load hanging
    /// where the formation holds it) when that is invalid or stale.
    pub fn load_estimate(&self, now_us: u64) -> LoadPoseEstimate {
        let mut qs = LoadPoseEstimate {
            timestamp: now_us,
            timestamp_sample: now_us,
            drone_id: self.config.drone_id,
            source: LoadPoseEstimate::SOURCE_QUASI_STATIC,
            position: self.load_ref.position_ned.into(),
            q: self.load_ref.q_wxyz(),
            ..LoadPoseEstimate::default()
        };
        if self.machine.phase().carries_load()
            && let Some(p) = self.position_ned
        {
            qs.position = self
                .formation
                .load_from_drone(p, self.load_ref.yaw_rad, self.slot)
                .into();
        }
        self.safety.load_estimate(now_us, qs)
    }

    /// One tick: takes what arrived, returns what to send.
    pub fn step(&mut self, now_us: u64, inputs: &Inputs) -> &Outputs {
        let mut out = core::mem::take(&mut self.outputs);
        out.clear();
        let dt_s = match self.last_step_us {
            Some(t) => (now_us.saturating_sub(t) as f32 * 1e-6).min(MAX_DT_S),
            None => 0.0,
        };
        self.last_step_us = Some(now_us);
        self.take_inputs(now_us, inputs, &mut out);
        self.peers.poll(now_us, |e| out.event(e));
        let holding = self.machine.phase() == Phase::Hold;
        self.alarms = self.safety.poll(
            now_us,
            self.session.link_up(now_us),
            self.peers.any_lost(now_us),
            holding,
            &mut out,
        );
        let guards = self.guards(now_us);
        let transition = self.machine.step(now_us, &guards);
        if let Some(t) = transition {
            self.enter(now_us, t, &mut out);
        }
        self.update_reference(dt_s, now_us, &mut out);
        let setpoint = self.setpoint(&mut out);
        let intent = self.machine.output().autopilot;
        self.session
            .poll(now_us, intent, setpoint.as_ref(), self.landed, &mut out);
        if out.trajectory_setpoint.is_some() {
            self.last_setpoint = setpoint;
            out.formation_reference = Some(FormationReference {
                timestamp: now_us,
                position: self.load_ref.position_ned.into(),
                q: self.load_ref.q_wxyz(),
                velocity: self.load_ref.velocity_ned.into(),
                acceleration: self.load_ref.acceleration_ned.into(),
                yawspeed: self.load_ref.yawspeed_rad_s,
            });
        }
        // A phase change is announced at once, and the status schedule runs on from there.
        if transition.is_some() {
            self.status.restart();
        }
        if self.status.take(now_us) {
            out.peer_status = Some(self.peer_status(now_us));
        }
        out.wake_at(self.status.deadline_us());
        self.outputs = out;
        &self.outputs
    }

    fn take_inputs(&mut self, now_us: u64, inputs: &Inputs, out: &mut Outputs) {
        if let Some(a) = &inputs.attitude {
            self.session.handle_telemetry(now_us, a.timestamp, out);
            if a.q.iter().all(|v| v.is_finite()) {
                self.yaw_rad = yaw_of(&a.q);
                self.attitude_q = Some(a.q);
            }
        }
        if let Some(p) = &inputs.local_position {
            self.session.handle_telemetry(now_us, p.timestamp, out);
            let local = [p.x, p.y, p.z];
            if p.xy_valid && p.z_valid && finite3(&local) {
                self.position_ned = Some(Vector3::from(local) + self.origin_ned);
                if p.v_xy_valid && p.v_z_valid && finite3(&[p.vx, p.vy, p.vz]) {
                    self.velocity_ned = Vector3::new(p.vx, p.vy, p.vz);
                }
                if p.heading.is_finite() {
                    self.yaw_rad = p.heading;
                }
            }
        }
        if let Some(o) = &inputs.odometry {
            self.session.handle_telemetry(now_us, o.timestamp, out);
            // A world-FRD pose (arbitrary heading) is not ours to interpret.
            if let Some(position) = o.position_ned() {
                self.position_ned = Some(Vector3::from(position) + self.origin_ned);
                if let Some(q) = o.attitude() {
                    self.yaw_rad = yaw_of(&q);
                    self.attitude_q = Some(q);
                }
                if let Some(v) = o.velocity_ned() {
                    self.velocity_ned = Vector3::from(v);
                }
            }
        }
        // After the clocked telemetry, so a reboot is known before the mode it reboots into.
        if let Some(s) = &inputs.vehicle_status {
            self.session.handle_status(now_us, s, out);
        }
        for a in &inputs.command_acks {
            self.session.handle_ack(now_us, a, out);
        }
        if let Some(l) = &inputs.land_detected {
            self.landed = l.landed;
        }
        if let Some(b) = &inputs.battery {
            self.session.handle_telemetry(now_us, b.timestamp, out);
            self.battery_remaining = b.remaining;
            self.safety.handle_battery(now_us, b, out);
        }
        if let Some(e) = &inputs.load_estimate {
            self.safety.handle_estimate(now_us, e);
        }
        for p in &inputs.peers {
            if self.peers.handle(now_us, p) == crate::coordination::Receipt::NotAPeer
                && p.drone_id != self.config.drone_id
            {
                out.event(Event::UnknownPeer { drone_id: p.drone_id });
            }
        }
        for c in &inputs.ground {
            self.request(*c, out);
        }
        if inputs.kill_switch {
            self.requests.kill = true;
        }
    }

    fn request(&mut self, command: GroundCommand, out: &mut Outputs) {
        use Phase::*;
        let phase = self.machine.phase();
        let r = &mut self.requests;
        let applies = match command {
            GroundCommand::Kill => {
                r.kill = true;
                true
            }
            GroundCommand::Start => {
                r.start = phase == Setup;
                r.start
            }
            GroundCommand::Mission => {
                r.mission = phase == Hover;
                phase == Hover
            }
            GroundCommand::StopMission => {
                r.stop_mission = phase == Mission;
                phase == Mission
            }
            GroundCommand::Land => {
                r.land = !matches!(phase, Setup | Landing | Kill);
                r.land
            }
            GroundCommand::Hold => {
                r.hold = !matches!(phase, Setup | Hold | Kill);
                r.hold
            }
            GroundCommand::Resume => {
                r.resume = phase == Hold;
                r.resume
            }
        };
        if !applies {
            out.event(Event::CommandIgnored { phase });
        }
    }

    /// Sets or clears one of this drone's ready flags.
    fn flag(&mut self, flag: u16, on: bool) {
        if on {
            self.ready |= flag;
        } else {
            self.ready &= !flag;
        }
    }

    fn guards(&mut self, now_us: u64) -> Guards {
        use Phase::*;
        let phase = self.machine.phase();
        let edges = self.session.take_edges();
        let peer_hold = self.peers.take_hold_request();
        let a = self.alarms;
        let mut g = Guards::default();

        if self.requests.kill {
            g.kill = Some(FlightPhase::REASON_OPERATOR);
        } else if self.peers.any_in_phase(now_us, FlightPhase::PHASE_KILL) {
            g.kill = Some(FlightPhase::REASON_PEER);
        }
        g.rc_override = edges.mode_taken;
        g.hold = if edges.rebooted {
            Some(FlightPhase::REASON_AUTOPILOT_REBOOT)
        } else if a.autopilot_link_lost && self.session.connected() {
            Some(FlightPhase::REASON_AUTOPILOT_LINK_LOST)
        } else if a.peer_lost && !matches!(phase, Lowering | Landing) {
            // Lowering and landing are where a lost peer leads anyway: carry on.
            Some(FlightPhase::REASON_PEER_LOST)
        } else if self.requests.hold {
            Some(FlightPhase::REASON_OPERATOR)
        } else if peer_hold {
            Some(FlightPhase::REASON_PEER)
        } else {
            None
        };

        let setup = self.position_ned.is_some()
            && self.peers.all_fresh(now_us)
            && (self.requests.start || self.config.mission.auto_start);
        if phase == Setup {
            self.flag(PeerStatus::READY_SETUP, setup);
        }
        g.setup_done = setup && self.peers.all_ready(now_us, PeerStatus::READY_SETUP);

        if phase == Arming {
            self.flag(
                PeerStatus::READY_ARMED_OFFBOARD,
                self.session.armed() && self.session.in_offboard(),
            );
        }
        g.armed_offboard = self.ready & PeerStatus::READY_ARMED_OFFBOARD != 0
            && self.peers.all_ready(now_us, PeerStatus::READY_ARMED_OFFBOARD);

        if phase == TakeoffPreTension
            && let (Some(p), Some(sp)) = (self.position_ned, self.last_setpoint)
        {
            let target = Vector3::from(sp.position) + self.origin_ned;
            if (p - target).norm() <= self.config.mission.at_height_tolerance_m {
                self.flag(PeerStatus::READY_AT_HEIGHT, true);
            }
        }
        g.at_height =
            self.ready & PeerStatus::READY_AT_HEIGHT != 0 && self.peers.all_ready(now_us, PeerStatus::READY_AT_HEIGHT);
        g.tensioned =
            self.ready & PeerStatus::READY_TENSIONED != 0 && self.peers.all_ready(now_us, PeerStatus::READY_TENSIONED);

        // The load moves only when every peer carries it and none is holding.
        let peers_carrying = self.peers.all(now_us, |s| {
            s.ready_flags & PeerStatus::READY_TENSIONED != 0
                && matches!(
                    s.phase,
                    FlightPhase::PHASE_HOVER | FlightPhase::PHASE_MISSION | FlightPhase::PHASE_LOWERING
                )
        });
        // A peer's Mission carries along a drone that missed the command, but not one that has just
        // flown it: peers finish a tick or a status apart, and rejoining would restart the path.
        let mission_flown = self.ready & PeerStatus::READY_MISSION_DONE != 0;
        let mission_wanted =
            self.requests.mission || (!mission_flown && self.peers.any_in_phase(now_us, FlightPhase::PHASE_MISSION));
        g.mission_go = mission_wanted && peers_carrying && self.ready & PeerStatus::READY_TENSIONED != 0;
        g.mission_over = self.trajectory.is_done() || self.requests.stop_mission;

        let peer_landing = self.peers.any_in_phase(now_us, FlightPhase::PHASE_LOWERING)
            || self.peers.any_in_phase(now_us, FlightPhase::PHASE_LANDING);
        // Failsafe landings do not wait for the barrier: a lost peer can never be ready.
        g.land_go = if a.battery_low {
            Some(FlightPhase::REASON_BATTERY_LOW)
        } else if a.peer_lost_land {
            Some(FlightPhase::REASON_PEER_LOST)
        } else if (self.requests.land || peer_landing) && (!phase.carries_load() || peers_carrying) {
            Some(if self.requests.land {
                FlightPhase::REASON_OPERATOR
            } else {
                FlightPhase::REASON_PEER
            })
        } else if phase == Hold && (self.requests.land || peer_landing) {
            // From Hold every drone holds still; lowering together is the way down.
            Some(if self.requests.land {
                FlightPhase::REASON_OPERATOR
            } else {
                FlightPhase::REASON_PEER
            })
        } else {
            None
        };

        let load_down_here = self.ready & PeerStatus::READY_LOAD_DOWN != 0;
        g.load_down = load_down_here
            && if a.peer_lost {
                self.peers
                    .all_fresh_satisfy(now_us, |s| s.ready_flags & PeerStatus::READY_LOAD_DOWN != 0)
            } else {
                self.peers.all_ready(now_us, PeerStatus::READY_LOAD_DOWN)
            };
        let landed_disarmed = self.landed && !self.session.armed() && self.session.connected();
        if phase == Landing {
            self.flag(PeerStatus::READY_LANDED, landed_disarmed);
        }
        g.landed_disarmed = landed_disarmed;

        if phase == Hold {
            // A flight resumes only once the autopilot flies our setpoints again (after a link loss
            // PX4 may still be in its failsafe mode until OFFBOARD is granted again); before
            // takeoff, arming and OFFBOARD are what the resumed phase asks for itself.
            let autopilot_ready = self.session.in_offboard() || matches!(self.machine.resumes(), Setup | Arming);
            let cause_cleared = !a.autopilot_link_lost && !a.peer_lost && !self.session.taken_over() && autopilot_ready;
            let restored = self.machine.reason() == FlightPhase::REASON_RC_OVERRIDE && self.session.in_offboard();
            let wants = cause_cleared && (self.requests.resume || restored);
            self.flag(PeerStatus::READY_RESUME, wants);
            let resumes = self.machine.resumes().code();
            let peers_ready = self.peers.all(now_us, |s| {
                s.ready_flags & PeerStatus::READY_RESUME != 0 || s.phase == resumes
            });
            if wants && peers_ready {
                g.resume_go = Some(if self.requests.resume {
                    FlightPhase::REASON_OPERATOR
                } else {
                    FlightPhase::REASON_OFFBOARD_RESTORED
                });
            }
        }
        g
    }

    fn enter(&mut self, now_us: u64, t: Transition, out: &mut Outputs) {
        use Phase::*;
        out.event(Event::PhaseChanged {
            from: t.from,
            to: t.to,
            reason: t.reason,
        });
        out.flight_phase = Some(FlightPhase {
            timestamp: now_us,
            drone_id: self.config.drone_id,
            phase: t.to.code(),
            previous_phase: t.from.code(),
            reason: t.reason,
        });
        self.requests = Requests {
            kill: self.requests.kill,
            ..Requests::default()
        };
        self.flag(PeerStatus::READY_RESUME, false);
        self.reference_stopped = false;
        self.slack_rate_m_s = 0.0;
        self.load_ref.velocity_ned = Vector3::zeros();
        self.load_ref.acceleration_ned = Vector3::zeros();
        self.load_ref.yawspeed_rad_s = 0.0;
        self.load_ref.yaw_accel_rad_s2 = 0.0;
        match t.to {
            Setup => {
                self.ready = 0;
                self.load_start = None;
                self.last_setpoint = None;
            }
            Arming => {
                let start = self.load_start.unwrap_or_else(|| self.agree_load_start(now_us));
                self.load_start = Some(start);
                self.load_ref = LoadReference::at_rest(start.0, start.1);
                self.arming_setpoint = self.position_ned.map(|p| TrajectorySetpoint {
                    position: (p - self.origin_ned).into(),
                    yaw: self.yaw_rad,
                    ..TrajectorySetpoint::default()
                });
            }
            TakeoffPreTension => self.slack_m = self.config.mission.takeoff_lowering_m,
            Mission => {
                self.flag(PeerStatus::READY_MISSION_DONE, false);
                if t.from == Hover {
                    self.trajectory.start(self.load_ref.position_ned, self.load_ref.yaw_rad);
                }
            }
            Hold => {
                self.trajectory.advance(0.0, true);
                self.hold_setpoint = match (self.last_setpoint, self.position_ned) {
                    (Some(sp), _) => Some(TrajectorySetpoint {
                        velocity: [0.0; 3],
                        acceleration: [0.0; 3],
                        yawspeed: 0.0,
                        ..sp
                    }),
                    (None, Some(p)) => Some(TrajectorySetpoint {
                        position: (p - self.origin_ned).into(),
                        yaw: self.yaw_rad,
                        ..TrajectorySetpoint::default()
                    }),
                    (None, None) => None,
                };
            }
            _ => {}
        }
    }

    /// Where the load starts: from the config, else the centroid of the drones, yawed so that
    /// slot 0 points at drone 1; every drone computes the same from the same statuses.
    fn agree_load_start(&self, now_us: u64) -> (Vector3<f32>, f32) {
        let m = &self.config.mission;
        let own = self.position_ned.unwrap_or_else(Vector3::zeros);
        let mut sum = own;
        let mut n = 1.0;
        let mut first = (self.config.drone_id, own);
        for (id, p) in self.peers.positions(now_us) {
            sum += p;
            n += 1.0;
            if id < first.0 {
                first = (id, p);
            }
        }
        let centroid = sum / n;
        let xy = m.load_start_ned_m.unwrap_or([centroid.x, centroid.y]);
        let position = Vector3::new(xy[0], xy[1], m.load_rest_z_m);
        let yaw = m.load_start_yaw_rad.unwrap_or_else(|| {
            let d = first.1 - position;
            crate::formation::wrap_pi(libm::atan2f(d.y, d.x) - self.formation.slot_angle_rad(first.0 - 1))
        });
        (position, yaw)
    }

    /// Moves the load reference for the current phase.
    fn update_reference(&mut self, dt_s: f32, now_us: u64, out: &mut Outputs) {
        use Phase::*;
        let phase = self.machine.phase();
        let m = &self.config.mission;
        let rate = m.tension_rate_m_s;
        let rest_z = self.load_start.map_or(m.load_rest_z_m, |s| s.0.z);
        let top_z = rest_z - m.takeoff_height_m;
        let lowering = m.takeoff_lowering_m;

        let moving = matches!(phase, Tensioning | Mission | Lowering);
        let stopped = moving && self.distance_violated(now_us, out);
        self.reference_stopped = stopped;
        let dt_s = if stopped { 0.0 } else { dt_s };
        self.slack_rate_m_s = 0.0;
        match phase {
            Tensioning => {
                self.load_ref.velocity_ned = Vector3::zeros();
                if self.slack_m > 0.0 {
                    self.slack_m = (self.slack_m - rate * dt_s).max(0.0);
                    self.slack_rate_m_s = if stopped { 0.0 } else { -rate };
                } else if self.load_ref.position_ned.z > top_z {
                    self.load_ref.position_ned.z = (self.load_ref.position_ned.z - rate * dt_s).max(top_z);
                    self.load_ref.velocity_ned.z = if stopped { 0.0 } else { -rate };
                } else {
                    self.flag(PeerStatus::READY_TENSIONED, true);
                }
            }
            Mission => {
                self.trajectory.advance(dt_s, stopped);
                let mut r = self.trajectory.reference();
                // The load never goes below its resting height.
                if r.position_ned.z > rest_z {
                    r.position_ned.z = rest_z;
                    r.velocity_ned.z = r.velocity_ned.z.min(0.0);
                }
                self.load_ref = r;
                if self.trajectory.is_done() {
                    self.flag(PeerStatus::READY_MISSION_DONE, true);
                }
            }
            Lowering => {
                self.load_ref.velocity_ned = Vector3::zeros();
                if self.load_ref.position_ned.z < rest_z {
                    self.load_ref.position_ned.z = (self.load_ref.position_ned.z + rate * dt_s).min(rest_z);
                    self.load_ref.velocity_ned.z = if stopped { 0.0 } else { rate };
                } else if self.slack_m < lowering {
                    self.slack_m = (self.slack_m + rate * dt_s).min(lowering);
                    self.slack_rate_m_s = if stopped { 0.0 } else { rate };
                } else {
                    self.flag(PeerStatus::READY_LOAD_DOWN, true);
                }
            }
            _ => {}
        }
    }

    fn distance_violated(&mut self, now_us: u64, out: &mut Outputs) -> bool {
        let Some(own) = self.position_ned else {
            return false;
        };
        let mut positions = heapless::Vec::<(u8, Vector3<f32>), { crate::config::MAX_DRONES }>::new();
        // At most MAX_DRONES - 1 peers plus ourselves.
        let _ = positions.push((self.config.drone_id, own));
        for p in self.peers.positions(now_us) {
            let _ = positions.push(p);
        }
        let f = &self.config.formation;
        match distance_violation(&positions, f.min_distance_m, f.max_distance_m) {
            Some((a, b, distance_m)) => {
                if !self.reference_stopped {
                    out.event(Event::DistanceBounds { a, b, distance_m });
                }
                true
            }
            None => false,
        }
    }

    /// The setpoint of the phase's output rule, in the autopilot's local frame.
    fn setpoint(&mut self, out: &mut Outputs) -> Option<TrajectorySetpoint> {
        match self.machine.output().setpoint {
            SetpointSource::None => None,
            SetpointSource::CurrentPosition => self.arming_setpoint,
            SetpointSource::HoldPosition => self.hold_setpoint,
            SetpointSource::Formation => {
                let mut sp: DroneSetpoint = self.formation.drone_setpoint(&self.load_ref, self.slot);
                // The cables take the load's weight over the first few centimetres of the lift.
                let lift_m = self.config.mission.load_rest_z_m - self.load_ref.position_ned.z;
                let carried = lift_m / CABLE_TAKEUP_M;
                sp.acceleration_ned += self
                    .formation
                    .cable_pull_feedforward(&self.load_ref, self.slot, carried);
                sp.position_ned.z += self.slack_m;
                sp.velocity_ned.z += self.slack_rate_m_s;
                let clamped = clamp_min_height(&mut sp, self.config.formation.min_height_m);
                if clamped && !self.height_clamped {
                    out.event(Event::MinHeightClamped { z_m: sp.position_ned.z });
                }
                self.height_clamped = clamped;
                Some(TrajectorySetpoint {
                    timestamp: 0,
                    position: (sp.position_ned - self.origin_ned).into(),
                    velocity: sp.velocity_ned.into(),
                    acceleration: sp.acceleration_ned.into(),
                    jerk: [0.0; 3],
                    yaw: sp.yaw_rad,
                    yawspeed: sp.yawspeed_rad_s,
                })
            }
        }
    }

    fn peer_status(&mut self, now_us: u64) -> PeerStatus {
        self.sequence = self.sequence.wrapping_add(1);
        let mut health = 0;
        let mut set = |flag: u8, on: bool| {
            if on {
                health |= flag;
            }
        };
        set(PeerStatus::HEALTH_AUTOPILOT_LINK, self.session.link_up(now_us));
        set(PeerStatus::HEALTH_ESTIMATOR, !self.alarms.estimator_fallback);
        set(PeerStatus::HEALTH_BATTERY, !self.alarms.battery_low);
        set(PeerStatus::HEALTH_OFFBOARD, self.session.in_offboard());
        set(PeerStatus::HEALTH_ARMED, self.session.armed());
        // The full attitude where known: yaw alone would misplace the markers a tilted drone sees.
        let (s, c) = libm::sincosf(0.5 * self.yaw_rad);
        let q = self.attitude_q.unwrap_or([c, 0.0, 0.0, s]);
        PeerStatus {
            timestamp: now_us,
            drone_id: self.config.drone_id,
            sequence: self.sequence,
            phase: self.machine.phase().code(),
            ready_flags: self.ready,
            health_flags: health,
            position: self.position_ned.unwrap_or_else(Vector3::zeros).into(),
            q,
            velocity: self.velocity_ned.into(),
            battery_remaining: self.battery_remaining,
        }
    }
}

/// The status LED pattern: off in Setup, slow blink while arming or landing, on while the
/// formation flies, fast blink in Hold and Kill.
pub fn status_led_on(phase: Phase, now_us: u64) -> bool {
    let ms = now_us / 1000;
    match phase {
        Phase::Setup => false,
        Phase::Arming | Phase::Landing => ms % 1000 < 500,
        Phase::Hold | Phase::Kill => ms % 200 < 100,
        _ => true,
    }
}

/// Drives a status LED (embedded-hal 1.0) from the phase; pin errors are ignored.
pub fn drive_status_led<P: OutputPin>(led: &mut P, phase: Phase, now_us: u64) {
    let _ = if status_led_on(phase, now_us) {
        led.set_high()
    } else {
        led.set_low()
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_command_codes_round_trip_and_cover_the_message() {
        for c in GroundCommand::ALL {
            assert_eq!(GroundCommand::from_code(c.code()), Some(c));
        }
        // Codes are distinct and fill 1..=7, so no proto command goes unmapped.
        let mut codes = GroundCommand::ALL.map(GroundCommand::code);
        codes.sort_unstable();
        assert_eq!(codes, [1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(GroundCommand::Land.code(), GroundCommandMsg::COMMAND_LAND);
        assert_eq!(GroundCommand::from_code(0), None);
        assert_eq!(GroundCommand::from_code(8), None);
    }

    #[test]
    fn inputs_take_what_the_core_reads_and_refuse_the_rest() {
        let me = 2;
        let mut inputs = Inputs::default();
        let ground = |target_drone, command| {
            AnyMessage::GroundCommand(GroundCommandMsg {
                timestamp: 1,
                target_drone,
                command,
            })
        };
        let status = |phase| {
            AnyMessage::PeerStatus(PeerStatus {
                drone_id: 3,
                phase,
                ..PeerStatus::default()
            })
        };
        let position = |x| {
            AnyMessage::VehicleLocalPosition(VehicleLocalPosition {
                x,
                ..VehicleLocalPosition::default()
            })
        };
        assert_eq!(inputs.accept(&position(1.0), me), Accepted::Taken);
        assert_eq!(inputs.accept(&position(2.0), me), Accepted::Taken);
        assert_eq!(inputs.local_position.map(|p| p.x), Some(2.0), "the latest wins");
        assert_eq!(
            inputs.accept(&ground(0, GroundCommandMsg::COMMAND_START), me),
            Accepted::Taken
        );
        assert_eq!(
            inputs.accept(&ground(me, GroundCommandMsg::COMMAND_HOLD), me),
            Accepted::Taken
        );
        assert_eq!(
            inputs.accept(&ground(3, GroundCommandMsg::COMMAND_LAND), me),
            Accepted::NotForUs
        );
        assert_eq!(inputs.accept(&ground(0, 99), me), Accepted::UnknownCommand(99));
        assert_eq!(inputs.ground.as_slice(), [GroundCommand::Start, GroundCommand::Hold]);
        let own = AnyMessage::PeerStatus(PeerStatus {
            drone_id: me,
            ..PeerStatus::default()
        });
        assert_eq!(
            inputs.accept(&own, me),
            Accepted::NotAnInput,
            "our own status echoed back"
        );
        for i in 0..MAX_PEER_INPUTS {
            assert_eq!(inputs.accept(&status(i as u8), me), Accepted::Taken);
        }
        assert_eq!(inputs.accept(&status(0), me), Accepted::Full);
        assert_eq!(inputs.peers.len(), MAX_PEER_INPUTS);
        let setpoint = AnyMessage::TrajectorySetpoint(TrajectorySetpoint::default());
        assert_eq!(inputs.accept(&setpoint, me), Accepted::NotAnInput);
    }
}
