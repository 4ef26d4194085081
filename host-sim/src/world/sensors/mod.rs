//! Sensors: PX4-EKF-like odometry, load IMU, load ground truth (mocap / RTK) and one camera per
//! drone watching the load marker. Outputs are plain structs queued in [`SensorOutputs`]; the
//! caller drains them (the queues are bounded and drop the oldest sample if nobody does).

pub mod camera;
pub mod queue;

use rand::Rng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::body::{RigidBody, V3};
use super::cable::Cables;
use super::config::SensorConfig;
use super::every::{Every, steps_per_period};
pub use camera::{Extrinsics, Miss};
pub use queue::BoundedQueue;

/// The vehicle's estimate as PX4's EKF publishes it (`vehicle_odometry`): truth + noise, late.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleOdometry {
    pub timestamp_us: u64,
    /// Vehicle id, 1-based (the MAVLink system id).
    pub drone: u8,
    pub position_ned_m: [f32; 3],
    pub q_wxyz: [f32; 4],
    pub velocity_ned_m_s: [f32; 3],
    pub angular_velocity_frd_rad_s: [f32; 3],
}

/// One load IMU sample: specific force and body rates, load body frame (FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadImuSample {
    pub timestamp_us: u64,
    pub accel_frd_m_s2: [f32; 3],
    pub gyro_frd_rad_s: [f32; 3],
}

/// Load pose from the ground-truth system (mocap or RTK), with its own noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadTruthSample {
    pub timestamp_us: u64,
    pub position_ned_m: [f32; 3],
    pub q_wxyz: [f32; 4],
    pub velocity_ned_m_s: [f32; 3],
}

/// The four marker corners as one drone's camera saw them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerObservation {
    /// When the frame was taken (it may arrive later).
    pub capture_timestamp_us: u64,
    /// Vehicle id, 1-based.
    pub drone: u8,
    pub camera_id: u8,
    /// Corners in ArUco order (see `LoadParams::marker_corners_frd`), pixels.
    pub corners_px: [[f32; 2]; 4],
}

/// Queued outputs; drain them after stepping.
#[derive(Debug, Clone)]
pub struct SensorOutputs {
    pub odometry: BoundedQueue<VehicleOdometry>,
    pub load_imu: BoundedQueue<LoadImuSample>,
    pub load_truth: BoundedQueue<LoadTruthSample>,
    pub marker: BoundedQueue<MarkerObservation>,
}

#[derive(Debug, Clone, Copy)]
struct Snapshot {
    pos: V3,
    vel: V3,
    q: [f64; 4],
    omega: V3,
}

