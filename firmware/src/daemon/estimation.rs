//! The load estimator in the daemon: the ESKF of `crate::estimator`, fed from this drone's
//! telemetry, the peers' PeerStatus poses and every drone's marker observations.
//!
//! The estimator runs on this daemon's clock. Drones' clocks are not synchronised, so a marker
//! observation's capture time is carried as an age: the publisher stamps `timestamp` (its
//! autopilot clock at publication) beside `timestamp_sample` (capture, same clock), and the
//! receiver places the capture at its own arrival time minus that age (LAN latency ignored).
//! Peers' attitude is yaw only (what PeerStatus carries); `estimator.drone_att_sigma_rad`
//! accounts for their tilt. There is no load IMU on the bus, so prediction is the cable model
//! (Eq. 4.23, 4.24), driven by the drones' positions, velocities and differentiated accelerations.
//! Without `[camera]` (or with more drones than the estimator handles) only the quasi-static
//! formation centre is published (source = SOURCE_QUASI_STATIC).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use slung_proto::AnyMessage;
use slung_proto::msg::{LoadPoseEstimate as ProtoEstimate, MarkerObservation as ProtoObservation, PeerStatus};

use super::config::{CameraConfig, EstimatorTuning};
use crate::config::CoreConfig;
use crate::estimator::{
    CableSample, DroneMotion, DroneSetup, EstimateSource, Estimator, EstimatorConfig, LoadModel, MAX_DRONES,
    MarkerObservation, PredictInput, ProcessNoise,
};
use crate::formation::Formation;
use crate::vision::{Camera, CameraMount, DronePose, Intrinsics, MarkerMount, MeasurementNoise};

/// Time constant of the low-pass on differentiated velocities.
const ACC_FILTER_S: f64 = 0.1;
/// Poses older than this are not used.
const POSE_STALE_US: u64 = 1_000_000;

/// One drone's last known motion, on this daemon's clock.
#[derive(Clone, Copy, Debug, Default)]
struct Track {
    t_us: u64,
    pos_ned_m: Vector3<f64>,
    vel_ned_m_s: Vector3<f64>,
    acc_ned_m_s2: Vector3<f64>,
    q_ned_frd: Option<UnitQuaternion<f64>>,
    known: bool,
}

impl Track {
    fn observe(&mut self, t_us: u64, pos: Vector3<f64>, vel: Vector3<f64>) {
        if self.known && t_us > self.t_us {
            let dt_s = (t_us - self.t_us) as f64 * 1e-6;
            let raw = (vel - self.vel_ned_m_s) / dt_s;
            self.acc_ned_m_s2 += (raw - self.acc_ned_m_s2) * (dt_s / (dt_s + ACC_FILTER_S));
        }
        self.t_us = t_us;
        self.pos_ned_m = pos;
        self.vel_ned_m_s = vel;
        self.known = true;
    }

    fn fresh(&self, now_us: u64) -> bool {
        self.known && now_us.saturating_sub(self.t_us) <= POSE_STALE_US
    }

    /// The pose at `t_us`, carried by the velocity from the last sample.
    fn pose_at(&self, t_us: u64) -> DronePose {
        let dt_s = (t_us as f64 - self.t_us as f64) * 1e-6;
        DronePose {
            pos_ned_m: self.pos_ned_m + self.vel_ned_m_s * dt_s,
            q_ned_frd: self.q_ned_frd.unwrap_or_else(UnitQuaternion::identity),
        }
    }
}

/// The daemon's estimation: inputs in, a proto LoadPoseEstimate out.
pub struct Estimation {
    drone_id: u8,
    drones: usize,
    origin_ned_m: Vector3<f64>,
    estimator: Option<Estimator>,
    has_camera: bool,
    tracks: [Track; crate::config::MAX_DRONES],
}

fn v3(a: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]))
}

fn quat(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    (q.norm() > 1e-6 && q.coords.iter().all(|c| c.is_finite())).then(|| UnitQuaternion::from_quaternion(q))
}

impl Estimation {
    pub fn new(core: &CoreConfig, camera: Option<&CameraConfig>, tuning: &EstimatorTuning) -> Self {
        let drones = usize::from(core.drones);
        let formation = Formation::new(&core.formation, core.drones);
        let estimator =
            (drones <= MAX_DRONES).then(|| Estimator::new(estimator_config(core, camera, tuning, &formation)));
        if estimator.is_none() {
            tracing::warn!(
                drones,
                max = MAX_DRONES,
                "more drones than the estimator handles: no load estimate"
            );
        }
        Self {
            drone_id: core.drone_id,
            drones,
            origin_ned_m: v3(core.mission.local_origin_ned_m),
            estimator,
            has_camera: camera.is_some(),
            tracks: [Track::default(); crate::config::MAX_DRONES],
        }
    }

