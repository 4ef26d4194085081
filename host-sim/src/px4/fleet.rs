//! N emulated autopilots flying the drones of one shared physics world, each on its own link.
//!
//! Time advances in ticks of [`TICK_US`]: links are read and answered, each commander picks its
//! drone's setpoint and arming, the world integrates to the end of the tick, and the due streams
//! go out. Real time and lockstep differ only in who calls [`Fleet::tick`] and when.

use std::time::{SystemTime, UNIX_EPOCH};

use slung_proto::msg::{TrajectorySetpoint, VehicleOdometry};

use super::commander::{RcSwitch, VehicleState};
use super::links::Link;
use super::params::Params;
use super::server::{Snapshot, Vehicle, ned_to_body};
use crate::world::{self, World};

/// One emulator tick: 250 Hz, fast enough for the 50 Hz streams and PX4's command latency.
pub const TICK_US: u64 = 4000;
const GRAVITY_M_S2: f32 = 9.806_65;

#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error("the world has {drones} drones but {links} links were given")]
    LinkCount { drones: usize, links: usize },
    #[error("at most 255 vehicles (MAVLink system ids), the world has {0}")]
    TooMany(usize),
}

/// The world, its autopilots and their links.
pub struct Fleet {
    world: World,
    vehicles: Vec<Vehicle>,
    links: Vec<Box<dyn Link>>,
    odometry: Vec<Option<world::VehicleOdometry>>,
    prev_vel_ned: Vec<[f32; 3]>,
    accel_frd: Vec<[f32; 3]>,
    time_us: u64,
    unix_start_us: u64,
    buf: Vec<u8>,
    /// Per vehicle: until this time its link drops everything, both ways (fault injection).
    cut_until_us: Vec<u64>,
}

impl Fleet {
    /// Vehicle i (1-based system id) flies drone i - 1 and talks on `links[i - 1]`.
    pub fn new(world: World, links: Vec<Box<dyn Link>>) -> Result<Self, FleetError> {
        let n = world.drone_count();
        if links.len() != n {
            return Err(FleetError::LinkCount {
                drones: n,
                links: links.len(),
            });
        }
        if n > 255 {
            return Err(FleetError::TooMany(n));
        }
        let config = world.config();
        let vehicles = (1..=n as u8)
            .map(|id| Vehicle::new(id, Params::px4_default(id, &config.controller, &config.drone)))
            .collect();
        let unix_start_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let time_us = world.time_us();
        Ok(Self {
            world,
            vehicles,
            links,
            odometry: vec![None; n],
            prev_vel_ned: vec![[0.0; 3]; n],
            accel_frd: vec![[0.0, 0.0, -GRAVITY_M_S2]; n],
            time_us,
            unix_start_us,
            buf: vec![0u8; 8192],
            cut_until_us: vec![0; n],
        })
    }

    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    pub fn len(&self) -> usize {
        self.vehicles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
    }

    /// Vehicle with system id `system_id` (1-based).
    pub fn vehicle(&self, system_id: u8) -> Option<&Vehicle> {
        self.vehicles.get(usize::from(system_id).checked_sub(1)?)
    }

    pub fn vehicle_mut(&mut self, system_id: u8) -> Option<&mut Vehicle> {
        self.vehicles.get_mut(usize::from(system_id).checked_sub(1)?)
    }

    pub fn link(&self, system_id: u8) -> Option<&dyn Link> {
        self.links
            .get(usize::from(system_id).checked_sub(1)?)
            .map(|l| l.as_ref())
    }

    /// The simulated pilot flips vehicle `system_id`'s RC mode switch; returns whether its mode changed.
    pub fn rc_switch(&mut self, system_id: u8, to: RcSwitch) -> bool {
        let Some(i) = usize::from(system_id)
            .checked_sub(1)
            .filter(|i| *i < self.vehicles.len())
        else {
            return false;
        };
        let snap = self.snapshot(i);
        let v = &mut self.vehicles[i];
        v.commander.rc_switch(to, self.time_us, &snap.state, &v.params)
    }

    /// Cuts vehicle `system_id`'s link for `seconds` from now: what either side sends is lost, as
    /// when a cable comes loose. Returns false for an unknown vehicle or a bad duration.
    pub fn cut_link(&mut self, system_id: u8, seconds: f64) -> bool {
        let Some(slot) = usize::from(system_id)
            .checked_sub(1)
            .and_then(|i| self.cut_until_us.get_mut(i))
        else {
            return false;
        };
        if !(seconds.is_finite() && seconds >= 0.0) {
            return false;
        }
        *slot = self.time_us + (seconds * 1e6).round() as u64;
        true
    }

    /// Whether vehicle `system_id`'s link is cut now.
    pub fn link_cut(&self, system_id: u8) -> bool {
        usize::from(system_id)
            .checked_sub(1)
            .and_then(|i| self.cut_until_us.get(i))
            .is_some_and(|until| self.time_us < *until)
    }

