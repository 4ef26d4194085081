//! `slung-hil fly` (DESIGN.md §6): a lockstep closed loop of the firmware cores, the emulated
//! autopilots and the physics world in one process, as fast as the CPU allows.
//!
//! Each tick of the fleet (`slung_host_sim::px4::TICK_US` of simulated time): the autopilots read
//! what the cores sent and the world integrates; then every drone's companion computer
//! ([`node::Node`]) takes its autopilot's telemetry and its camera's marker observations, the ground-station operator (the
//! demo's) commands from the phases it sees, and each core steps when it asked to be woken,
//! its frames going back over the in-memory link and its PeerStatus to the other drones. Nothing
//! depends on the wall clock, so a seed gives the same flight, byte for byte.
//!
//! The flight log ([`FlightLog`]) is one ULog, each drone's topics on instance `drone_id - 1`: what
//! a field flight records (telemetry, setpoints, commands, phases, marker observations, the
//! estimates), plus the load's motion capture (`vehicle_mocap_odometry`, with the scenario's
//! mocap noise), its IMU (`sensor_combined`, when the scenario has one), each autopilot's
//! `vehicle_thrust_setpoint` and drone 1's autopilot parameters (as PX4's own log has them: its
//! CA_ROTORn_CT turn the thrust setpoint into newtons). The world's exact
//! states (the load's on `load_groundtruth_odometry`, the drones' on PX4's SITL topics
//! `vehicle_local_position_groundtruth` and `vehicle_attitude_groundtruth`, the tensions on
//! `cable_state`) and the scenario itself (info `fly_scenario`) go in only with `--with-truth`.
//! The drones are configured with the nominal rig (the scenario without its effects), and drone
//! 1's configuration is logged (info `fly_drone_config`).

pub mod node;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use slung_firmware::daemon::run::MOCAP_TOPIC;
use slung_host_sim::px4::camera_feed::to_proto;
use slung_host_sim::px4::params::ParamValue;
use slung_host_sim::px4::truth::Truth;
use slung_host_sim::px4::{Fleet, Link, MemoryPeer, memory_pair};
use slung_host_sim::world::config::{Effects, Start};
use slung_host_sim::world::{Scenario, World, WorldConfig};
use slung_proto::AnyMessage;
use slung_proto::flight_log::FlightLog;
use slung_proto::msg::{
    CableState, GroundCommand as GroundCommandMsg, SensorCombined, VehicleAttitude, VehicleLocalPosition,
    VehicleThrustSetpoint,
};
use slung_proto::ulog::InfoValue;

use crate::demo::gcs::{DroneView, Operator};
use crate::demo::record::{MISSION_ORDER, Recorder};
use crate::demo::setup::{AutopilotLink, Endpoints, Plan, daemon_toml};
use crate::demo::{body_mocap, mocap_odometry};
use node::Node;

/// The info key holding drone 1's daemon configuration (not `slungd_config`: the log is not one
/// daemon's, so replay must not re-run it as one).
pub const DRONE_CONFIG_INFO_KEY: &str = "fly_drone_config";
/// The info key holding the scenario file (only with `--with-truth`: it names the effects).
pub const SCENARIO_INFO_KEY: &str = "fly_scenario";
/// The world's exact load state (only with `--with-truth`).
pub const TRUTH_LOAD_TOPIC: &str = "load_groundtruth_odometry";
/// The drones' exact states (only with `--with-truth`), as PX4's SITL logs them.
pub const TRUTH_DRONE_POSITION_TOPIC: &str = "vehicle_local_position_groundtruth";
pub const TRUTH_DRONE_ATTITUDE_TOPIC: &str = "vehicle_attitude_groundtruth";
/// Truth snapshots for the summary's scores (and the log, with truth): 50 Hz.
const TRUTH_PERIOD_US: u64 = 20_000;
/// The autopilots' thrust setpoints into the log: 50 Hz.
const THRUST_PERIOD_US: u64 = 20_000;
/// After the last drone has landed and disarmed, keep flying this long.
const SETTLE_US: u64 = 1_000_000;
/// Time allowed beyond the mission's own length (take-off, tensioning, lowering, landing).
const MARGIN_S: f64 = 150.0;