    fn index(&self, drone_id: u8) -> Option<usize> {
        let i = usize::from(drone_id).checked_sub(1)?;
        (i < self.drones).then_some(i)
    }

    /// Feeds one message the estimation takes (this drone's position and attitude, a peer's
    /// status, any drone's marker observation, aged by `timestamp - timestamp_sample`), as
    /// received by `now_us`; anything else is ignored. The daemon feeds it its logged messages at
    /// each core step's time, and so does the replay of its log: the same estimates come out.
    pub fn take(&mut self, now_us: u64, message: &AnyMessage) {
        match message {
            AnyMessage::VehicleLocalPosition(p) => self.own_position(now_us, [p.x, p.y, p.z], [p.vx, p.vy, p.vz]),
            AnyMessage::VehicleAttitude(a) => self.own_attitude(a.q),
            AnyMessage::VehicleOdometry(o) => self.own_attitude(o.q),
            AnyMessage::PeerStatus(s) => self.peer(now_us, s),
            AnyMessage::MarkerObservation(o) => self.marker(now_us, o, o.timestamp.saturating_sub(o.timestamp_sample)),
            _ => {}
        }
    }

    /// This drone's attitude.
    fn own_attitude(&mut self, q: [f32; 4]) {
        if let (Some(i), Some(q)) = (self.index(self.drone_id), quat(q)) {
            self.tracks[i].q_ned_frd = Some(q);
        }
    }

    /// This drone's local position and velocity (autopilot local NED).
    fn own_position(&mut self, now_us: u64, local_ned_m: [f32; 3], vel_ned_m_s: [f32; 3]) {
        let Some(i) = self.index(self.drone_id) else { return };
        let pos = v3(local_ned_m) + self.origin_ned_m;
        let vel = v3(vel_ned_m_s).map(|v| if v.is_finite() { v } else { 0.0 });
        if !pos.iter().all(|v| v.is_finite()) {
            return;
        }
        self.tracks[i].observe(now_us, pos, vel);
        self.feed_pose(i, now_us);
        // Our own odometry paces the cable-model prediction.
        self.predict(now_us);
    }

    /// A peer's status: its world position, velocity and yaw.
    fn peer(&mut self, now_us: u64, status: &PeerStatus) {
        let Some(i) = self.index(status.drone_id) else { return };
        if status.drone_id == self.drone_id {
            return;
        }
        let (pos, vel) = (v3(status.position), v3(status.velocity));
        if !(pos.iter().chain(vel.iter()).all(|v| v.is_finite())) {
            return;
        }
        self.tracks[i].observe(now_us, pos, vel);
        if let Some(q) = quat(status.q) {
            self.tracks[i].q_ned_frd = Some(q);
        }
        self.feed_pose(i, now_us);
    }

    fn feed_pose(&mut self, i: usize, now_us: u64) {
        let pose = self.tracks[i].pose_at(now_us);
        if let Some(est) = &mut self.estimator {
            est.observe_drone_pose(i, now_us, pose);
        }
    }

    fn predict(&mut self, now_us: u64) {
        let Some(est) = &mut self.estimator else { return };
        if !self.has_camera || !self.tracks[..self.drones].iter().all(|t| t.fresh(now_us)) {
            return;
        }
        let mut drones = [DroneMotion::default(); MAX_DRONES];
        for (d, t) in drones.iter_mut().zip(&self.tracks) {
            *d = DroneMotion {
                pos_ned_m: t.pose_at(now_us).pos_ned_m,
                vel_ned_m_s: t.vel_ned_m_s,
                acc_ned_m_s2: t.acc_ned_m_s2,
            };
        }
        let sample = CableSample {
            timestamp_us: now_us,
            drones,
            count: self.drones,
        };
        // Two inputs at the same microsecond: the second adds nothing.
        let _ = est.predict(&PredictInput::Cable(sample));
    }

    /// A marker observation (own camera or a peer's), captured `age_us` before `now_us`.
    fn marker(&mut self, now_us: u64, obs: &ProtoObservation, age_us: u64) {
        let Some(i) = self.index(obs.drone_id) else { return };
        let Some(est) = &mut self.estimator else { return };
        let track = &self.tracks[i];
        if !self.has_camera || !track.fresh(now_us) {
            return;
        }
        let t_us = now_us.saturating_sub(age_us);
        let c = obs.corners_px.map(f64::from);
        let observation = MarkerObservation {
            timestamp_us: t_us,
            drone: i,
            corners_px: [[c[0], c[1]], [c[2], c[3]], [c[4], c[5]], [c[6], c[7]]],
            drone_pose: track.pose_at(t_us),
        };
        if let Err(e) = est.update_marker(&observation) {
            tracing::debug!(drone = obs.drone_id, error = %e, "marker observation refused");
        }
    }

