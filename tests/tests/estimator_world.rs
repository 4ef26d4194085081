//! The on-board load estimator (slung-firmware) on data from the physics world (slung-host-sim):
//! the thesis estimator test (1 m chain cables, the load carried on a 2 m circle at 1.5 m/s),
//! with camera pixel noise and dropouts and 0.1 m drone position noise, scored against the
//! world's load truth. Issue 6, "All test data comes from the physics world". Then the same under
//! real-world conditions: one camera blind for 50 s, a smaller marker and more pixel noise (IPPE's
//! two solutions swap), 100 ms measurement latency.

use slung_firmware::estimator::{
    CableSample, DroneMotion, DroneSetup, EstimateSource, Estimator, EstimatorConfig, GRAVITY_M_S2, ImuSample,
    LoadModel, MAX_DRONES, MarkerObservation, PredictInput, ProcessNoise, UpdateOutcome,
};
use slung_firmware::vision::nalgebra::{Matrix3, Matrix6, Quaternion, Rotation3, UnitQuaternion, Vector3, Vector6};
use slung_firmware::vision::{Camera, CameraMount, DronePose, Intrinsics, MarkerMount, MeasurementNoise};
use slung_host_sim::world::{Scenario, TrajectorySetpoint, V3, VehicleOdometry, World, WorldConfig};

const DRONES: usize = 3;
const RADIUS_M: f64 = 2.0;
const SPEED_M_S: f64 = 1.5;
const RAMP_S: f64 = 6.0;
const CIRCLE_START_S: f64 = 1.0;
/// What a flight's sensors are like.
#[derive(Clone, Copy, Debug)]
struct Conditions {
    flight_s: f64,
    pixel_noise_px: f64,
    marker_side_m: f64,
    latency_s: f64,
    /// Drone 1's camera is blind from `start_s` for `duration_s`.
    blind: Option<(f64, f64)>,
    seed: u64,
}

impl Conditions {
    /// The thesis's estimator test, with a short blackout of one camera.
    fn thesis() -> Self {
        Self {
            flight_s: 28.0,
            pixel_noise_px: 0.5,
            marker_side_m: 0.12,
            latency_s: 0.0,
            blind: None,
            seed: 11,
        }
    }

    /// Issue 6's real-world conditions.
    fn real_world() -> Self {
        Self {
            flight_s: 70.0,
            pixel_noise_px: 1.5,
            marker_side_m: 0.1,
            latency_s: 0.1,
            blind: Some((10.0, 50.0)),
            seed: 12,
        }
    }
}
/// Errors are scored once the circle is flown at full speed and the filter has settled.
const SCORE_FROM_S: f64 = 8.0;
/// The thesis's position measurement noise, on the drones' odometry.
const DRONE_POS_SIGMA_M: f64 = 0.1;
const DRONE_VEL_SIGMA_M_S: f64 = 0.02;
const DRONE_ATT_SIGMA_RAD: f64 = 0.005;
const ACCEL_DENSITY_M_S2_RT_HZ: f64 = 0.01;
const GYRO_DENSITY_RAD_S_RT_HZ: f64 = 0.001;
/// The cable model's own error: its drone accelerations are differentiated, filtered odometry.
const CABLE_ACCEL_DENSITY_M_S2_RT_HZ: f64 = 0.3;
const CABLE_ANG_ACCEL_DENSITY_RAD_S2_RT_HZ: f64 = 1.0;