    /// What vehicle `i` (0-based) knows about itself now.
    pub fn snapshot(&self, i: usize) -> Snapshot {
        let odometry = match &self.odometry[i] {
            Some(o) => proto_odometry(o),
            None => {
                let b = self.world.drone(i);
                let f = |v: &world::V3| [v.x as f32, v.y as f32, v.z as f32];
                proto_odometry(&world::VehicleOdometry {
                    timestamp_us: self.time_us,
                    drone: (i + 1) as u8,
                    position_ned_m: f(&b.pos_ned_m),
                    q_wxyz: [b.att.w as f32, b.att.i as f32, b.att.j as f32, b.att.k as f32],
                    velocity_ned_m_s: f(&b.vel_ned_m_s),
                    angular_velocity_frd_rad_s: f(&b.omega_frd_rad_s),
                })
            }
        };
        let q = odometry.q;
        let yaw_rad = (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]));
        Snapshot {
            time_us: self.time_us,
            unix_time_us: self.unix_start_us + self.time_us,
            accel_frd_m_s2: self.accel_frd[i],
            state: VehicleState {
                pos_ned_m: odometry.position,
                vel_ned_m_s: odometry.velocity,
                yaw_rad,
                on_ground: self.world.landed(i),
            },
            odometry,
        }
    }

    /// One tick: links in, commanders, physics, streams out.
    pub fn tick(&mut self) {
        let n = self.vehicles.len();
        for i in 0..n {
            let snap = self.snapshot(i);
            let cut = self.time_us < self.cut_until_us[i];
            loop {
                let got = self.links[i].recv(&mut self.buf);
                if got == 0 {
                    break;
                }
                // A cut link still drains what arrives, so nothing stale is delivered after it.
                if !cut {
                    self.vehicles[i].receive(&self.buf[..got], &snap);
                }
            }
            let v = &mut self.vehicles[i];
            let (armed, sp) = v.commander.update(self.time_us, &snap.state, &v.params);
            self.world.set_armed(i, armed);
            self.world.set_setpoint(i, world_setpoint(&sp));
        }
        self.time_us += TICK_US;
        self.world.run_until(self.time_us as f64 * 1e-6);
        for o in self.world.outputs_mut().odometry.drain() {
            if let Some(slot) = usize::from(o.drone)
                .checked_sub(1)
                .and_then(|i| self.odometry.get_mut(i))
            {
                *slot = Some(o);
            }
        }
        let dt_s = TICK_US as f32 * 1e-6;
        for i in 0..n {
            let b = self.world.drone(i);
            let vel = [b.vel_ned_m_s.x as f32, b.vel_ned_m_s.y as f32, b.vel_ned_m_s.z as f32];
            let q = [b.att.w as f32, b.att.i as f32, b.att.j as f32, b.att.k as f32];
            let acc = [0, 1, 2].map(|k| (vel[k] - self.prev_vel_ned[i][k]) / dt_s);
            self.prev_vel_ned[i] = vel;
            self.accel_frd[i] = ned_to_body(q, [acc[0], acc[1], acc[2] - GRAVITY_M_S2]);
            let snap = self.snapshot(i);
            let v = &mut self.vehicles[i];
            v.poll(&snap);
            let out = v.output();
            if !out.is_empty() {
                if self.time_us >= self.cut_until_us[i] {
                    self.links[i].send(out);
                }
                out.clear();
            }
        }
    }

    /// Ticks until `dt_s` more simulated seconds have passed.
    pub fn run_for(&mut self, dt_s: f64) {
        let end = self.time_us + (dt_s.max(0.0) * 1e6).round() as u64;
        while self.time_us < end {
            self.tick();
        }
    }
}

fn proto_odometry(o: &world::VehicleOdometry) -> VehicleOdometry {
    VehicleOdometry {
        timestamp: o.timestamp_us,
        timestamp_sample: o.timestamp_us,
        pose_frame: VehicleOdometry::POSE_FRAME_NED,
        position: o.position_ned_m,
        q: o.q_wxyz,
        velocity_frame: VehicleOdometry::VELOCITY_FRAME_NED,
        velocity: o.velocity_ned_m_s,
        angular_velocity: o.angular_velocity_frd_rad_s,
        position_variance: [1e-4; 3],
        orientation_variance: [1e-5; 3],
        velocity_variance: [1e-3; 3],
        reset_counter: 0,
        quality: 100,
    }
}

fn world_setpoint(sp: &TrajectorySetpoint) -> world::TrajectorySetpoint {
    world::TrajectorySetpoint {
        timestamp_us: sp.timestamp,
        position: sp.position,
        velocity: sp.velocity,
        acceleration: sp.acceleration,
        jerk: sp.jerk,
        yaw: sp.yaw,
        yawspeed: sp.yawspeed,
    }
}