impl Snapshot {
    fn of(b: &RigidBody) -> Self {
        Self {
            pos: b.pos_ned_m,
            vel: b.vel_ned_m_s,
            q: [b.att.w, b.att.i, b.att.j, b.att.k],
            omega: b.omega_frd_rad_s,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    release_us: u64,
    obs: MarkerObservation,
}

/// Sensor state: schedules, delay lines, pending camera frames and the per-frame scratch.
#[derive(Debug, Clone)]
pub struct Sensors {
    cfg: SensorConfig,
    odom_every: Every,
    imu_every: Every,
    truth_every: Every,
    cam_every: Every,
    delay_steps: usize,
    history: Vec<Snapshot>,
    history_len: usize,
    /// Whether the delay line holds states yet (see `sample`).
    history_primed: bool,
    head: usize,
    pending: BoundedQueue<Pending>,
    extrinsics: Extrinsics,
    cable_segments: Vec<(V3, V3)>,
    /// Camera frames lost, by reason (out of view, occluded, dropout, blackout, facing away).
    pub misses: [u64; 5],
    pub outputs: SensorOutputs,
}

fn every(rate_hz: f64, dt_s: f64) -> Every {
    if rate_hz <= 0.0 {
        Every::never()
    } else {
        Every::after(steps_per_period(rate_hz, dt_s))
    }
}

fn noise(rng: &mut StdRng, sigma: f64) -> f64 {
    if sigma > 0.0 {
        let n: f64 = StandardNormal.sample(rng);
        n * sigma
    } else {
        0.0
    }
}

fn f32x3(v: &V3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

impl Sensors {
    pub fn new(cfg: &SensorConfig, drones: usize, segments_per_cable: usize, dt_s: f64) -> Self {
        let delay_steps = (cfg.odometry_latency_s / dt_s).round() as usize;
        let history_len = if delay_steps > 0 { delay_steps + 1 } else { 0 };
        let cap = |rate: f64| ((rate * 2.0).ceil() as usize).max(16);
        Self {
            odom_every: every(cfg.odometry_rate_hz, dt_s),
            imu_every: if cfg.load_imu {
                every(cfg.imu_rate_hz, dt_s)
            } else {
                Every::never()
            },
            truth_every: every(cfg.load_truth_rate_hz, dt_s),
            cam_every: if cfg.camera.enabled {
                every(cfg.camera.rate_hz, dt_s)
            } else {
                Every::never()
            },
            delay_steps,
            history: vec![
                Snapshot {
                    pos: V3::zeros(),
                    vel: V3::zeros(),
                    q: [1.0, 0.0, 0.0, 0.0],
                    omega: V3::zeros()
                };
                history_len * drones
            ],
            history_len,
            history_primed: false,
            head: 0,
            pending: BoundedQueue::with_capacity(cap(cfg.camera.rate_hz) * drones),
            extrinsics: Extrinsics::new(&cfg.camera),
            cable_segments: Vec::with_capacity(drones * segments_per_cable),
            misses: [0; 5],
            outputs: SensorOutputs {
                odometry: BoundedQueue::with_capacity(cap(cfg.odometry_rate_hz) * drones),
                load_imu: BoundedQueue::with_capacity(cap(cfg.imu_rate_hz)),
                load_truth: BoundedQueue::with_capacity(cap(cfg.load_truth_rate_hz)),
                marker: BoundedQueue::with_capacity(cap(cfg.camera.rate_hz) * drones),
            },
            cfg: cfg.clone(),
        }
    }

    pub fn extrinsics(&self) -> &Extrinsics {
        &self.extrinsics
    }

    /// Samples every sensor due this step (time `t_us`, after the step); called once per step.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn sample(
        &mut self,
        t_us: u64,
        drones: &[RigidBody],
        load: &RigidBody,
        load_acc_ned: &V3,
        cables: &Cables,
        marker_corners_frd: &[V3; 4],
        gravity_m_s2: f64,
        rng: &mut StdRng,
    ) {
        if self.history_len > 0 {
            for (i, d) in drones.iter().enumerate() {
                let now = Snapshot::of(d);
                // Before the first step the drones stood where they start: the delay line begins
                // full of that, not of the origin.
                let slots = if self.history_primed {
                    self.head..self.head + 1
                } else {
                    0..self.history_len
                };
                for k in slots {
                    self.history[i * self.history_len + k] = now;
                }
            }
            self.history_primed = true;
        }
        if self.odom_every.tick() {
            for (i, d) in drones.iter().enumerate() {
                let s = if self.history_len > 0 {
                    let idx = (self.head + self.history_len - self.delay_steps) % self.history_len;
                    self.history[i * self.history_len + idx]
                } else {
                    Snapshot::of(d)
                };
                self.push_odometry(i, t_us, &s, rng);
            }
        }
        if self.history_len > 0 {
            self.head = if self.head + 1 == self.history_len {
                0
            } else {
                self.head + 1
            };
        }
        if self.imu_every.tick() {
            let sf = load.rot.transpose() * (load_acc_ned - V3::new(0.0, 0.0, gravity_m_s2));
            let (a, g) = (self.cfg.accel_noise_m_s2, self.cfg.gyro_noise_rad_s);
            let accel = V3::new(sf.x + noise(rng, a), sf.y + noise(rng, a), sf.z + noise(rng, a));
            let w = load.omega_frd_rad_s;
            let gyro = V3::new(w.x + noise(rng, g), w.y + noise(rng, g), w.z + noise(rng, g));
            self.outputs.load_imu.push(LoadImuSample {
                timestamp_us: t_us,
                accel_frd_m_s2: f32x3(&accel),
                gyro_frd_rad_s: f32x3(&gyro),
            });
        }
        if self.truth_every.tick() {
            let m = self.cfg.mocap_noise_m;
            let p = load.pos_ned_m + V3::new(noise(rng, m), noise(rng, m), noise(rng, m));
            self.outputs.load_truth.push(LoadTruthSample {
                timestamp_us: t_us,
                position_ned_m: f32x3(&p),
                q_wxyz: [load.att.w, load.att.i, load.att.j, load.att.k].map(|v| v as f32),
                velocity_ned_m_s: f32x3(&load.vel_ned_m_s),
            });
        }
        if self.cam_every.tick() {
            self.capture(t_us, drones, load, cables, marker_corners_frd, rng);
        }
        while let Some(p) = self.pending.front() {
            if p.release_us > t_us {
                break;
            }
            if let Some(p) = self.pending.pop() {
                self.outputs.marker.push(p.obs);
            }
        }
    }

    fn push_odometry(&mut self, i: usize, t_us: u64, s: &Snapshot, rng: &mut StdRng) {
        let (pn, vn, an) = (
            self.cfg.position_noise_m,
            self.cfg.velocity_noise_m_s,
            self.cfg.attitude_noise_rad,
        );
        let pos = s.pos + V3::new(noise(rng, pn), noise(rng, pn), noise(rng, pn));
        let vel = s.vel + V3::new(noise(rng, vn), noise(rng, vn), noise(rng, vn));
        let mut q = s.q;
        if an > 0.0 {
            let dq =
                nalgebra::UnitQuaternion::from_scaled_axis(V3::new(noise(rng, an), noise(rng, an), noise(rng, an)));
            let qq = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])) * dq;
            q = [qq.w, qq.i, qq.j, qq.k];
        }
        self.outputs.odometry.push(VehicleOdometry {
            timestamp_us: t_us,
            drone: (i + 1) as u8,
            position_ned_m: f32x3(&pos),
            q_wxyz: q.map(|v| v as f32),
            velocity_ned_m_s: f32x3(&vel),
            angular_velocity_frd_rad_s: f32x3(&s.omega),
        });
    }

    fn capture(
        &mut self,
        t_us: u64,
        drones: &[RigidBody],
        load: &RigidBody,
        cables: &Cables,
        marker_corners_frd: &[V3; 4],
        rng: &mut StdRng,
    ) {
        let Self {
            cfg,
            cable_segments,
            misses,
            pending,
            extrinsics,
            ..
        } = self;
        let cam = &cfg.camera;
        let t_s = t_us as f64 * 1e-6;
        cable_segments.clear();
        for (c, d) in drones.iter().enumerate() {
            for j in 0..cables.segments_per_cable() {
                cable_segments.push((cables.node(c, j, d, load), cables.node(c, j + 1, d, load)));
            }
        }
        let corners = marker_corners_frd.map(|p| load.pos_ned_m + load.rot * p);
        let normal = load.rot * V3::new(0.0, 0.0, -1.0);
        for (i, d) in drones.iter().enumerate() {
            if cam.blackouts.iter().any(|&(di, a, b)| di == i && t_s >= a && t_s < b) {
                misses[3] += 1;
                continue;
            }
            if cam.dropout_prob > 0.0 && rng.random::<f64>() < cam.dropout_prob {
                misses[2] += 1;
                continue;
            }
            let rot_w_c = d.rot * extrinsics.rot_body_from_cam;
            let pos = d.pos_ned_m + d.rot * extrinsics.position_frd_m;
            match camera::project_marker(cam, &pos, &rot_w_c, &corners, &normal, cable_segments) {
                Ok(px) => {
                    let mut corners_px = [[0.0f32; 2]; 4];
                    for (o, p) in corners_px.iter_mut().zip(px) {
                        *o = [
                            (p[0] + noise(rng, cam.pixel_noise_px)) as f32,
                            (p[1] + noise(rng, cam.pixel_noise_px)) as f32,
                        ];
                    }
                    pending.push(Pending {
                        release_us: t_us + (cam.latency_s * 1e6).round() as u64,
                        obs: MarkerObservation {
                            capture_timestamp_us: t_us,
                            drone: (i + 1) as u8,
                            camera_id: 0,
                            corners_px,
                        },
                    });
                }
                Err(Miss::OutOfView) | Err(Miss::BehindCamera) => misses[0] += 1,
                Err(Miss::Occluded) => misses[1] += 1,
                Err(Miss::MarkerFacingAway) => misses[4] += 1,
            }
        }
    }
}
