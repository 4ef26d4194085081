//! The load estimation fed from the bus: the ESKF of `crate::estimator`, fed from this drone's
//! telemetry, the peers' PeerStatus poses and every drone's marker observations, as proto
//! messages. Portable (no_std, heap-free) so the daemon, a log replay and a lockstep simulation
//! all run the same bookkeeping and get the same estimates.
//!
//! The estimator runs on the receiving drone's clock. Drones' clocks are not synchronised, so a
//! marker observation's capture time is carried as an age: the publisher stamps `timestamp` (its
//! autopilot clock at publication) beside `timestamp_sample` (capture, same clock), and the
//! receiver places the capture at its own arrival time minus that age (LAN latency ignored).
//! Peers' attitude is what their PeerStatus carries (their autopilot's, at 10 Hz); a drone's
//! pose is only used once its attitude is known. There is no load IMU on the bus, so prediction is the cable model (Eq. 4.23,
//! 4.24), driven by the drones' positions, velocities and differentiated accelerations. Without a
//! camera (or with more drones than the estimator handles) only the quasi-static formation
//! centre is published (source = SOURCE_QUASI_STATIC).

use heapless::Deque;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use slung_proto::AnyMessage;
use slung_proto::msg::{LoadPoseEstimate as ProtoEstimate, MarkerObservation as ProtoObservation, PeerStatus};

use crate::config::{CoreConfig, EstimatorTuning};
use crate::estimator::{
    CableSample, DroneMotion, DroneSetup, EstimateSource, Estimator, EstimatorConfig, EstimatorError, LoadModel,
    MAX_DRONES, MarkerObservation, PredictInput, ProcessNoise,
};
use crate::formation::Formation;
use crate::vision::{Camera, CameraMount, DronePose, Intrinsics, MarkerMount, MeasurementNoise};

/// The camera every drone carries (the same on each) and the marker it watches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerCamera {
    pub camera: Camera,
    /// Side length of the square marker on the load.
    pub marker_side_m: f64,
}

/// Time constant of the low-pass on differentiated velocities.
const ACC_FILTER_S: f64 = 0.1;
/// Poses older than this are not used.
const POSE_STALE_US: u64 = 1_000_000;

/// Attitude samples kept per drone: a marker is placed with the attitude its drone had at the
/// capture, up to 16 samples back (0.3 s of 50 Hz telemetry, 1.6 s of 10 Hz peer status).
const ATTITUDE_HISTORY: usize = 16;

/// One drone's last known motion and its recent attitudes, on this daemon's clock.
#[derive(Clone, Debug, Default)]
struct Track {
    t_us: u64,
    pos_ned_m: Vector3<f64>,
    vel_ned_m_s: Vector3<f64>,
    acc_ned_m_s2: Vector3<f64>,
    attitudes: Deque<(u64, UnitQuaternion<f64>), ATTITUDE_HISTORY>,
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

    /// A new attitude sample; one at the same time as the newest replaces it, an older one is
    /// dropped (samples stay in time order).
    fn observe_attitude(&mut self, t_us: u64, q: UnitQuaternion<f64>) {
        match self.attitudes.back() {
            Some(&(t, _)) if t > t_us => return,
            Some(&(t, _)) if t == t_us => {
                self.attitudes.pop_back();
            }
            _ => {}
        }
        if self.attitudes.is_full() {
            self.attitudes.pop_front();
        }
        // Room was made above, so this cannot fail.
        let _ = self.attitudes.push_back((t_us, q));
    }

