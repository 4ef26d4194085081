//! A lockstep fleet for tests and benchmarks: N cores, each with a scripted kinematic PX4
//! (acks, OFFBOARD setpoint rule, AUTO.LAND, reboots, RC switches), peers exchanging
//! PeerStatus all-to-all with optional loss, and a ground station.
#![allow(dead_code)]

use slung_firmware::config::CoreConfig;
use slung_firmware::formation::Formation;
use slung_firmware::proto::msg::{
    BatteryStatus, PeerStatus, VehicleAttitude, VehicleCommand, VehicleCommandAck, VehicleLandDetected,
    VehicleLocalPosition, VehicleStatus,
};
use slung_firmware::{Core, GroundCommand, Inputs, Outputs, Phase};

pub const TICK_US: u64 = 10_000;
pub const MAX: usize = 8;

/// A kinematic PX4: flies to its setpoint at up to 3 m/s.
#[derive(Clone, Debug)]
pub struct FakePx4 {
    pub sysid: u8,
    pub clock_us: u64,
    pub armed: bool,
    pub nav_state: u8,
    pub position: [f32; 3],
    pub target: Option<[f32; 3]>,
    pub setpoints_in_last_s: heapless::Deque<u64, 128>,
    pub first_setpoint_us: Option<u64>,
    pub silent: bool,
    pub deny_arms: u32,
    pub drop_acks: u32,
    pub acks: heapless::Vec<VehicleCommandAck, 8>,
    pub terminated: bool,
}

impl FakePx4 {
    pub fn new(sysid: u8) -> Self {
        Self {
            sysid,
            clock_us: 3_000_000,
            armed: false,
            nav_state: VehicleStatus::NAVIGATION_STATE_POSCTL,
            position: [0.0; 3],
            target: None,
            setpoints_in_last_s: heapless::Deque::new(),
            first_setpoint_us: None,
            silent: false,
            deny_arms: 0,
            drop_acks: 0,
            acks: heapless::Vec::new(),
            terminated: false,
        }
    }

    pub fn landed(&self) -> bool {
        self.position[2] >= -0.01
    }

    fn offboard_stream_ok(&self) -> bool {
        self.setpoints_in_last_s.len() > 2 && self.first_setpoint_us.is_some_and(|t| self.clock_us - t >= 1_000_000)
    }

    pub fn reboot(&mut self) {
        self.clock_us = 500_000;
        self.armed = false;
        self.nav_state = VehicleStatus::NAVIGATION_STATE_POSCTL;
        self.setpoints_in_last_s.clear();
        self.first_setpoint_us = None;
        self.target = None;
    }

    /// Takes the core's outputs, moves, and queues acks for the next inputs.
    pub fn receive(&mut self, out: &Outputs) {
        self.clock_us += TICK_US;
        if self.silent {
            return;
        }
        if let Some(sp) = &out.trajectory_setpoint {
            if self.setpoints_in_last_s.is_full() {
                self.setpoints_in_last_s.pop_front();
            }
            let _ = self.setpoints_in_last_s.push_back(self.clock_us);
            self.first_setpoint_us.get_or_insert(self.clock_us);
            if self.nav_state == VehicleStatus::NAVIGATION_STATE_OFFBOARD {
                self.target = Some(sp.position);
            }
        }
        while self
            .setpoints_in_last_s
            .front()
            .is_some_and(|t| self.clock_us - t > 1_000_000)
        {
            self.setpoints_in_last_s.pop_front();
        }
        for c in &out.vehicle_commands {
            let result = self.command(c);
            if self.drop_acks > 0 {
                self.drop_acks -= 1;
                continue;
            }
            let _ = self.acks.push(VehicleCommandAck {
                timestamp: self.clock_us,
                command: c.command,
                result,
                target_system: c.source_system,
                ..VehicleCommandAck::default()
            });
        }
        self.fly();
    }