    /// The estimate to publish now.
    pub fn estimate(&self, now_us: u64) -> Option<ProtoEstimate> {
        let est = self.estimator.as_ref()?.estimate();
        let source = match est.source {
            EstimateSource::Filter => ProtoEstimate::SOURCE_FILTER,
            EstimateSource::QuasiStatic => ProtoEstimate::SOURCE_QUASI_STATIC,
            EstimateSource::None => return None,
        };
        let f = |v: Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        Some(ProtoEstimate {
            timestamp: now_us,
            timestamp_sample: est.timestamp_us.min(now_us).max(1),
            drone_id: self.drone_id,
            source,
            position: f(est.pos_ned_m),
            q: est.q_wxyz().map(|c| c as f32),
            velocity: f(est.vel_ned_m_s),
            angular_velocity: f(est.ang_vel_frd_rad_s),
            pose_covariance: crate::estimator::LoadPoseEstimate::upper_triangle(&est.pose_covariance),
            velocity_covariance: crate::estimator::LoadPoseEstimate::upper_triangle(&est.velocity_covariance),
        })
    }
}

fn estimator_config(
    core: &CoreConfig,
    camera: Option<&CameraConfig>,
    tuning: &EstimatorTuning,
    formation: &Formation,
) -> EstimatorConfig {
    // Without a camera the filter never starts; these values only shape the quasi-static output.
    let marker_side_m = camera.map_or(0.2, |c| c.marker_size_m);
    let camera = camera.map_or(
        Camera {
            intrinsics: Intrinsics {
                fx_px: 500.0,
                fy_px: 500.0,
                cx_px: 320.0,
                cy_px: 240.0,
                width_px: 640.0,
                height_px: 480.0,
            },
            mount: CameraMount::tilted_forward(0.0, Vector3::zeros()),
        },
        |c| Camera {
            intrinsics: Intrinsics {
                fx_px: c.fx_px,
                fy_px: c.fy_px,
                cx_px: c.cx_px,
                cy_px: c.cy_px,
                width_px: c.width_px,
                height_px: c.height_px,
            },
            mount: CameraMount::tilted_forward(c.tilt_deg.to_radians(), Vector3::from(c.position_frd_m)),
        },
    );
    let drones = usize::from(core.drones).min(MAX_DRONES);
    let setup = |slot: usize| {
        let pose = formation.drone_in_load(slot as u8);
        let t = pose.translation.vector;
        let q = pose.rotation.into_inner();
        DroneSetup {
            camera,
            formation_pos_load_frd_m: Vector3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
            formation_load_from_drone: UnitQuaternion::from_quaternion(Quaternion::new(
                f64::from(q.w),
                f64::from(q.i),
                f64::from(q.j),
                f64::from(q.k),
            )),
        }
    };
    let f = &core.formation;
    let mut attach = [Vector3::zeros(); MAX_DRONES];
    for (slot, a) in attach.iter_mut().enumerate().take(drones) {
        let phi = f64::from(formation.slot_angle_rad(slot as u8));
        let r = f64::from(f.attach_radius_m);
        *a = Vector3::new(r * phi.cos(), r * phi.sin(), f64::from(f.load_attach_z_m));
    }
    let mut config = EstimatorConfig::new(
        core::array::from_fn(|i| setup(i.min(drones.saturating_sub(1)))),
        drones,
        MarkerMount::on_top(marker_side_m, tuning.marker_height_m),
        LoadModel {
            mass_kg: f64::from(f.load_mass_kg),
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::from(tuning.load_inertia_kg_m2)),
            attach_frd_m: attach,
            cable_length_m: [f64::from(f.cable_length_m); MAX_DRONES],
        },
        MeasurementNoise {
            pixel_sigma_px: tuning.pixel_sigma_px,
            drone_pos_sigma_m: tuning.drone_pos_sigma_m,
            drone_att_sigma_rad: tuning.drone_att_sigma_rad,
        },
        ProcessNoise {
            accel_m_s2_rt_hz: 0.1,
            gyro_rad_s_rt_hz: 0.01,
            cable_accel_m_s2_rt_hz: tuning.cable_accel_m_s2_rt_hz,
            cable_ang_accel_rad_s2_rt_hz: tuning.cable_ang_accel_rad_s2_rt_hz,
        },
    );
    if let Some(gate) = tuning.gate_chi2 {
        config.gate_chi2 = gate;
    }
    if let Some(coast_s) = tuning.max_coast_s {
        config.max_coast_us = crate::config::secs_to_us(coast_s as f32);
    }
    config
}
