//! The physics world: N drones, one rigid load, cables, air, ground, motors, PX4's cascaded
//! controller and sensors, integrated at a fixed step (DESIGN.md §3 "World").
//!
//! # Using it
//!
//! ```
//! use slung_host_sim::world::{Scenario, TrajectorySetpoint, World, WorldConfig};
//!
//! let scenario = Scenario::from_toml_str("[world]\ncable = \"taut\"\nstart = \"hover\"\n", "inline.toml")?;
//! let mut world = World::new(WorldConfig::from_scenario(&scenario))?;
//! // Each drone takes PX4 TrajectorySetpoint fields (NED, NaN = not controlled).
//! let p = world.drone(0).pos_ned_m;
//! world.set_setpoint(0, TrajectorySetpoint::position_yaw([p.x, p.y, p.z - 0.1], world.drone_yaw_rad(0)));
//! world.run_until(0.5);
//! let t = world.cable_tension(0).load_end_n;
//! assert!(t > 0.0);
//! for obs in world.outputs_mut().marker.drain() {
//!     let _ = (obs.drone, obs.capture_timestamp_us, obs.corners_px);
//! }
//! # Ok::<(), slung_host_sim::world::ConfigError>(())
//! ```
//!
//! - Build: [`World::new`] from a [`WorldConfig`] (from a scenario file with
//!   [`Scenario::from_file`] and [`WorldConfig::from_scenario`], or set in code).
//! - Advance: [`World::step`] (one `dt_s`) or [`World::run_until`] (simulated seconds).
//! - Inputs: [`World::set_setpoint`] per drone ([`TrajectorySetpoint`]), [`World::set_armed`].
//! - State: [`World::drone`], [`World::load`] (position, velocity NED; attitude body FRD to NED;
//!   body rates FRD), [`World::cable_tension`], [`World::motor_speeds_rad_s`], [`World::landed`].
//! - Sensors: [`World::outputs_mut`] queues [`VehicleOdometry`], [`LoadImuSample`],
//!   [`LoadTruthSample`] and [`MarkerObservation`] for the caller to drain.
//! - Tests and tools: [`World::drone_mut`], [`World::load_mut`], `held` bodies (pinned in space),
//!   [`World::energy_j`], [`World::quasi_static_load_position`].
//!
//! # How a step works
//!
//! Controllers and motors run (the position loop at 100 Hz, attitude and rate loops every step);
//! forces from rotors, drag, wind and ground contact are summed; every body and cable node moves
//! freely (symplectic Euler); the cable constraints are then solved directly for all cables at once
//! (`cable::solver`), which moves bodies and nodes back onto the constraints and yields the
//! tensions; velocities are recovered from the corrected motion; elastic segments are damped
//! implicitly; sensors sample. No allocation happens per step, and the only randomness comes from
//! one seeded generator, so a run is a function of its configuration and inputs.
//!
//! # Known limits
//!
//! - The step is at most [`WorldConfig::step_limit_s`]: the rate loop's period (2 ms), since each
//!   loop runs at most once a step, and within ground contact's stability limit (5 ms less a
//!   margin). Configurations asking for more are rejected.
//! - `taut` and `elastic` cables linearise at the start of the step (SHAKE): the undamped system
//!   keeps its energy (test: < 0.1 % over 60 s). `chain` re-linearises at every iterate, which is
//!   unconditionally stable for light nodes but adds a little numerical damping.
//! - Chain nodes must weigh at least [`config::MIN_CHAIN_NODE_KG`]; lighter ones do not converge
//!   under a kilogram-class load, and [`WorldConfig::check`] rejects them.
//! - Re-tensioning an inextensible cable is an inelastic impact (as it is for a real rope with no
//!   stretch); use `elastic` or a stiffness effect for a springy snap.
//! - The controller sees the true state (PX4 flies on its EKF output; sensor latency and noise
//!   apply to the odometry the world reports, not to the cascade).
//! - As in PX4, the cascade holds the cables' pull with NED velocity integrators, so a formation
//!   that yaws without feeding the pull forward shrinks and stops turning the load (the suspension
//!   itself follows: tests `load_follows_a_formation_turned_by_hand`, trifilar period within 0.3 %).
//!   [`World::formation_cable_pull_n`] gives the pull to feed forward.