    /// The attitude at `t_us`, blended between the samples around it. A yawing formation turns
    /// 4 degrees in a camera's 0.1 s latency, so the latest attitude would misplace the marker by
    /// that much. Past the newest sample it is carried on at the rate of the last two; before
    /// the oldest it is the oldest.
    fn attitude_at(&self, t_us: u64) -> Option<UnitQuaternion<f64>> {
        let mut newer = *self.attitudes.back()?;
        let mut older_samples = self.attitudes.iter().rev().skip(1);
        if t_us >= newer.0 {
            let Some(&(t_old, q_old)) = older_samples.next() else {
                return Some(newer.1);
            };
            let rate = (q_old.inverse() * newer.1).scaled_axis() / (newer.0 - t_old) as f64;
            let ahead_us = (t_us - newer.0).min(POSE_STALE_US) as f64;
            return Some(newer.1 * UnitQuaternion::from_scaled_axis(rate * ahead_us));
        }
        for &(t, q) in older_samples {
            if t <= t_us {
                return Some(blend(&q, &newer.1, (t_us - t) as f64 / (newer.0 - t) as f64));
            }
            newer = (t, q);
        }
        Some(newer.1)
    }

    /// Position recent and attitude known: a marker seen from this drone can be placed.
    fn fresh(&self, now_us: u64) -> bool {
        self.known && !self.attitudes.is_empty() && now_us.saturating_sub(self.t_us) <= POSE_STALE_US
    }

    fn position_at(&self, t_us: u64) -> Vector3<f64> {
        let dt_s = (t_us as f64 - self.t_us as f64) * 1e-6;
        self.pos_ned_m + self.vel_ned_m_s * dt_s
    }

    /// The pose at `t_us`: the position carried by the velocity from the last sample, the
    /// attitude from the recent ones; none before the attitude is known (an assumed one would
    /// misplace every marker this drone sees).
    fn pose_at(&self, t_us: u64) -> Option<DronePose> {
        Some(DronePose {
            pos_ned_m: self.position_at(t_us),
            q_ned_frd: self.attitude_at(t_us)?,
        })
    }
}

/// The estimation: proto messages in, a proto LoadPoseEstimate out.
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

/// The attitude `f` of the way from `a` to `b` (normalised lerp, the short way round: a
/// quaternion and its negative are the same attitude).
fn blend(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, f: f64) -> UnitQuaternion<f64> {
    let b = if a.coords.dot(&b.coords) < 0.0 {
        -b.into_inner()
    } else {
        b.into_inner()
    };
    UnitQuaternion::from_quaternion(a.into_inner().lerp(&b, f))
}

fn quat(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    (q.norm() > 1e-6 && q.coords.iter().all(|c| c.is_finite())).then(|| UnitQuaternion::from_quaternion(q))
}

impl Estimation {
    /// Without `camera` the filter never starts and only the quasi-static centre comes out.
    pub fn new(core: &CoreConfig, camera: Option<&MarkerCamera>, tuning: &EstimatorTuning) -> Self {
        let drones = usize::from(core.drones);
        let formation = Formation::new(&core.formation, core.drones);
        let estimator =
            (drones <= MAX_DRONES).then(|| Estimator::new(estimator_config(core, camera, tuning, &formation)));
        Self {
            drone_id: core.drone_id,
            drones,
            origin_ned_m: v3(core.mission.local_origin_ned_m),
            estimator,
            has_camera: camera.is_some(),
            tracks: core::array::from_fn(|_| Track::default()),
        }
    }

    /// False with more drones than the estimator handles: then there is no estimate at all.
    pub fn is_available(&self) -> bool {
        self.estimator.is_some()
    }

    fn index(&self, drone_id: u8) -> Option<usize> {
        let i = usize::from(drone_id).checked_sub(1)?;
        (i < self.drones).then_some(i)
    }

    /// Feeds one message the estimation takes (this drone's position and attitude, a peer's
    /// status, any drone's marker observation, aged by `timestamp - timestamp_sample`), as
    /// received by `now_us`; anything else is ignored. The daemon feeds it its logged messages at
    /// each core step's time, and so does the replay of its log: the same estimates come out.
    /// Err: a marker observation the filter refused (its corners gave no pose).
    pub fn take(&mut self, now_us: u64, message: &AnyMessage) -> Result<(), EstimatorError> {
        match message {
            AnyMessage::VehicleLocalPosition(p) => self.own_position(now_us, [p.x, p.y, p.z], [p.vx, p.vy, p.vz]),
            AnyMessage::VehicleAttitude(a) => self.own_attitude(now_us, a.q),
            AnyMessage::VehicleOdometry(o) => {
                // The attitude first: the position feeds the pose and paces the prediction.
                self.own_attitude(now_us, o.q);
                if let Some(p) = o.position_ned() {
                    self.own_position(now_us, p, o.velocity_ned().unwrap_or([f32::NAN; 3]));
                }
            }
            AnyMessage::PeerStatus(s) => self.peer(now_us, s),
            AnyMessage::MarkerObservation(o) => {
                return self.marker(now_us, o, o.timestamp.saturating_sub(o.timestamp_sample));
            }
            _ => {}
        }
        Ok(())
    }