fn scenario_toml(load_imu: bool, c: &Conditions) -> String {
    let flight_s = c.flight_s;
    let pixel_noise_px = c.pixel_noise_px;
    let latency_s = c.latency_s;
    let seed = c.seed;
    let mut blackouts = vec!["{ drone = 2, start_s = 12.0, duration_s = 1.5 }".to_string()];
    if let Some((start_s, duration_s)) = c.blind {
        blackouts.push(format!(
            "{{ drone = 1, start_s = {start_s}, duration_s = {duration_s} }}"
        ));
    }
    let blackouts = blackouts.join(", ");
    format!(
        r#"
[mission]
drones = 3
trajectory = "circle"
radius_m = {RADIUS_M}
speed_m_s = {SPEED_M_S}
duration_s = {flight_s}

[world]
cable = "chain"
cable_links = 15
cable_length_m = 1.0
load_mass_kg = 1.62
formation_radius_m = 0.6
start = "hover"
hover_height_m = 2.5

[effects]
# The thesis box (0.3 m x 0.3 m face): its drag damps the pendulum swing as in the air.
load_drag_cd_area_m2 = 0.09

[sensors]
position_noise_m = {DRONE_POS_SIGMA_M}
pixel_noise_px = {pixel_noise_px}
measurement_latency_s = {latency_s}
camera = true
load_imu = {load_imu}
camera_dropout_prob = 0.1
camera_blackout = [{blackouts}]

[sim]
dt_s = 0.001
seed = {seed}
"#
    )
}

fn world(load_imu: bool, c: &Conditions) -> World {
    let scenario = Scenario::from_toml_str(&scenario_toml(load_imu, c), "estimator_world.toml")
        .expect("the inline scenario is valid");
    let mut cfg = WorldConfig::from_scenario(&scenario);
    cfg.load.marker_side_m = c.marker_side_m;
    // The estimator's gravity, so a constant difference in g does not show up as an IMU bias.
    cfg.gravity_m_s2 = GRAVITY_M_S2;
    cfg.sensors.velocity_noise_m_s = DRONE_VEL_SIGMA_M_S;
    cfg.sensors.attitude_noise_rad = DRONE_ATT_SIGMA_RAD;
    cfg.sensors.accel_noise_m_s2 = ACCEL_DENSITY_M_S2_RT_HZ * cfg.sensors.imu_rate_hz.sqrt();
    cfg.sensors.gyro_noise_rad_s = GYRO_DENSITY_RAD_S_RT_HZ * cfg.sensors.imu_rate_hz.sqrt();
    cfg.sensors.mocap_noise_m = 0.0;
    World::new(cfg).expect("the world configuration is valid")
}

/// The load reference on the circle: position, velocity, acceleration, yaw and its rates.
struct Reference {
    p: V3,
    v: V3,
    a: V3,
    yaw: f64,
    yaw_rate: f64,
    yaw_acc: f64,
}

fn reference(t: f64, z: f64) -> Reference {
    let w = SPEED_M_S / RADIUS_M;
    let s = (t - CIRCLE_START_S).max(0.0);
    // A raised-cosine speed ramp, much longer than the pendulum period, so the load hardly swings.
    let k = std::f64::consts::PI / RAMP_S;
    let (th, thd, thdd) = if s < RAMP_S {
        (
            0.5 * w * (s - (k * s).sin() / k),
            0.5 * w * (1.0 - (k * s).cos()),
            0.5 * w * k * (k * s).sin(),
        )
    } else {
        (0.5 * w * RAMP_S + w * (s - RAMP_S), w, 0.0)
    };
    let r = RADIUS_M;
    Reference {
        p: V3::new(r * (th.cos() - 1.0), r * th.sin(), z),
        v: V3::new(-r * th.sin() * thd, r * th.cos() * thd, 0.0),
        a: V3::new(
            -r * (th.cos() * thd * thd + th.sin() * thdd),
            r * (-th.sin() * thd * thd + th.cos() * thdd),
            0.0,
        ),
        // The load turns with the circle (DESIGN.md §2: load yaw = yaw0 + th), as in the thesis.
        yaw: th,
        yaw_rate: thd,
        yaw_acc: thdd,
    }
}