/// What `slung-hil fly` was asked for.
#[derive(Debug, Clone)]
pub struct FlyOptions {
    pub scenario: PathBuf,
    pub out: PathBuf,
    /// Replaces the scenario's `[sim] seed`.
    pub seed: Option<u64>,
    pub with_truth: bool,
}

/// The JSON summary `fly` prints.
#[derive(Debug, Clone, Serialize)]
pub struct FlySummary {
    pub completed: bool,
    /// Why not, when not.
    pub failures: Vec<String>,
    /// Phases in the order some drone first reached them.
    pub phases: Vec<&'static str>,
    pub duration_s: f64,
    pub wall_s: f64,
    pub realtime_factor: f64,
    pub seed: u64,
    pub drones: u8,
    pub cable: &'static str,
    pub max_load_lift_m: f64,
    pub formation_rms_m: Option<f64>,
    pub load_estimate_rms_m: Option<f64>,
    pub load_estimate_rms_deg: Option<f64>,
    pub core_steps: u64,
    pub log: PathBuf,
    pub log_bytes: u64,
    pub with_truth: bool,
}

/// Flies the scenario and writes its log; the summary says whether the mission completed.
pub fn fly(opts: &FlyOptions) -> anyhow::Result<FlySummary> {
    let text = std::fs::read_to_string(&opts.scenario)
        .with_context(|| format!("reading scenario {}", opts.scenario.display()))?;
    let mut scenario = Scenario::from_toml_str(&text, &opts.scenario.display().to_string())?;
    if let Some(seed) = opts.seed {
        scenario.sim.seed = seed;
    }
    let flight = Flight::new(&scenario, &text, opts.with_truth)?;
    let summary = flight.run(opts)?;
    Ok(summary)
}

/// One lockstep flight in progress.
struct Flight {
    plan: Plan,
    fleet: Fleet,
    peers: Vec<MemoryPeer>,
    nodes: Vec<Node>,
    log: FlightLog<Vec<u8>>,
    operator: Operator,
    recorder: Recorder,
    with_truth: bool,
    seed: u64,
    cable: &'static str,
}

impl Flight {
    fn new(scenario: &Scenario, scenario_text: &str, with_truth: bool) -> anyhow::Result<Self> {
        if scenario.world.start != Start::Ground {
            anyhow::bail!("world.start: fly flies the whole mission from the ground, so it must be \"ground\"");
        }
        let m = &scenario.mission;
        for (key, value) in [
            ("mission.radius_m", m.radius_m),
            ("mission.speed_m_s", m.speed_m_s),
            ("mission.duration_s", m.duration_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                anyhow::bail!("{key}: must be positive (a hover uses them too: it lasts duration_s)");
            }
        }
        let plan = Plan::from_scenario(scenario);
        let world = World::new(WorldConfig::from_scenario(scenario)).context("building the world")?;
        // The daemons are configured with the nominal rig, as a lab configures its drones: what
        // the scenario's effects change (cable length, load mass, attachments) stays unknown to them.
        let nominal = Scenario {
            effects: Effects::default(),
            ..scenario.clone()
        };
        let nominal_world = World::new(WorldConfig::from_scenario(&nominal)).context("building the nominal world")?;
        let n = plan.drones;
        let (links, peers): (Vec<Box<dyn Link>>, Vec<MemoryPeer>) = (0..n)
            .map(|_| {
                let (link, peer) = memory_pair();
                (Box::new(link) as Box<dyn Link>, peer)
            })
            .unzip();
        // The daemons' configs as the demo writes them; their links are unused here.
        let endpoints = Endpoints {
            bus_ports: vec![7447; usize::from(n)],
            camera_ports: vec![14600; usize::from(n)],
            gcs_port: 7446,
        };
        let configs: Vec<String> = (1..=n)
            .map(|d| {
                daemon_toml(
                    &plan,
                    &nominal_world,
                    d,
                    &AutopilotLink::pty(Path::new("/dev/null")),
                    &endpoints,
                    Path::new("."),
                )
            })
            .collect();
        let nodes = configs
            .iter()
            .zip(1..)
            .map(|(text, d)| Node::new(&node::config_from_toml(text, d)?))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let fleet = Fleet::new(world, links).context("building the fleet")?;
        let mut log = FlightLog::new(Vec::new(), 0).map_err(|e| anyhow::anyhow!("ULog header: {e}"))?;
        let mut info = |key: &str, value: &str| {
            log.info(key, InfoValue::Chars(value.as_bytes()))
                .map_err(|e| anyhow::anyhow!("ULog info {key}: {e}"))
        };
        info("sys_name", "slung-hil fly")?;
        info("ver_sw", env!("CARGO_PKG_VERSION"))?;
        // The nominal rig a diagnosis starts from.
        info(DRONE_CONFIG_INFO_KEY, &configs[0])?;
        if with_truth {
            info(SCENARIO_INFO_KEY, scenario_text)?;
        }
        if let Some(vehicle) = fleet.vehicle(1) {
            for k in 0..vehicle.params.len() {
                let Some(p) = vehicle.params.at(k) else { continue };
                let value = match p.value {
                    ParamValue::Int(v) => InfoValue::I32(v),
                    ParamValue::Float(v) => InfoValue::F32(v),
                };
                log.parameter(p.name, value)
                    .map_err(|e| anyhow::anyhow!("ULog parameter {}: {e}", p.name))?;
            }
        }
        Ok(Self {
            plan,
            fleet,
            peers,
            nodes,
            log,
            operator: Operator::new(),
            recorder: Recorder::new(n),
            with_truth,
            seed: scenario.sim.seed,
            cable: scenario.world.cable.name(),
        })
    }