    /// One step, in the order the daemon, `slung-hil fly` and the replay all keep (a log replays
    /// identically only so): what `arrived` since the last step, taken at the step's time, then
    /// the estimate if one is `due`, from everything taken, this step's included. `refused` hears
    /// of each marker observation the filter refused.
    pub fn step(
        &mut self,
        now_us: u64,
        arrived: impl IntoIterator<Item = AnyMessage>,
        due: bool,
        mut refused: impl FnMut(EstimatorError),
    ) -> Option<ProtoEstimate> {
        for m in arrived {
            if let Err(e) = self.take(now_us, &m) {
                refused(e);
            }
        }
        if due { self.estimate(now_us) } else { None }
    }

    /// This drone's attitude.
    fn own_attitude(&mut self, now_us: u64, q: [f32; 4]) {
        if let (Some(i), Some(q)) = (self.index(self.drone_id), quat(q)) {
            self.tracks[i].observe_attitude(now_us, q);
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
            self.tracks[i].observe_attitude(now_us, q);
        }
        self.feed_pose(i, now_us);
    }

    fn feed_pose(&mut self, i: usize, now_us: u64) {
        if let (Some(pose), Some(est)) = (self.tracks[i].pose_at(now_us), &mut self.estimator) {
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
                pos_ned_m: t.position_at(now_us),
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
    fn marker(&mut self, now_us: u64, obs: &ProtoObservation, age_us: u64) -> Result<(), EstimatorError> {
        let Some(i) = self.index(obs.drone_id) else {
            return Ok(());
        };
        let Some(est) = &mut self.estimator else { return Ok(()) };
        let track = &self.tracks[i];
        let t_us = now_us.saturating_sub(age_us);
        if !self.has_camera || !track.fresh(now_us) {
            return Ok(());
        }
        let Some(drone_pose) = track.pose_at(t_us) else {
            return Ok(());
        };
        let c = obs.corners_px.map(f64::from);
        let observation = MarkerObservation {
            timestamp_us: t_us,
            drone: i,
            corners_px: [[c[0], c[1]], [c[2], c[3]], [c[4], c[5]], [c[6], c[7]]],
            drone_pose,
        };
        est.update_marker(&observation).map(|_| ())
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

/// A marker observation taken `waited_us` after it arrived (slungd and `fly` hold peers'
/// observations for their next step): its age (`timestamp - timestamp_sample`) grows by the
/// wait, so [`Estimation::take`] still places the capture where it was.
pub fn waited(mut observation: ProtoObservation, waited_us: u64) -> ProtoObservation {
    observation.timestamp = observation.timestamp.saturating_add(waited_us);
    observation
}

/// Drone `slot`'s place in the load frame (T_L^di, R_L^di), in the estimator's f64.
fn slot_in_load(formation: &Formation, slot: u8) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let pose = formation.drone_in_load(slot);
    let q = pose.rotation.into_inner();
    let q = Quaternion::new(f64::from(q.w), f64::from(q.i), f64::from(q.j), f64::from(q.k));
    (
        pose.translation.vector.map(f64::from),
        UnitQuaternion::from_quaternion(q),
    )
}

fn estimator_config(
    core: &CoreConfig,
    camera: Option<&MarkerCamera>,
    tuning: &EstimatorTuning,
    formation: &Formation,
) -> EstimatorConfig {
    // Without a camera the filter never starts; these values only shape the quasi-static output.
    let MarkerCamera { camera, marker_side_m } = camera.copied().unwrap_or(MarkerCamera {
        camera: Camera {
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
        marker_side_m: 0.2,
    });
    let drones = usize::from(core.drones).min(MAX_DRONES);
    let setup = |slot: usize| {
        let (formation_pos_load_frd_m, formation_load_from_drone) = slot_in_load(formation, slot as u8);
        DroneSetup {
            camera,
            formation_pos_load_frd_m,
            formation_load_from_drone,
        }
    };
    let f = &core.formation;
    let mut attach = [Vector3::zeros(); MAX_DRONES];
    for (slot, a) in attach.iter_mut().enumerate().take(drones) {
        let phi = f64::from(formation.slot_angle_rad(slot as u8));
        let r = f64::from(f.attach_radius_m);
        let (s, c) = libm::sincos(phi);
        *a = Vector3::new(r * c, r * s, f64::from(f.load_attach_z_m));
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

#[cfg(test)]
mod tests {
    use slung_proto::msg::{VehicleAttitude, VehicleLocalPosition};

    use super::*;
    use crate::vision::marker_corners;

    /// The deployed camera (firmware/deploy/config), 30 deg forward.
    fn camera() -> MarkerCamera {
        MarkerCamera {
            camera: Camera {
                intrinsics: Intrinsics {
                    fx_px: 940.0,
                    fy_px: 940.0,
                    cx_px: 640.0,
                    cy_px: 360.0,
                    width_px: 1280.0,
                    height_px: 720.0,
                },
                mount: CameraMount::tilted_forward(30f64.to_radians(), Vector3::new(0.05, 0.0, 0.06)),
            },
            marker_side_m: 0.12,
        }
    }

    /// Drone `slot`'s pose in formation about a level load at `load_ned_m` with yaw 0.
    fn drone_pose(core: &CoreConfig, load_ned_m: Vector3<f64>, slot: u8) -> DronePose {
        let (t, q_ned_frd) = slot_in_load(&Formation::new(&core.formation, core.drones), slot);
        DronePose {
            pos_ned_m: load_ned_m + t,
            q_ned_frd,
        }
    }

    fn f3(v: Vector3<f64>) -> [f32; 3] {
        [v.x as f32, v.y as f32, v.z as f32]
    }

    fn q4(q: UnitQuaternion<f64>) -> [f32; 4] {
        [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
    }

    /// Every drone's pose as drone 1 receives it: its own autopilot's, the peers' PeerStatus.
    fn feed_poses(estimation: &mut Estimation, core: &CoreConfig, now_us: u64, load_ned_m: Vector3<f64>) {
        feed_moving_poses(estimation, core, now_us, load_ned_m, Vector3::zeros());
    }

    /// [`feed_poses`] for a formation moving at `vel_ned_m_s`.
    fn feed_moving_poses(
        estimation: &mut Estimation,
        core: &CoreConfig,
        now_us: u64,
        load_ned_m: Vector3<f64>,
        vel_ned_m_s: Vector3<f64>,
    ) {
        for slot in 0..core.drones {
            let pose = drone_pose(core, load_ned_m, slot);
            let drone_id = slot + 1;
            let messages = if drone_id == core.drone_id {
                [
                    AnyMessage::VehicleAttitude(VehicleAttitude {
                        timestamp: now_us,
                        q: q4(pose.q_ned_frd),
                        ..Default::default()
                    }),
                    AnyMessage::VehicleLocalPosition(VehicleLocalPosition {
                        timestamp: now_us,
                        x: pose.pos_ned_m.x as f32,
                        y: pose.pos_ned_m.y as f32,
                        z: pose.pos_ned_m.z as f32,
                        vx: vel_ned_m_s.x as f32,
                        vy: vel_ned_m_s.y as f32,
                        vz: vel_ned_m_s.z as f32,
                        ..Default::default()
                    }),
                ]
            } else {
                let status = AnyMessage::PeerStatus(PeerStatus {
                    timestamp: now_us,
                    drone_id,
                    position: f3(pose.pos_ned_m),
                    q: q4(pose.q_ned_frd),
                    velocity: f3(vel_ned_m_s),
                    ..Default::default()
                });
                [status, status]
            };
            for m in &messages {
                estimation.take(now_us, m).unwrap();
            }
        }
    }

    /// The marker corners drone `slot`'s camera sees on a level load at `load_ned_m`.
    fn corners_seen(core: &CoreConfig, load_ned_m: Vector3<f64>, slot: u8) -> [f32; 8] {
        let cam = camera();
        let marker = MarkerMount::on_top(cam.marker_side_m, EstimatorTuning::default().marker_height_m);
        let drone = drone_pose(core, load_ned_m, slot);
        let ned_from_cam = drone.q_ned_frd * cam.camera.mount.body_from_cam;
        let cam_pos_ned = drone.pos_ned_m + drone.q_ned_frd * cam.camera.mount.pos_body_frd_m;
        let mut px = [0f32; 8];
        for (i, corner) in marker_corners(marker.side_m).iter().enumerate() {
            let world = load_ned_m + marker.pos_load_frd_m + marker.load_from_marker * corner;
            let pixel = cam
                .camera
                .intrinsics
                .project(&(ned_from_cam.inverse() * (world - cam_pos_ned)));
            let pixel = pixel
                .filter(|p| cam.camera.intrinsics.in_image(*p))
                .expect("marker in view");
            (px[2 * i], px[2 * i + 1]) = (pixel[0] as f32, pixel[1] as f32);
        }
        px
    }

    #[test]
    fn quasi_static_centre_from_the_formation_until_a_marker_starts_the_filter() {
        let core = CoreConfig::default();
        let mut estimation = Estimation::new(&core, Some(&camera()), &EstimatorTuning::default());
        assert!(
            estimation.estimate(0).is_none(),
            "no drone pose yet: nothing to publish"
        );
        let load = Vector3::new(3.0, -2.0, -1.5);
        for k in 0..=50u64 {
            feed_poses(&mut estimation, &core, k * 20_000, load);
        }
        let now_us = 1_000_000;
        let quasi = estimation.estimate(now_us).unwrap();
        assert_eq!(quasi.source, ProtoEstimate::SOURCE_QUASI_STATIC);
        assert!((v3(quasi.position) - load).norm() < 1e-4, "{:?}", quasi.position);

        // Drone 2's camera, captured 30 ms before it was published.
        let observation = ProtoObservation {
            timestamp: 5_030_000,
            timestamp_sample: 5_000_000,
            drone_id: 2,
            corners_px: corners_seen(&core, load, 1),
            ..Default::default()
        };
        estimation
            .take(now_us, &AnyMessage::MarkerObservation(observation))
            .unwrap();
        let filtered = estimation.estimate(now_us).unwrap();
        assert_eq!(filtered.source, ProtoEstimate::SOURCE_FILTER);
        assert!((v3(filtered.position) - load).norm() < 5e-3, "{:?}", filtered.position);
        let attitude_error = quat(filtered.q).unwrap().angle();
        assert!(
            attitude_error < 0.5f64.to_radians(),
            "{} deg",
            attitude_error.to_degrees()
        );
    }

    #[test]
    fn an_observation_that_waited_for_the_step_is_placed_at_its_capture() {
        let core = CoreConfig::default();
        // The formation flies north at 1 m/s: a capture placed 20 ms late is 2 cm off.
        let vel = Vector3::new(1.0, 0.0, 0.0);
        let load_at = |t_us: u64| Vector3::new(3.0, -2.0, -1.5) + vel * (t_us as f64 * 1e-6);
        let fed = || {
            let mut estimation = Estimation::new(&core, Some(&camera()), &EstimatorTuning::default());
            for k in 0..=50u64 {
                feed_moving_poses(&mut estimation, &core, k * 20_000, load_at(k * 20_000), vel);
            }
            estimation
        };
        let (arrived_us, step_us) = (1_000_000, 1_020_000);
        // Drone 2's camera, captured 30 ms before it was published (and arrived).
        let observation = ProtoObservation {
            timestamp: 5_030_000,
            timestamp_sample: 5_000_000,
            drone_id: 2,
            corners_px: corners_seen(&core, load_at(arrived_us - 30_000), 1),
            ..Default::default()
        };
        let marker = |o| [AnyMessage::MarkerObservation(o)];
        let refused = |e| panic!("refused: {e:?}");
        let position = |e: Option<ProtoEstimate>| v3(e.expect("an estimate").position);
        let on_arrival = position(fed().step(arrived_us, marker(observation), true, refused));
        let waited_for_the_step = fed().step(
            step_us,
            marker(waited(observation, step_us - arrived_us)),
            true,
            refused,
        );
        let unaged = position(fed().step(step_us, marker(observation), true, refused));
        assert!((position(waited_for_the_step) - on_arrival).norm() < 1e-6);
        // The filter starts at the capture, with the load where it was then.
        assert!(
            (on_arrival - load_at(arrived_us - 30_000)).norm() < 5e-3,
            "{on_arrival:?}"
        );
        assert!(
            (unaged - on_arrival).norm() > 0.01,
            "without the wait the capture is placed 20 ms late: {unaged:?}"
        );
    }

    #[test]
    fn accelerations_are_differentiated_and_low_passed() {
        let core = CoreConfig::default();
        let mut estimation = Estimation::new(&core, None, &EstimatorTuning::default());
        let level = AnyMessage::VehicleAttitude(VehicleAttitude {
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        });
        estimation.take(0, &level).unwrap();
        let acc = Vector3::new(1.0, -0.5, 0.2);
        for k in 0..=100u64 {
            let t_s = k as f64 * 0.02;
            let v = acc * t_s;
            let message = AnyMessage::VehicleLocalPosition(VehicleLocalPosition {
                timestamp: k * 20_000,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
                ..Default::default()
            });
            estimation.take(k * 20_000, &message).unwrap();
        }
        let own = estimation.tracks[0].clone();
        // 2 s is 20 filter time constants: the lag has died out.
        assert!(
            (own.acc_ned_m_s2 - acc).norm() < 1e-3 * acc.norm(),
            "{:?}",
            own.acc_ned_m_s2
        );
        assert!(own.fresh(2_000_000 + POSE_STALE_US));
        assert!(!own.fresh(2_000_001 + POSE_STALE_US));
        let mut unknown_attitude = own;
        unknown_attitude.attitudes.clear();
        assert!(
            !unknown_attitude.fresh(2_000_000),
            "no attitude, no pose to place a marker with"
        );
    }

    #[test]
    fn a_marker_is_placed_with_the_attitude_its_drone_had_at_the_capture() {
        // Yawing at 0.75 rad/s (the thesis circle), attitude at 50 Hz, one sample sign-flipped.
        let rate = 0.75e-6;
        let yaw = |t_us: u64| UnitQuaternion::from_euler_angles(0.0, 0.0, rate * t_us as f64);
        let mut track = Track::default();
        for k in 0..40u64 {
            let q = yaw(k * 20_000);
            let q = if k == 30 {
                UnitQuaternion::new_unchecked(-q.into_inner())
            } else {
                q
            };
            track.observe_attitude(k * 20_000, q);
        }
        let newest_us = 39 * 20_000;
        assert_eq!(track.attitudes.len(), ATTITUDE_HISTORY);
        // 0.1 s before the newest sample, between two samples: 4.3 degrees from the newest.
        let capture_us = newest_us - 100_000 - 7_000;
        let error = |t_us| track.attitude_at(t_us).unwrap().angle_to(&yaw(t_us)).to_degrees();
        assert!(error(capture_us) < 0.01, "{}", error(capture_us));
        assert!(yaw(newest_us).angle_to(&yaw(capture_us)).to_degrees() > 4.0);
        // Across the flipped sample and past the newest: carried on at the rate.
        assert!(error(30 * 20_000 - 5_000) < 0.01 && error(30 * 20_000 + 5_000) < 0.01);
        assert!(error(newest_us + 30_000) < 0.01, "{}", error(newest_us + 30_000));
        // Older than what is kept: the oldest kept.
        let oldest = track.attitudes.front().unwrap().1;
        assert_eq!(track.attitude_at(0), Some(oldest));
        // Time order is kept: an older sample is dropped, one at the newest time replaces it.
        track.observe_attitude(newest_us - 1, UnitQuaternion::identity());
        assert_eq!(track.attitude_at(newest_us), Some(yaw(newest_us)));
        track.observe_attitude(newest_us, UnitQuaternion::identity());
        assert_eq!(track.attitude_at(newest_us), Some(UnitQuaternion::identity()));
    }

    #[test]
    fn attitudes_taken_from_the_bus_are_stamped_with_their_arrival() {
        // This drone's attitude and a peer's, yawing in step at 0.75 rad/s, arrive at 50 Hz: a
        // marker captured 0.1 s ago is placed with the attitude of 0.1 s ago (4.3 degrees back).
        let core = CoreConfig::default();
        let mut estimation = Estimation::new(&core, Some(&camera()), &EstimatorTuning::default());
        let yaw = |t_us: u64| UnitQuaternion::from_euler_angles(0.0, 0.0, 0.75e-6 * t_us as f64);
        let q4 = |q: UnitQuaternion<f64>| [q.w, q.i, q.j, q.k].map(|v| v as f32);
        let now_us = 1_000_000;
        for k in 0..=50u64 {
            let t = k * 20_000;
            let own = AnyMessage::VehicleAttitude(VehicleAttitude {
                q: q4(yaw(t)),
                ..Default::default()
            });
            let peer = AnyMessage::PeerStatus(PeerStatus {
                drone_id: 2,
                q: q4(yaw(t)),
                ..Default::default()
            });
            estimation.take(t, &own).unwrap();
            estimation.take(t, &peer).unwrap();
        }
        let capture_us = now_us - 100_000;
        for i in [0, 1] {
            let q = estimation.tracks[i].attitude_at(capture_us).unwrap();
            assert!(q.angle_to(&yaw(capture_us)).to_degrees() < 0.01, "drone {}", i + 1);
        }
    }

    #[test]
    fn own_echo_foreign_ids_and_non_finite_poses_are_ignored() {
        let core = CoreConfig::default();
        let mut estimation = Estimation::new(&core, Some(&camera()), &EstimatorTuning::default());
        let status = |drone_id, position| {
            AnyMessage::PeerStatus(PeerStatus {
                timestamp: 1,
                drone_id,
                position,
                q: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            })
        };
        for m in [
            status(core.drone_id, [1.0, 2.0, -3.0]),
            status(core.drones + 1, [1.0, 2.0, -3.0]),
            status(0, [1.0, 2.0, -3.0]),
            status(2, [f32::NAN, 2.0, -3.0]),
        ] {
            estimation.take(1_000, &m).unwrap();
        }
        assert!(estimation.tracks.iter().all(|t| !t.known));
        assert!(estimation.estimate(1_000).is_none());
        // A marker from a drone whose pose is unknown cannot be placed: it is dropped, not an error.
        let observation = AnyMessage::MarkerObservation(ProtoObservation {
            drone_id: 2,
            corners_px: corners_seen(&core, Vector3::new(0.0, 0.0, -1.5), 1),
            ..Default::default()
        });
        estimation.take(1_000, &observation).unwrap();
        assert!(estimation.estimate(1_000).is_none());
    }

    #[test]
    fn more_drones_than_the_estimator_handles_give_no_estimate() {
        let with = |drones: usize| {
            let core = CoreConfig {
                drones: drones as u8,
                ..CoreConfig::default()
            };
            Estimation::new(&core, Some(&camera()), &EstimatorTuning::default()).is_available()
        };
        assert!(with(MAX_DRONES));
        assert!(!with(MAX_DRONES + 1));
    }
}