/// Drone i's setpoint: the load reference composed with its formation pose (Eq. 3.5).
fn drone_setpoint(world: &World, i: usize, r: &Reference) -> TrajectorySetpoint {
    let (off, yaw_off) = world.formation_offset(i);
    let (s, c) = r.yaw.sin_cos();
    let o = V3::new(c * off.x - s * off.y, s * off.x + c * off.y, off.z);
    let p = r.p + o;
    let v = r.v + V3::z().cross(&o) * r.yaw_rate;
    let a = r.a + V3::z().cross(&o) * r.yaw_acc - V3::new(o.x, o.y, 0.0) * r.yaw_rate.powi(2);
    TrajectorySetpoint {
        position: [p.x as f32, p.y as f32, p.z as f32],
        velocity: [v.x as f32, v.y as f32, v.z as f32],
        acceleration: [a.x as f32, a.y as f32, a.z as f32],
        yaw: (r.yaw + yaw_off) as f32,
        yawspeed: r.yaw_rate as f32,
        ..TrajectorySetpoint::default()
    }
}

/// The estimator configured from what the world's drones, cameras and load are.
fn estimator_config(world: &World) -> EstimatorConfig {
    let cfg = world.config();
    let cam = &cfg.sensors.camera;
    let ext = world.camera_extrinsics();
    let camera = Camera {
        intrinsics: Intrinsics {
            fx_px: cam.fx_px,
            fy_px: cam.fy_px,
            cx_px: cam.cx_px,
            cy_px: cam.cy_px,
            width_px: f64::from(cam.width_px),
            height_px: f64::from(cam.height_px),
        },
        mount: CameraMount {
            body_from_cam: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&ext.rot_body_from_cam)),
            pos_body_frd_m: ext.position_frd_m,
        },
    };
    let setup = |i: usize| {
        let (off, yaw) = world.formation_offset(i);
        DroneSetup {
            camera,
            formation_pos_load_frd_m: off,
            formation_load_from_drone: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        }
    };
    let mut attach = [Vector3::zeros(); MAX_DRONES];
    for (i, a) in attach.iter_mut().enumerate().take(DRONES) {
        *a = cfg.load.attachment_frd(i, DRONES);
    }
    EstimatorConfig::new(
        core::array::from_fn(|i| setup(i.min(DRONES - 1))),
        DRONES,
        MarkerMount::on_top(cfg.load.marker_side_m, cfg.load.size_m[2] / 2.0),
        LoadModel {
            mass_kg: cfg.load.mass_kg,
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::from(cfg.load.inertia_kg_m2)),
            attach_frd_m: attach,
            cable_length_m: [cfg.cable.length_m; MAX_DRONES],
        },
        MeasurementNoise {
            pixel_sigma_px: cam.pixel_noise_px,
            drone_pos_sigma_m: cfg.sensors.position_noise_m,
            drone_att_sigma_rad: cfg.sensors.attitude_noise_rad,
        },
        ProcessNoise {
            accel_m_s2_rt_hz: ACCEL_DENSITY_M_S2_RT_HZ,
            gyro_rad_s_rt_hz: GYRO_DENSITY_RAD_S_RT_HZ,
            cable_accel_m_s2_rt_hz: CABLE_ACCEL_DENSITY_M_S2_RT_HZ,
            cable_ang_accel_rad_s2_rt_hz: CABLE_ANG_ACCEL_DENSITY_RAD_S2_RT_HZ,
        },
    )
}

fn v3(a: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]))
}

fn quat(q: [f32; 4]) -> UnitQuaternion<f64> {
    let [w, x, y, z] = q.map(f64::from);
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
}

/// Per drone: the latest odometry and a smoothed acceleration from its velocity.
#[derive(Clone, Copy, Default)]
struct DroneTrack {
    last: Option<VehicleOdometry>,
    acc_ned_m_s2: Vector3<f64>,
    pos_ned_m: Vector3<f64>,
}