    fn run(mut self, opts: &FlyOptions) -> anyhow::Result<FlySummary> {
        let started = Instant::now();
        let limit_us = ((self.plan.mission_duration_s() + MARGIN_S) * 1e6) as u64;
        let mut next_truth_us = 0;
        let mut next_thrust_us = 0;
        let mut down_since_us: Option<u64> = None;
        while self.fleet.time_us() < limit_us {
            self.fleet.tick();
            let now_us = self.fleet.time_us();
            self.telemetry(now_us)?;
            self.sensors(now_us)?;
            if now_us >= next_truth_us {
                next_truth_us = now_us + TRUTH_PERIOD_US;
                self.truth(now_us)?;
            }
            if now_us >= next_thrust_us {
                next_thrust_us = now_us + THRUST_PERIOD_US;
                self.thrust_setpoints(now_us)?;
            }
            self.ground_station(now_us)?;
            self.step_cores(now_us)?;
            let down = self.operator.landing() && (0..self.nodes.len()).all(|i| self.down(i));
            down_since_us = if down { down_since_us.or(Some(now_us)) } else { None };
            if down_since_us.is_some_and(|t| now_us - t >= SETTLE_US) {
                break;
            }
        }
        let duration_s = self.fleet.time_us() as f64 * 1e-6;
        let wall_s = started.elapsed().as_secs_f64();
        let bytes = std::mem::take(self.log.sink_mut());
        if let Some(dir) = opts.out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        std::fs::write(&opts.out, &bytes).with_context(|| format!("writing {}", opts.out.display()))?;

        let rec = &self.recorder;
        let mut failures = Vec::new();
        for node in &self.nodes {
            let d = node.drone_id();
            if !rec.reached_in_order(d, &MISSION_ORDER) {
                failures.push(format!("drone {d} did not reach every mission phase in order"));
            }
            let i = usize::from(d - 1);
            if !self.down(i) {
                failures.push(format!("drone {d} is not landed and disarmed"));
            }
        }
        if down_since_us.is_none() {
            failures.push(format!(
                "not landed within {:.0} s of simulated time",
                limit_us as f64 * 1e-6
            ));
        }
        let (pos_rms, att_rms, _) = rec.estimate_rms(None);
        Ok(FlySummary {
            completed: failures.is_empty(),
            failures,
            phases: rec.phases_in_order().iter().map(|(p, _)| p.name()).collect(),
            duration_s,
            wall_s,
            realtime_factor: duration_s / wall_s.max(1e-9),
            seed: self.seed,
            drones: self.plan.drones,
            cable: self.cable,
            max_load_lift_m: rec.max_load_lift_m(),
            formation_rms_m: rec.formation_rms_m(None, None),
            load_estimate_rms_m: pos_rms,
            load_estimate_rms_deg: att_rms,
            core_steps: self.nodes.iter().map(Node::core_steps).sum(),
            log: opts.out.clone(),
            log_bytes: bytes.len() as u64,
            with_truth: self.with_truth,
        })
    }