    fn command(&mut self, c: &VehicleCommand) -> u8 {
        const OK: u8 = VehicleCommandAck::VEHICLE_CMD_RESULT_ACCEPTED;
        const NO: u8 = VehicleCommandAck::VEHICLE_CMD_RESULT_DENIED;
        match c.command {
            x if x == u32::from(VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM) => {
                if c.param1 == 1.0 && self.deny_arms > 0 {
                    self.deny_arms -= 1;
                    return NO;
                }
                self.armed = c.param1 == 1.0;
                OK
            }
            x if x == u32::from(VehicleCommand::VEHICLE_CMD_DO_SET_MODE) => match (c.param2 as u8, c.param3 as u8) {
                (6, _) if self.offboard_stream_ok() => {
                    self.nav_state = VehicleStatus::NAVIGATION_STATE_OFFBOARD;
                    self.target = Some(self.position);
                    OK
                }
                (4, 6) => {
                    self.nav_state = VehicleStatus::NAVIGATION_STATE_AUTO_LAND;
                    OK
                }
                _ => NO,
            },
            x if x == u32::from(VehicleCommand::VEHICLE_CMD_DO_FLIGHTTERMINATION) => {
                self.terminated = true;
                self.armed = false;
                self.nav_state = VehicleStatus::NAVIGATION_STATE_TERMINATION;
                OK
            }
            _ => OK,
        }
    }

    fn fly(&mut self) {
        let dt = TICK_US as f32 * 1e-6;
        let target = match self.nav_state {
            _ if !self.armed => None,
            VehicleStatus::NAVIGATION_STATE_AUTO_LAND => Some([self.position[0], self.position[1], 0.0]),
            VehicleStatus::NAVIGATION_STATE_OFFBOARD => self.target,
            _ => None,
        };
        if let Some(t) = target {
            let d = [
                t[0] - self.position[0],
                t[1] - self.position[1],
                t[2] - self.position[2],
            ];
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let step = (3.0 * dt).min(n);
            if n > 1e-9 {
                for (p, d) in self.position.iter_mut().zip(d) {
                    *p += d / n * step;
                }
            }
        }
        if self.landed() && self.nav_state == VehicleStatus::NAVIGATION_STATE_AUTO_LAND {
            self.position[2] = 0.0;
        }
    }

    pub fn fill(&mut self, inputs: &mut Inputs) {
        if self.silent {
            return;
        }
        inputs.vehicle_status = Some(VehicleStatus {
            timestamp: self.clock_us,
            arming_state: if self.armed {
                VehicleStatus::ARMING_STATE_ARMED
            } else {
                VehicleStatus::ARMING_STATE_DISARMED
            },
            nav_state: self.nav_state,
            system_id: self.sysid,
            ..VehicleStatus::default()
        });
        inputs.local_position = Some(VehicleLocalPosition {
            timestamp: self.clock_us,
            xy_valid: true,
            z_valid: true,
            x: self.position[0],
            y: self.position[1],
            z: self.position[2],
            ..VehicleLocalPosition::default()
        });
        inputs.attitude = Some(VehicleAttitude {
            timestamp: self.clock_us,
            q: [1.0, 0.0, 0.0, 0.0],
            ..VehicleAttitude::default()
        });
        inputs.land_detected = Some(VehicleLandDetected {
            timestamp: self.clock_us,
            landed: self.landed(),
            ..Default::default()
        });
        if self.clock_us % 1_000_000 < TICK_US {
            inputs.battery = Some(BatteryStatus {
                timestamp: self.clock_us,
                remaining: 0.8,
                ..Default::default()
            });
        }
        inputs.command_acks = core::mem::take(&mut self.acks);
    }
}

/// N drones, their autopilots, and the peer network.
pub struct Fleet {
    pub cores: heapless::Vec<Core, MAX>,
    pub px4: heapless::Vec<FakePx4, MAX>,
    pub now_us: u64,
    /// The newest PeerStatus of each drone, delivered to the others on the next tick.
    pub statuses: [Option<PeerStatus>; MAX],
    /// Drop the statuses of these drones (a lost radio).
    pub mute: [bool; MAX],
    pub ground: [heapless::Vec<GroundCommand, 4>; MAX],
    pub kill_switch: [bool; MAX],
    /// Every phase each drone reached, in order.
    pub phases: [heapless::Vec<Phase, 64>; MAX],
}