impl DroneTrack {
    /// Takes one odometry sample: low-passes the differentiated velocity (it is noisy) and
    /// carries the cable model's drone position by the velocity towards the measured one.
    fn observe(&mut self, odo: VehicleOdometry) {
        if let Some(prev) = self.last {
            let dt_s = odo.timestamp_us.saturating_sub(prev.timestamp_us) as f64 * 1e-6;
            if dt_s > 0.0 {
                let raw = (v3(odo.velocity_ned_m_s) - v3(prev.velocity_ned_m_s)) / dt_s;
                let k = dt_s / (dt_s + ACC_FILTER_S);
                self.acc_ned_m_s2 += (raw - self.acc_ned_m_s2) * k;
                self.pos_ned_m += v3(odo.velocity_ned_m_s) * dt_s;
                self.pos_ned_m += (v3(odo.position_ned_m) - self.pos_ned_m) * POS_BLEND;
            }
        } else {
            self.pos_ned_m = v3(odo.position_ned_m);
        }
        self.last = Some(odo);
    }

    /// The drone's pose at `t_us` (at or before its latest odometry), carried back from it by
    /// its velocity and body rate, as a camera's capture time needs.
    fn pose_at(&self, t_us: u64) -> Option<DronePose> {
        let o = self.last?;
        let dt_s = (t_us as f64 - o.timestamp_us as f64) * 1e-6;
        let turn = UnitQuaternion::from_scaled_axis(v3(o.angular_velocity_frd_rad_s) * dt_s);
        Some(DronePose {
            pos_ned_m: v3(o.position_ned_m) + v3(o.velocity_ned_m_s) * dt_s,
            q_ned_frd: quat(o.q_wxyz) * turn,
        })
    }

    fn motion(&self) -> Option<DroneMotion> {
        let o = self.last?;
        Some(DroneMotion {
            pos_ned_m: self.pos_ned_m,
            vel_ned_m_s: v3(o.velocity_ned_m_s),
            acc_ned_m_s2: self.acc_ned_m_s2,
        })
    }
}

/// Time constant of the low-pass on the differentiated odometry velocity.
const ACC_FILTER_S: f64 = 0.05;
/// Per odometry sample, how far the cable model's drone position moves towards the measured one
/// after being carried by the measured velocity (a complementary filter: 0.1 m position noise
/// on a 1 m cable would tilt the modelled cable by several degrees).
const POS_BLEND: f64 = 0.1;

/// What one flight measured.
#[derive(Debug, Default)]
struct Metrics {
    pos_rms_m: f64,
    att_rms_deg: f64,
    samples: usize,
    fallback_samples: usize,
    observations: usize,
    accepted: u32,
    gated: u32,
    /// Accepted observations whose better-reprojecting IPPE solution the prior overruled.
    flips_overruled: usize,
    /// Largest change of the estimated attitude between consecutive scored samples, beyond the
    /// truth's own change.
    max_att_jump_deg: f64,
    /// Mean NEES of the pose (position and attitude, 6 dof) over the scored samples.
    mean_pose_nees: f64,
}