    /// Each autopilot's streams since the last tick, into its drone's node.
    fn telemetry(&mut self, now_us: u64) -> anyhow::Result<()> {
        for (node, peer) in self.nodes.iter_mut().zip(&self.peers) {
            let bytes = peer.take();
            if !bytes.is_empty() {
                node.autopilot_bytes(now_us, &bytes, &mut self.log)?;
            }
        }
        Ok(())
    }

    /// The world's sensors: marker observations to their drone (and its peers), the load's IMU
    /// and motion capture into the log.
    fn sensors(&mut self, now_us: u64) -> anyhow::Result<()> {
        let outputs = self.fleet.world_mut().outputs_mut();
        let markers: Vec<_> = outputs.marker.drain().collect();
        let imu: Vec<_> = outputs.load_imu.drain().collect();
        let mocap: Vec<_> = outputs.load_truth.drain().collect();
        for obs in &markers {
            let Some(i) = usize::from(obs.drone).checked_sub(1).filter(|i| *i < self.nodes.len()) else {
                continue;
            };
            self.nodes[i].own_marker(to_proto(obs, now_us));
        }
        for s in &imu {
            let sample = SensorCombined {
                timestamp: s.timestamp_us,
                gyro_rad: s.gyro_frd_rad_s,
                accelerometer_m_s2: s.accel_frd_m_s2,
                ..SensorCombined::default()
            };
            self.log_any(&AnyMessage::SensorCombined(sample), 0)?;
        }
        for s in &mocap {
            let odometry = mocap_odometry(s.timestamp_us, s.position_ned_m, s.q_wxyz, s.velocity_ned_m_s);
            self.log
                .log_any_on(MOCAP_TOPIC, &AnyMessage::VehicleOdometry(odometry), 0)
                .map_err(|e| anyhow::anyhow!("logging {MOCAP_TOPIC}: {e}"))?;
        }
        Ok(())
    }

    /// Each autopilot's collective thrust setpoint, as PX4 logs it (body FRD, up is -z).
    fn thrust_setpoints(&mut self, now_us: u64) -> anyhow::Result<()> {
        for i in 0..self.nodes.len() {
            let thrust = self.fleet.world().thrust_setpoint(i) as f32;
            let message = AnyMessage::VehicleThrustSetpoint(VehicleThrustSetpoint {
                timestamp: now_us,
                timestamp_sample: now_us,
                xyz: [0.0, 0.0, -thrust],
            });
            self.log_any(&message, i as u8)?;
        }
        Ok(())
    }