pub mod air;
pub mod bench;
pub mod body;
pub mod cable;
pub mod config;
pub mod controller;
pub mod drone;
mod every;
pub mod ground;
pub mod load;
pub mod motor;
pub mod sensors;

use rand::SeedableRng;
use rand::rngs::StdRng;

pub use body::{RigidBody, V3};
pub use cable::{CableTension, Cables};
pub use config::{CableModel, ConfigError, Scenario, Start, WorldConfig};
pub use controller::{ControlInput, Controller, ControllerParams, TrajectorySetpoint};
pub use sensors::{LoadImuSample, LoadTruthSample, MarkerObservation, SensorOutputs, VehicleOdometry};

use drone::Propulsion;
use ground::Contact;

/// Most drones one world holds.
pub const MAX_DRONES: usize = 16;
/// Most segments per chain cable.
pub const MAX_LINKS: usize = 64;

/// One drone's flight stack and propulsion.
#[derive(Debug, Clone)]
struct DroneUnit {
    controller: Controller,
    propulsion: Propulsion,
    setpoint: TrajectorySetpoint,
    /// Per-rotor thrust fractions from an external flight stack (real PX4 through its simulator
    /// interface); while set, they drive the motors in place of the built-in cascade.
    actuators: Option<[f64; 4]>,
    armed: bool,
    landed: bool,
    contact: Contact,
}

/// The simulated world. See the module docs.
#[derive(Debug, Clone)]
pub struct World {
    cfg: WorldConfig,
    dt_us: u64,
    steps: u64,
    drones: Vec<RigidBody>,
    units: Vec<DroneUnit>,
    load: RigidBody,
    load_contact: Contact,
    cables: Cables,
    wind: air::Wind,
    sensors: sensors::Sensors,
    rng: StdRng,
    feet: [V3; 4],
    load_corners: [V3; 8],
    marker: [V3; 4],
    load_acc_ned: V3,
}

impl World {
    /// Builds the world in its starting state (`cfg.start`).
    pub fn new(cfg: WorldConfig) -> Result<Self, ConfigError> {
        cfg.check()?;
        let n = cfg.drones;
        let dt = cfg.dt_s;
        let d = &cfg.drone;
        let feet = d.feet_frd_m.map(V3::from);
        let load_corners = cfg.load.corners_frd();
        let mut drone_body = RigidBody::new(cfg.drone_body_mass_kg(), V3::from(d.inertia_kg_m2));
        drone_body.levered = cfg.drone_attach_frd_m != [0.0; 3];
        let mut load = RigidBody::new(cfg.load_body_mass_kg(), V3::from(cfg.load.inertia_kg_m2));
        let load_attach = (0..n).map(|i| cfg.load.attachment_frd(i, n)).collect();
        let cables = Cables::new(&cfg.cable, n, V3::from(cfg.drone_attach_frd_m), load_attach);
        let unit = DroneUnit {
            controller: Controller::new(cfg.controller.clone(), dt),
            propulsion: Propulsion::new(d, dt),
            setpoint: TrajectorySetpoint::default(),
            actuators: None,
            armed: false,
            landed: true,
            contact: cfg.drone_contact(),
        };
        load.refresh_frames();
        let load_contact = cfg.load_contact();
        let mut world = Self {
            dt_us: (dt * 1e6).round() as u64,
            steps: 0,
            drones: vec![drone_body; n],
            units: vec![unit; n],
            load,
            load_contact,
            cables,
            wind: air::Wind::new(&cfg.air, dt),
            sensors: sensors::Sensors::new(&cfg.sensors, n, cfg.cable.links, dt),
            rng: StdRng::seed_from_u64(cfg.seed),
            feet,
            load_corners,
            marker: cfg.load.marker_corners_frd(),
            load_acc_ned: V3::zeros(),
            cfg,
        };
        world.place_start();
        Ok(world)
    }

    /// Formation offset of drone `i` from the load centre in the load's yaw frame, and its yaw
    /// relative to the load (facing the load), for the hanging height of the configured cable.
    pub fn formation_offset(&self, i: usize) -> (V3, f64) {
        let n = self.cfg.drones;
        let th = std::f64::consts::TAU * i as f64 / n as f64;
        let r = self.cfg.formation_radius_m;
        let ra = self.cfg.load.attach_radius_m;
        let l = self.cfg.cable.length_m;
        let h = (l * l - (r - ra).powi(2)).max(0.0).sqrt();
        let z = self.cfg.load.attach_z_m - h - self.cfg.drone_attach_frd_m[2];
        (V3::new(r * th.cos(), r * th.sin(), z), th + std::f64::consts::PI)
    }