/// Flies the circle and runs the estimator on the world's outputs, IMU- or cable-driven.
fn fly(use_imu: bool, c: &Conditions) -> Metrics {
    let mut world = world(use_imu, c);
    let mut est: Estimator = Estimator::new(estimator_config(&world));
    let z = world.load().pos_ned_m.z;
    let mut tracks = [DroneTrack::default(); DRONES];
    let mut m = Metrics::default();
    let (mut pos_sq, mut att_sq, mut nees_sum) = (0.0, 0.0, 0.0);
    let mut previous: Option<(UnitQuaternion<f64>, UnitQuaternion<f64>)> = None;
    let mut t = 0.0;
    while t < c.flight_s {
        t += 0.01;
        let r = reference(t, z);
        for i in 0..DRONES {
            let mut sp = drone_setpoint(&world, i, &r);
            // PX4's integrators hold the cable's pull in NED; a turning formation feeds it forward.
            sp.add_acceleration(&world.formation_pull_feedforward_m_s2(i, r.yaw));
            world.set_setpoint(i, sp);
        }
        // One step at a time, so every input reaches the estimator in time order.
        let target_us = (t * 1e6).round() as u64;
        while world.time_us() < target_us {
            world.step();
            let out = world.outputs_mut();
            let odometry: Vec<_> = out.odometry.drain().collect();
            let imu: Vec<_> = out.load_imu.drain().collect();
            let markers: Vec<_> = out.marker.drain().collect();
            let truth: Vec<_> = out.load_truth.drain().collect();
            for o in odometry {
                let i = usize::from(o.drone) - 1;
                tracks[i].observe(o);
                if let Some(pose) = tracks[i].pose_at(o.timestamp_us) {
                    est.observe_drone_pose(i, o.timestamp_us, pose);
                }
                if !use_imu && i == DRONES - 1 {
                    let mut drones = [DroneMotion::default(); MAX_DRONES];
                    for (d, tr) in drones.iter_mut().zip(&tracks) {
                        *d = tr.motion().unwrap_or_default();
                    }
                    let sample = CableSample {
                        timestamp_us: o.timestamp_us,
                        drones,
                        count: DRONES,
                    };
                    est.predict(&PredictInput::Cable(sample))
                        .expect("odometry arrives in time order");
                }
            }
            for s in imu {
                let sample = ImuSample {
                    timestamp_us: s.timestamp_us,
                    accel_frd_m_s2: v3(s.accel_frd_m_s2),
                    gyro_frd_rad_s: v3(s.gyro_frd_rad_s),
                };
                est.predict(&PredictInput::Imu(sample))
                    .expect("IMU samples arrive in time order");
            }
            for obs in markers {
                let i = usize::from(obs.drone) - 1;
                let Some(drone_pose) = tracks[i].pose_at(obs.capture_timestamp_us) else {
                    continue;
                };
                m.observations += 1;
                let obs = MarkerObservation {
                    timestamp_us: obs.capture_timestamp_us,
                    drone: i,
                    corners_px: obs.corners_px.map(|[u, v]| [f64::from(u), f64::from(v)]),
                    drone_pose,
                };
                // A refused observation (degenerate corners) must not stop the filter.
                if let Ok(UpdateOutcome::Accepted { solution: 1, .. }) = est.update_marker(&obs) {
                    m.flips_overruled += 1;
                }
            }
            for s in truth {
                let ts = s.timestamp_us as f64 * 1e-6;
                if ts < SCORE_FROM_S {
                    continue;
                }
                let e = est.estimate();
                if e.source != EstimateSource::Filter {
                    m.fallback_samples += 1;
                }
                // The estimate may be a step or two behind the truth sample: carry it forward.
                let dt_s = (s.timestamp_us as f64 - e.timestamp_us as f64) * 1e-6;
                let pos = e.pos_ned_m + e.vel_ned_m_s * dt_s;
                let q = e.q_ned_frd * UnitQuaternion::from_scaled_axis(e.ang_vel_frd_rad_s * dt_s);
                let (dp, q_truth) = (pos - v3(s.position_ned_m), quat(s.q_wxyz));
                pos_sq += dp.norm_squared();
                att_sq += q.angle_to(&q_truth).to_degrees().powi(2);
                if let Some((q_prev, truth_prev)) = previous {
                    let jump = q.angle_to(&q_prev).to_degrees() - q_truth.angle_to(&truth_prev).to_degrees();
                    m.max_att_jump_deg = m.max_att_jump_deg.max(jump);
                }
                previous = Some((q, q_truth));
                // The attitude error as a rotation vector in the load frame, as the filter's.
                let datt = (q.inverse() * q_truth).scaled_axis();
                let e = Vector6::new(dp.x, dp.y, dp.z, datt.x, datt.y, datt.z);
                if let Some(chol) = e_covariance(&est).cholesky() {
                    nees_sum += e.dot(&chol.solve(&e));
                }
                m.samples += 1;
            }
        }
    }
    let n = m.samples.max(1) as f64;
    m.pos_rms_m = (pos_sq / n).sqrt();
    m.att_rms_deg = (att_sq / n).sqrt();
    m.mean_pose_nees = nees_sum / n;
    m.accepted = est.stats().accepted;
    m.gated = est.stats().gated;
    m
}