    /// A truth snapshot for the scores, and into the log with `--with-truth`.
    fn truth(&mut self, now_us: u64) -> anyhow::Result<()> {
        let truth = Truth::of(&self.fleet);
        if self.with_truth {
            let load = body_mocap(&truth.load, now_us);
            let on = |log: &mut FlightLog<Vec<u8>>, topic: &'static str, m: &AnyMessage, multi_id: u8| {
                log.log_any_on(topic, m, multi_id)
                    .map_err(|e| anyhow::anyhow!("logging {topic}: {e}"))
            };
            on(&mut self.log, TRUTH_LOAD_TOPIC, &AnyMessage::VehicleOdometry(load), 0)?;
            let mut cables = CableState {
                timestamp: now_us,
                drone_id: 0,
                cable_count: truth.drones.len().min(usize::from(CableState::MAX_CABLES)) as u8,
                ..CableState::default()
            };
            for (k, d) in truth.drones.iter().enumerate() {
                let (p, v) = (d.body.position_ned_m, d.body.velocity_ned_m_s);
                let position = AnyMessage::VehicleLocalPosition(VehicleLocalPosition {
                    timestamp: now_us,
                    timestamp_sample: now_us,
                    xy_valid: true,
                    z_valid: true,
                    v_xy_valid: true,
                    v_z_valid: true,
                    x: p[0] as f32,
                    y: p[1] as f32,
                    z: p[2] as f32,
                    vx: v[0] as f32,
                    vy: v[1] as f32,
                    vz: v[2] as f32,
                    heading: f32::NAN,
                    ..VehicleLocalPosition::default()
                });
                let attitude = AnyMessage::VehicleAttitude(VehicleAttitude {
                    timestamp: now_us,
                    timestamp_sample: now_us,
                    q: d.body.q_wxyz.map(|v| v as f32),
                    ..VehicleAttitude::default()
                });
                on(&mut self.log, TRUTH_DRONE_POSITION_TOPIC, &position, d.vehicle - 1)?;
                on(&mut self.log, TRUTH_DRONE_ATTITUDE_TOPIC, &attitude, d.vehicle - 1)?;
                if let (Some(t), Some(taut)) = (cables.tension_n.get_mut(k), cables.taut.get_mut(k)) {
                    *t = d.cable_tension_n as f32;
                    *taut = d.cable_tension_n > 0.0;
                }
            }
            self.log_any(&AnyMessage::CableState(cables), 0)?;
        }
        self.recorder.truth(now_us as f64 * 1e-6, truth);
        Ok(())
    }

    /// The demo's operator, on what the drones report.
    fn ground_station(&mut self, now_us: u64) -> anyhow::Result<()> {
        let views: Vec<DroneView> = self
            .nodes
            .iter()
            .map(|n| DroneView {
                phase: self.recorder.phase(n.drone_id()),
                alive: true,
            })
            .collect();
        if let Some(command) = self.operator.poll(now_us as f64 * 1e-6, &views) {
            let message = AnyMessage::GroundCommand(GroundCommandMsg {
                timestamp: now_us,
                target_drone: 0,
                command: command.code(),
            });
            for node in &mut self.nodes {
                node.ground(message, &mut self.log)?;
            }
        }
        Ok(())
    }

    /// Every core that is due: its estimate to the recorder, its frames to its autopilot, its
    /// status and marker observations to the other drones (delivered at once: the LAN's latency
    /// is not modelled).
    fn step_cores(&mut self, now_us: u64) -> anyhow::Result<()> {
        let t_s = now_us as f64 * 1e-6;
        for i in 0..self.nodes.len() {
            let Some(sent) = self.nodes[i].step_if_due(now_us, &mut self.log)? else {
                continue;
            };
            if let Some(e) = &sent.estimate {
                self.recorder.estimate(t_s, e);
            }
            if !sent.to_autopilot.is_empty() {
                self.peers[i].write(&sent.to_autopilot);
            }
            for message in &sent.messages {
                match message {
                    AnyMessage::TrajectorySetpoint(sp) => {
                        // The demo's daemons fly with their local origin at the world's.
                        self.recorder.setpoint(t_s, self.nodes[i].drone_id(), sp.position);
                        continue;
                    }
                    AnyMessage::PeerStatus(s) => self.recorder.status(t_s, s.drone_id, s.phase),
                    AnyMessage::FlightPhase(p) => self.recorder.phase_report(t_s, p.drone_id, p.phase),
                    AnyMessage::MarkerObservation(_) => {}
                    _ => continue,
                }
                for (j, node) in self.nodes.iter_mut().enumerate() {
                    if j != i {
                        node.from_peer(now_us, message);
                    }
                }
            }
        }
        Ok(())
    }

    /// Drone `i` (0-based) stands on the ground, disarmed.
    fn down(&self, i: usize) -> bool {
        self.fleet.world().landed(i) && !self.fleet.world().armed(i)
    }

    fn log_any(&mut self, message: &AnyMessage, multi_id: u8) -> anyhow::Result<()> {
        self.log
            .log_any(message, multi_id)
            .map_err(|e| anyhow::anyhow!("logging {}: {e}", message.topic()))
    }
}