    /// Pull of cable `i` on drone `i` when the formation hovers in its nominal shape, in the load's
    /// yaw frame (rotate it by the formation's yaw for NED), N.
    ///
    /// PX4's cascade holds a steady pull with its velocity integrators, which live in NED: when the
    /// formation turns, the held pull no longer points along the cable, the drones are dragged
    /// inwards (the formation shrinks and loses its torsional stiffness, and the load stops
    /// following the turn). A formation that yaws must feed this pull forward as an acceleration
    /// setpoint, `-(R(yaw) - R(yaw0)) pull / m` relative to the heading the integrators settled at.
    pub fn formation_cable_pull_n(&self, i: usize) -> V3 {
        let n = self.cfg.drones;
        let (off, yaw) = self.formation_offset(i);
        let attach_drone =
            off + nalgebra::Rotation3::from_euler_angles(0.0, 0.0, yaw) * V3::from(self.cfg.drone_attach_frd_m);
        let dir = (self.cfg.load.attachment_frd(i, n) - attach_drone).normalize();
        if dir.z > 1e-3 {
            dir * (self.load.mass_kg * self.cfg.gravity_m_s2 / n as f64 / dir.z)
        } else {
            V3::zeros()
        }
    }

    /// The acceleration setpoint drone `i` adds once the formation has turned by `turn_rad` from
    /// the heading its integrators settled at: `-(R(turn) - I) pull / m` (see
    /// [`World::formation_cable_pull_n`]).
    pub fn formation_pull_feedforward_m_s2(&self, i: usize, turn_rad: f64) -> V3 {
        let pull = self.formation_cable_pull_n(i);
        let turned = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, turn_rad) * pull;
        -(turned - pull) / self.drones[i].mass_kg
    }

    fn place_start(&mut self) {
        let n = self.cfg.drones;
        let g = self.cfg.gravity_m_s2;
        let load_half = self.cfg.load.size_m[2] / 2.0;
        match self.cfg.start {
            Start::Ground => {
                self.load.pos_ned_m = V3::new(0.0, 0.0, -load_half + self.cfg.ground.compression_m);
                for i in 0..n {
                    let (off, yaw) = self.formation_offset(i);
                    let b = &mut self.drones[i];
                    b.pos_ned_m = V3::new(off.x, off.y, -self.feet[0].z + self.cfg.ground.compression_m);
                    b.att = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
                    self.units[i].armed = false;
                    self.units[i].landed = true;
                }
            }
            Start::Hover => {
                // In equilibrium: each drone carries its share of the load along its cable, tilted
                // against the cable's pull, with the integrators holding that thrust.
                self.load.pos_ned_m = V3::new(0.0, 0.0, -self.cfg.hover_height_m);
                let total = self.cfg.drone.max_rotor_thrust_n() * 4.0 * self.cfg.thrust_scale;
                for i in 0..n {
                    let (off, yaw) = self.formation_offset(i);
                    let cable = self.formation_cable_pull_n(i);
                    let b = &mut self.drones[i];
                    b.pos_ned_m = self.load.pos_ned_m + off;
                    let thrust = -(V3::new(0.0, 0.0, b.mass_kg * g) + cable);
                    let thrust_n = thrust / total;
                    b.att = controller::bodyz_to_attitude(&(-thrust_n.normalize()), yaw);
                    let u = &mut self.units[i];
                    u.armed = true;
                    u.landed = false;
                    u.setpoint = TrajectorySetpoint::position_yaw([b.pos_ned_m.x, b.pos_ned_m.y, b.pos_ned_m.z], yaw);
                    u.propulsion.set_steady(thrust_n.norm());
                    u.controller.preset_thrust(&thrust_n);
                }
            }
        }
        for b in self.drones.iter_mut().chain(std::iter::once(&mut self.load)) {
            b.vel_ned_m_s = V3::zeros();
            b.omega_frd_rad_s = V3::zeros();
            b.refresh_frames();
        }
        self.cables.lay_out(&self.drones, &self.load);
    }

    /// Re-lays chain nodes between the current attachment points (after moving bodies by hand).
    pub fn relayout_cables(&mut self) {
        for b in self.drones.iter_mut().chain(std::iter::once(&mut self.load)) {
            b.refresh_frames();
        }
        self.cables.lay_out(&self.drones, &self.load);
    }

    /// Advances the world by one step of `dt_s`.
    pub fn step(&mut self) {
        let dt = self.cfg.dt_s;
        let g = self.cfg.gravity_m_s2;
        let rho = self.cfg.air.density_kg_m3;
        let ground = self.cfg.ground.enabled;
        self.wind.step(&mut self.rng);
        let wind = self.wind.velocity_ned();

        for (b, u) in self.drones.iter_mut().zip(self.units.iter_mut()) {
            if let (true, Some(fractions)) = (u.armed, &u.actuators) {
                u.propulsion.step_commanded(fractions);
            } else if u.armed {
                let input = ControlInput {
                    pos_ned_m: b.pos_ned_m,
                    vel_ned_m_s: b.vel_ned_m_s,
                    att: b.att,
                    omega_frd_rad_s: b.omega_frd_rad_s,
                    landed: u.landed,
                };
                let out = u.controller.update(&u.setpoint, &input);
                u.propulsion.step(Some(&out));
            } else {
                u.propulsion.step(None);
            }
            let (mut f, t) = u.propulsion.wrench_frd(self.cfg.thrust_scale);
            let rotor_drag = self.cfg.air.rotor_drag_coeff;
            // Rotor drag is an effect, off by default; only it needs the body-frame air velocity.
            if rotor_drag > 0.0 {
                let air_frd = b.rot.transpose() * (b.vel_ned_m_s - wind);
                f += u.propulsion.rotor_drag_frd(rotor_drag, &air_frd);
            }
            b.force_ned += b.rot * f;
            b.torque_frd += t;
            u.landed = ground && u.contact.apply(b, &self.feet) > 0.0;
        }
        if ground {
            self.load_contact.apply(&mut self.load, &self.load_corners);
        }
        if self.cfg.air.load_drag_cd_area_m2 > 0.0 {
            let rel = self.load.vel_ned_m_s - wind;
            self.load.force_ned += air::quadratic_drag(rho, self.cfg.air.load_drag_cd_area_m2, &rel);
        }

        let load_vel_before = self.load.vel_ned_m_s;
        for b in self.drones.iter_mut() {
            b.predict(dt, g);
        }
        self.load.predict(dt, g);
        self.cables.predict_nodes(dt, g, &wind, rho, ground);
        self.cables
            .solve(&mut self.drones, &mut self.load, dt, self.cfg.solver_iterations);
        for b in self.drones.iter_mut() {
            b.finish(dt);
        }
        self.load.finish(dt);
        self.cables.finish_nodes(dt, ground);
        self.cables.damp_and_report(&mut self.drones, &mut self.load, dt);
        self.load_acc_ned = (self.load.vel_ned_m_s - load_vel_before) / dt;

        self.steps += 1;
        let t_us = self.time_us();
        self.sensors.sample(
            t_us,
            &self.drones,
            &self.load,
            &self.load_acc_ned,
            &self.cables,
            &self.marker,
            g,
            &mut self.rng,
        );
    }

    /// Steps until the simulated time reaches `t_s`.
    pub fn run_until(&mut self, t_s: f64) {
        let target = (t_s * 1e6).round() as u64;
        while self.time_us() < target {
            self.step();
        }
    }

    pub fn time_us(&self) -> u64 {
        self.steps * self.dt_us
    }

    pub fn time_s(&self) -> f64 {
        self.time_us() as f64 * 1e-6
    }

    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    pub fn drone_count(&self) -> usize {
        self.cfg.drones
    }

    /// Drone `i` (0-based) rigid-body state.
    pub fn drone(&self, i: usize) -> &RigidBody {
        &self.drones[i]
    }

    /// For tests and tools: move, pin (`held`) or push a drone. Call [`World::relayout_cables`] after
    /// changing its pose (it refreshes the body frames and re-lays chain nodes).
    pub fn drone_mut(&mut self, i: usize) -> &mut RigidBody {
        &mut self.drones[i]
    }

    pub fn load(&self) -> &RigidBody {
        &self.load
    }

    /// As [`World::drone_mut`], for the load.
    pub fn load_mut(&mut self) -> &mut RigidBody {
        &mut self.load
    }

    /// Heading of drone `i`, rad.
    pub fn drone_yaw_rad(&self, i: usize) -> f64 {
        self.drones[i].att.euler_angles().2
    }

    pub fn set_setpoint(&mut self, i: usize, sp: TrajectorySetpoint) {
        self.units[i].setpoint = sp;
    }

    pub fn setpoint(&self, i: usize) -> &TrajectorySetpoint {
        &self.units[i].setpoint
    }

    /// Hands drone `i`'s motors to an external flight stack: from now on they follow these
    /// per-rotor thrust fractions (0..1, PX4's rotor order) while armed, and the built-in cascade
    /// and its setpoint are ignored. `None` gives the motors back to the cascade.
    pub fn set_actuators(&mut self, i: usize, fractions: Option<[f64; 4]>) {
        self.units[i].actuators = fractions;
    }

    /// Arms (motors follow the controller) or disarms (motors stop, controller reset).
    pub fn set_armed(&mut self, i: usize, armed: bool) {
        let u = &mut self.units[i];
        if u.armed && !armed {
            u.controller.reset();
        }
        u.armed = armed;
    }

    pub fn armed(&self, i: usize) -> bool {
        self.units[i].armed
    }

    /// Whether drone `i` stands on the ground.
    pub fn landed(&self, i: usize) -> bool {
        self.units[i].landed
    }

    /// Drone `i`'s collective thrust setpoint (0..1) from the built-in cascade; zero while disarmed
    /// and while an external flight stack drives the motors ([`World::set_actuators`]).
    pub fn thrust_setpoint(&self, i: usize) -> f64 {
        let u = &self.units[i];
        if u.armed { u.propulsion.thrust_setpoint() } else { 0.0 }
    }

    pub fn motor_speeds_rad_s(&self, i: usize) -> [f64; 4] {
        self.units[i].propulsion.motors.map(|m| m.speed_rad_s)
    }

    pub fn cable_tension(&self, i: usize) -> CableTension {
        self.cables.tension(i)
    }

    pub fn cables(&self) -> &Cables {
        &self.cables
    }

    /// Node `j` of cable `i` (0 at the drone, K at the load), NED.
    pub fn cable_node(&self, i: usize, j: usize) -> V3 {
        self.cables.node(i, j, &self.drones[i], &self.load)
    }

    pub fn outputs_mut(&mut self) -> &mut SensorOutputs {
        &mut self.sensors.outputs
    }

    /// Camera frames lost so far: out of view, occluded, dropout, blackout, marker facing away.
    pub fn camera_misses(&self) -> [u64; 5] {
        self.sensors.misses
    }

    pub fn camera_extrinsics(&self) -> &sensors::Extrinsics {
        self.sensors.extrinsics()
    }

    /// Wind at the current step, NED.
    pub fn wind_ned_m_s(&self) -> V3 {
        self.wind.velocity_ned()
    }

    /// Mechanical energy of bodies and cable (kinetic + gravitational + elastic), J; height from z = 0.
    ///
    /// Velocities of the position-based step belong to the middle of the step, so the potential is
    /// taken there too (z - v_z dt / 2); mixing end positions with mid-step velocities would show a
    /// spurious O(dt) ripple.
    pub fn energy_j(&self) -> f64 {
        let g = self.cfg.gravity_m_s2;
        let half = 0.5 * self.cfg.dt_s;
        let bodies: f64 = self
            .drones
            .iter()
            .chain(std::iter::once(&self.load))
            .filter(|b| !b.held)
            .map(|b| b.kinetic_energy_j() - b.mass_kg * g * (b.pos_ned_m.z - b.vel_ned_m_s.z * half))
            .sum();
        bodies + self.cables.node_energy_j(g, half) + self.cables.elastic_energy_j()
    }

    /// Where the load would hang at rest under the drones as they are now: below the drones'
    /// centroid by the formation's hanging depth, but never below resting on the ground.
    pub fn quasi_static_load_position(&self) -> V3 {
        let n = self.cfg.drones as f64;
        let centroid = self.drones.iter().map(|b| b.pos_ned_m).sum::<V3>() / n;
        let (off, _) = self.formation_offset(0);
        let rest_z = -self.cfg.load.size_m[2] / 2.0;
        V3::new(centroid.x, centroid.y, (centroid.z - off.z).min(rest_z))
    }
}