/// The filter's pose covariance (position, then attitude).
fn e_covariance(est: &Estimator) -> Matrix6<f64> {
    est.estimate().pose_covariance
}

#[test]
fn imu_fusion_on_world_data_meets_the_thesis_accuracy() {
    let m = fly(true, &Conditions::thesis());
    eprintln!("imu: {m:?}");
    assert!(m.samples > 1000, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
    assert!(m.pos_rms_m <= 0.03, "{m:?}");
    assert!(m.att_rms_deg <= 2.0, "{m:?}");
}

#[test]
fn cable_model_fusion_on_world_data_meets_the_thesis_accuracy() {
    let m = fly(false, &Conditions::thesis());
    eprintln!("cable: {m:?}");
    assert!(m.samples > 1000, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
    assert!(m.pos_rms_m <= 0.05, "{m:?}");
}

/// Issue 6's real-world conditions: the errors stay within 1.5 times the figures above, the
/// ambiguity is real (the prior overrules IPPE's first solution) and never makes the estimate jump
/// by 20 degrees, and the filter never falls back.
fn real_world_conditions_hold(use_imu: bool, pos_rms_m: f64, att_rms_deg: f64) {
    let m = fly(use_imu, &Conditions::real_world());
    eprintln!("real world, imu {use_imu}: {m:?}");
    assert!(m.samples > 5000, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
    assert!(
        m.flips_overruled * 50 > m.observations,
        "the ambiguity is exercised: {m:?}"
    );
    assert!(m.max_att_jump_deg < 20.0, "{m:?}");
    assert!(m.pos_rms_m <= 1.5 * pos_rms_m, "{m:?}");
    assert!(m.att_rms_deg <= 1.5 * att_rms_deg, "{m:?}");
}

#[test]
fn imu_fusion_on_world_data_holds_under_a_blind_camera_flips_and_latency() {
    real_world_conditions_hold(true, 0.03, 2.0);
}

#[test]
fn cable_model_fusion_on_world_data_holds_under_a_blind_camera_flips_and_latency() {
    real_world_conditions_hold(false, 0.05, f64::INFINITY);
}

/// Chi-square quantile by the Wilson-Hilferty approximation (z: the normal quantile).
fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}

/// Covariance consistency: the pose NEES (6 dof) averaged over flights of different seeds lies in
/// the 95 % band of its chi-square distribution, each flight's time average counted as one draw.
#[test]
fn average_pose_nees_on_world_data_lies_in_the_95_percent_band() {
    let runs = 6;
    let cases = [
        ("thesis, imu", true, Conditions::thesis()),
        ("real world, imu", true, Conditions::real_world()),
        ("real world, cable model", false, Conditions::real_world()),
    ];
    for (name, use_imu, conditions) in cases {
        let nees: Vec<f64> = (0..runs)
            .map(|k| {
                let c = Conditions {
                    seed: 100 + k,
                    ..conditions
                };
                fly(use_imu, &c).mean_pose_nees
            })
            .collect();
        let mean = nees.iter().sum::<f64>() / runs as f64;
        let dof = 6.0 * runs as f64;
        let (lo, hi) = (
            chi2_quantile(dof, -1.96) / runs as f64,
            chi2_quantile(dof, 1.96) / runs as f64,
        );
        eprintln!("{name}: NEES per flight {nees:.2?}, mean {mean:.2} in [{lo:.2}, {hi:.2}]");
        assert!(lo < mean && mean < hi, "{name}: mean NEES {mean} outside [{lo}, {hi}]");
    }
}