pub fn config(drones: u8, id: u8) -> CoreConfig {
    let mut c = CoreConfig {
        drone_id: id,
        drones,
        ..CoreConfig::default()
    };
    c.trajectory.duration_s = 10.0;
    // Eight drones on the rig's 1.25 m circle would be 0.96 m apart: widen it.
    c.formation.radius_m = if drones > 4 { 1.6 } else { 1.25 };
    c.mission.local_origin_ned_m = start_position(drones, id, &c);
    c
}

/// Drone `id` on the ground at its slot around the load at the world origin.
pub fn start_position(drones: u8, id: u8, c: &CoreConfig) -> [f32; 3] {
    let f = Formation::new(&c.formation, drones);
    let a = f.slot_angle_rad(id - 1);
    [c.formation.radius_m * a.cos(), c.formation.radius_m * a.sin(), 0.0]
}

impl Fleet {
    pub fn new(drones: u8) -> Self {
        Self::with(drones, config)
    }

    pub fn with(drones: u8, make: impl Fn(u8, u8) -> CoreConfig) -> Self {
        let mut cores = heapless::Vec::new();
        let mut px4 = heapless::Vec::new();
        for id in 1..=drones {
            let core = Core::new(make(drones, id)).expect("the test configuration is valid");
            let _ = cores.push(core);
            let _ = px4.push(FakePx4::new(id));
        }
        Self {
            cores,
            px4,
            now_us: 1_000_000,
            statuses: [None; MAX],
            mute: [false; MAX],
            ground: Default::default(),
            kill_switch: [false; MAX],
            phases: Default::default(),
        }
    }

    pub fn n(&self) -> usize {
        self.cores.len()
    }

    pub fn command_all(&mut self, c: GroundCommand) {
        let n = self.n();
        for g in self.ground.iter_mut().take(n) {
            let _ = g.push(c);
        }
    }

    pub fn inputs_for(&mut self, i: usize) -> Inputs {
        let mut inputs = Inputs::default();
        self.px4[i].fill(&mut inputs);
        for (j, s) in self.statuses.iter().enumerate().take(self.n()) {
            if j != i
                && !self.mute[j]
                && let Some(s) = s
            {
                let _ = inputs.peers.push(*s);
            }
        }
        inputs.ground = core::mem::take(&mut self.ground[i]);
        inputs.kill_switch = self.kill_switch[i];
        inputs
    }

    /// One lockstep tick of every drone; `check` sees each drone's step.
    // Drone i's core, autopilot, statuses and phases live in parallel arrays.
    #[allow(clippy::needless_range_loop)]
    pub fn tick_with(&mut self, mut check: impl FnMut(usize, &Core, &Outputs, Phase)) {
        self.now_us += TICK_US;
        let mut new_status = [None; MAX];
        for i in 0..self.n() {
            let inputs = self.inputs_for(i);
            let before = self.cores[i].phase();
            let now = self.now_us;
            let out = self.cores[i].step(now, &inputs);
            new_status[i] = out.peer_status;
            self.px4[i].receive(out);
            let core = &self.cores[i];
            check(i, core, core.outputs(), before);
            if self.phases[i].last() != Some(&core.phase()) {
                let _ = self.phases[i].push(core.phase());
            }
        }
        for (s, new) in self.statuses.iter_mut().zip(new_status) {
            if new.is_some() {
                *s = new;
            }
        }
    }

    pub fn tick(&mut self) {
        self.tick_with(|_, _, _, _| {});
    }

    /// Ticks until every drone is in `phase`, at most `seconds`; true if reached.
    pub fn run_until(&mut self, phase: Phase, seconds: f32) -> bool {
        for _ in 0..(seconds * 1e6 / TICK_US as f32) as usize {
            if self.cores.iter().all(|c| c.phase() == phase) {
                return true;
            }
            self.tick();
        }
        self.cores.iter().all(|c| c.phase() == phase)
    }

    pub fn run(&mut self, seconds: f32) {
        for _ in 0..(seconds * 1e6 / TICK_US as f32) as usize {
            self.tick();
        }
    }

    /// Lets the links settle, then commands Start.
    pub fn start(&mut self) {
        self.run(0.5);
        self.command_all(GroundCommand::Start);
    }

    /// Start, and fly up to Hover.
    pub fn fly_to_hover(&mut self) -> bool {
        self.start();
        self.run_until(Phase::Hover, 60.0)
    }
}
