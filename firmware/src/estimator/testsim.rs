//! A small, self-contained generator of estimator test data (test code only; the physics world
//! in host-sim will replace it): the thesis estimator scenario, a load on a 2 m circle at
//! 1.5 m/s yawing to face the centre with a slight swing, three drones on 1 m cables whose
//! positions follow from the cable tensions the motion needs, cameras tilted 30 deg with pixel
//! noise, dropouts and latency, a load IMU, and the drones' kinematics.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use super::cable::{DroneMotion, GRAVITY_M_S2, LoadModel, MAX_DRONES};
use super::filter::{DroneSetup, Estimator, EstimatorConfig, MarkerObservation};
use super::predict::{CableSample, ImuSample, PredictInput, ProcessNoise};
use super::state::{ATT, LoadState, POS, VEL};
use crate::vision::{
    Camera, CameraMount, DronePose, Intrinsics, MarkerMount, MeasurementNoise, ippe_square, marker_corners,
};

pub const DRONES: usize = 3;
const CIRCLE_RADIUS_M: f64 = 2.0;
const SPEED_M_S: f64 = 1.5;
const CABLE_M: f64 = 1.0;
const FORMATION_RADIUS_M: f64 = 0.6;
const ATTACH_RADIUS_M: f64 = 0.1;
const TOP_M: f64 = 0.1;
const ALTITUDE_M: f64 = 3.0;
const MASS_KG: f64 = 1.62;

/// What the simulated sensors do.
#[derive(Clone, Copy, Debug)]
pub struct Scenario {
    pub seed: u64,
    pub duration_s: f64,
    pub use_imu: bool,
    pub pixel_sigma_px: f64,
    pub marker_side_m: f64,
    pub drone_pos_sigma_m: f64,
    pub latency_s: f64,
    pub latency_jitter_s: f64,
    pub dropout_probability: f64,
    /// (drone, start_s, duration_s)
    pub blackout: Option<(usize, f64, f64)>,
}

impl Scenario {
    /// The thesis scenario: 0.1 m position measurement noise, no latency or dropouts.
    pub fn thesis(seed: u64, use_imu: bool) -> Self {
        Self {
            seed,
            duration_s: 30.0,
            use_imu,
            pixel_sigma_px: 0.5,
            marker_side_m: 0.2,
            drone_pos_sigma_m: 0.1,
            latency_s: 0.0,
            latency_jitter_s: 0.0,
            dropout_probability: 0.0,
            blackout: None,
        }
    }

    /// Real-world conditions: a small marker with more pixel noise (flipping IPPE solutions),
    /// 100 ms latency with jitter, random dropouts, one camera blind for 50 s.
    pub fn real_world(seed: u64, use_imu: bool) -> Self {
        Self {
            duration_s: 60.0,
            pixel_sigma_px: 1.5,
            marker_side_m: 0.1,
            latency_s: 0.1,
            latency_jitter_s: 0.03,
            dropout_probability: 0.1,
            blackout: Some((0, 5.0, 50.0)),
            ..Self::thesis(seed, use_imu)
        }
    }
}

/// The truth at time t: load state and its accelerations.
#[derive(Clone, Copy, Debug)]
pub struct Truth {
    pub state: LoadState,
    pub acc_ned_m_s2: Vector3<f64>,
    pub ang_acc_frd_rad_s2: Vector3<f64>,
}

fn attitude(t: f64) -> UnitQuaternion<f64> {
    let yaw = SPEED_M_S / CIRCLE_RADIUS_M * t;
    let roll = 4f64.to_radians() * (2.0 * core::f64::consts::PI * 0.4 * t).sin();
    let pitch = 3f64.to_radians() * (2.0 * core::f64::consts::PI * 0.3 * t + 1.0).sin();
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

fn body_rate(t: f64) -> Vector3<f64> {
    const H: f64 = 1e-5;
    (attitude(t - H).inverse() * attitude(t + H)).scaled_axis() / (2.0 * H)
}

pub fn truth(t: f64) -> Truth {
    let w = SPEED_M_S / CIRCLE_RADIUS_M;
    let th = w * t;
    let r = CIRCLE_RADIUS_M;
    const H: f64 = 1e-4;
    Truth {
        state: LoadState {
            pos_ned_m: Vector3::new(r * (th.cos() - 1.0), r * th.sin(), -ALTITUDE_M),
            vel_ned_m_s: Vector3::new(-r * w * th.sin(), r * w * th.cos(), 0.0),
            q_ned_frd: attitude(t),
            ang_vel_frd_rad_s: body_rate(t),
        },
        acc_ned_m_s2: Vector3::new(-r * w * w * th.cos(), -r * w * w * th.sin(), 0.0),
        ang_acc_frd_rad_s2: (body_rate(t + H) - body_rate(t - H)) / (2.0 * H),
    }
}

fn azimuth(i: usize) -> f64 {
    i as f64 * 2.0 * core::f64::consts::PI / DRONES as f64
}

pub fn load_model() -> LoadModel {
    let mut attach = [Vector3::zeros(); MAX_DRONES];
    for (i, a) in attach.iter_mut().enumerate().take(DRONES) {
        *a = Vector3::new(
            ATTACH_RADIUS_M * azimuth(i).cos(),
            ATTACH_RADIUS_M * azimuth(i).sin(),
            -TOP_M,
        );
    }
    LoadModel {
        mass_kg: MASS_KG,
        inertia_kg_m2: Matrix3::from_diagonal(&Vector3::new(0.01175, 0.01594, 0.0210)),
        attach_frd_m: attach,
        cable_length_m: [CABLE_M; MAX_DRONES],
    }
}

/// Drone positions: each at its attachment plus a cable length along the tension the load's
/// motion needs (the tensions nearest the static formation's that produce that motion).
pub fn drone_positions(t: f64) -> [Vector3<f64>; DRONES] {
    let tr = truth(t);
    let model = load_model();
    let r_wl = tr.state.q_ned_frd.to_rotation_matrix();
    let yaw = UnitQuaternion::from_euler_angles(0.0, 0.0, SPEED_M_S / CIRCLE_RADIUS_M * t);
    let drop = (CABLE_M * CABLE_M - (FORMATION_RADIUS_M - ATTACH_RADIUS_M).powi(2)).sqrt();
    let mut t0 = SVector::<f64, 9>::zeros();
    let mut a = SMatrix::<f64, 6, 9>::zeros();
    for i in 0..DRONES {
        let horiz = FORMATION_RADIUS_M - ATTACH_RADIUS_M;
        let u = (yaw * Vector3::new(horiz * azimuth(i).cos(), horiz * azimuth(i).sin(), -drop)).normalize();
        let tension = MASS_KG * GRAVITY_M_S2 * CABLE_M / (DRONES as f64 * drop);
        t0.fixed_rows_mut::<3>(3 * i).copy_from(&(u * tension));
        a.fixed_view_mut::<3, 3>(0, 3 * i).copy_from(&Matrix3::identity());
        a.fixed_view_mut::<3, 3>(3, 3 * i)
            .copy_from(&(r_wl * model.attach_frd_m[i]).cross_matrix());
    }
    let w = tr.state.ang_vel_frd_rad_s;
    let j = model.inertia_kg_m2;
    let mut need = SVector::<f64, 6>::zeros();
    need.fixed_rows_mut::<3>(0)
        .copy_from(&(MASS_KG * (tr.acc_ned_m_s2 - Vector3::new(0.0, 0.0, GRAVITY_M_S2))));
    need.fixed_rows_mut::<3>(3)
        .copy_from(&(r_wl * (j * tr.ang_acc_frd_rad_s2 + w.cross(&(j * w)))));
    let aat_inv = (a * a.transpose()).try_inverse().expect("three non-parallel cables");
    let tensions = t0 + a.transpose() * aat_inv * (need - a * t0);
    core::array::from_fn(|i| {
        let attach = tr.state.pos_ned_m + r_wl * model.attach_frd_m[i];
        attach + tensions.fixed_rows::<3>(3 * i).normalize() * CABLE_M
    })
}

pub fn drone_motion(t: f64) -> [DroneMotion; DRONES] {
    const H: f64 = 1e-3;
    let (before, now, after) = (drone_positions(t - H), drone_positions(t), drone_positions(t + H));
    core::array::from_fn(|i| DroneMotion {
        pos_ned_m: now[i],
        vel_ned_m_s: (after[i] - before[i]) / (2.0 * H),
        acc_ned_m_s2: (after[i] - 2.0 * now[i] + before[i]) / (H * H),
    })
}

fn drone_yaw_in_load(i: usize) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.0, 0.0, azimuth(i) + core::f64::consts::PI)
}

pub fn drone_pose(t: f64, i: usize) -> DronePose {
    let yaw = SPEED_M_S / CIRCLE_RADIUS_M * t;
    DronePose {
        pos_ned_m: drone_positions(t)[i],
        q_ned_frd: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * drone_yaw_in_load(i),
    }
}

pub fn camera() -> Camera {
    Camera {
        intrinsics: Intrinsics {
            fx_px: 600.0,
            fy_px: 600.0,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640.0,
            height_px: 480.0,
        },
        mount: CameraMount::tilted_forward(30f64.to_radians(), Vector3::new(0.05, 0.0, 0.05)),
    }
}

pub fn config(scenario: &Scenario) -> EstimatorConfig {
    let drop = (CABLE_M * CABLE_M - (FORMATION_RADIUS_M - ATTACH_RADIUS_M).powi(2)).sqrt();
    let setup = |i: usize| DroneSetup {
        camera: camera(),
        formation_pos_load_frd_m: Vector3::new(
            FORMATION_RADIUS_M * azimuth(i).cos(),
            FORMATION_RADIUS_M * azimuth(i).sin(),
            -TOP_M - drop,
        ),
        formation_load_from_drone: drone_yaw_in_load(i),
    };
    EstimatorConfig::new(
        core::array::from_fn(|i| setup(i.min(DRONES - 1))),
        DRONES,
        MarkerMount::on_top(scenario.marker_side_m, TOP_M),
        load_model(),
        MeasurementNoise {
            pixel_sigma_px: scenario.pixel_sigma_px,
            drone_pos_sigma_m: scenario.drone_pos_sigma_m,
            drone_att_sigma_rad: DRONE_ATT_SIGMA_RAD,
        },
        ProcessNoise {
            accel_m_s2_rt_hz: ACCEL_NOISE,
            gyro_rad_s_rt_hz: GYRO_NOISE,
            cable_accel_m_s2_rt_hz: 0.06,
            cable_ang_accel_rad_s2_rt_hz: 0.4,
        },
    )
}

const IMU_RATE_HZ: f64 = 200.0;
const CABLE_RATE_HZ: f64 = 100.0;
const CAMERA_RATE_HZ: f64 = 30.0;
const ACCEL_NOISE: f64 = 0.01;
const GYRO_NOISE: f64 = 0.001;
const DRONE_ATT_SIGMA_RAD: f64 = 0.005;
const DRONE_KIN_POS_SIGMA_M: f64 = 0.01;
const DRONE_KIN_VEL_SIGMA_M_S: f64 = 0.02;
const DRONE_KIN_ACC_SIGMA_M_S2: f64 = 0.1;

/// The corners drone `i`'s camera sees at time t, if the marker is in view.
pub fn project_marker(t: f64, i: usize, side_m: f64) -> Option<[[f64; 2]; 4]> {
    let tr = truth(t).state;
    let pose = drone_pose(t, i);
    let cam = camera();
    let mount = MarkerMount::on_top(side_m, TOP_M);
    let r_wc = pose.q_ned_frd * cam.mount.body_from_cam;
    let p_wc = pose.pos_ned_m + pose.q_ned_frd * cam.mount.pos_body_frd_m;
    let mut out = [[0.0; 2]; 4];
    for (o, c) in out.iter_mut().zip(marker_corners(side_m)) {
        let p_w = tr.pos_ned_m + tr.q_ned_frd * (mount.pos_load_frd_m + mount.load_from_marker * c);
        let px = cam.intrinsics.project(&(r_wc.inverse() * (p_w - p_wc)))?;
        if !cam.intrinsics.in_image(px) {
            return None;
        }
        *o = px;
    }
    Some(out)
}

enum Event {
    Predict(PredictInput),
    Marker(MarkerObservation),
}

/// What one run measured.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunMetrics {
    pub pos_rms_m: f64,
    pub att_rms_deg: f64,
    pub max_att_err_deg: f64,
    /// Largest change of the estimated attitude between outputs beyond the truth's own change.
    pub max_att_jump_deg: f64,
    /// Mean NEES over (position, velocity, attitude), 9 dof.
    pub mean_nees: f64,
    pub nees_samples: usize,
    /// Mean NEES of the position, velocity and attitude blocks alone (3 dof each).
    pub mean_nees_blocks: [f64; 3],
    /// Observations where IPPE's lower-error solution was the wrong one (> 10 deg off).
    pub ippe_flips: usize,
    pub observations: usize,
    pub gated: u32,
    pub accepted: u32,
    pub too_late: u32,
    pub fallback_samples: usize,
}

/// Runs one scenario through a fresh estimator; errors are scored at every IMU-rate output
/// after a 2 s settling time.
pub fn run(scenario: &Scenario) -> RunMetrics {
    let mut rng = StdRng::seed_from_u64(scenario.seed);
    let gauss = |rng: &mut StdRng, sigma: f64| {
        Normal::new(0.0, sigma)
            .expect("sigma is finite and non-negative")
            .sample(rng)
    };
    let vec_noise = |rng: &mut StdRng, sigma: f64| Vector3::from_fn(|_, _| gauss(rng, sigma));
    let mut events: Vec<(u64, u32, Event)> = Vec::new();
    let us = |t: f64| (t * 1e6).round() as u64;
    let mut metrics = RunMetrics::default();

    let steps = (scenario.duration_s * IMU_RATE_HZ) as usize;
    for k in 1..=steps {
        let t = k as f64 / IMU_RATE_HZ;
        if scenario.use_imu {
            // Like PX4's integrated samples: the means over the interval ending at t.
            let dt = 1.0 / IMU_RATE_HZ;
            let (start, end) = (truth(t - dt).state, truth(t).state);
            let r_mid = attitude(t - 0.5 * dt);
            let mean_acc = (end.vel_ned_m_s - start.vel_ned_m_s) / dt;
            let f = r_mid.inverse() * (mean_acc - Vector3::new(0.0, 0.0, GRAVITY_M_S2));
            let mean_rate = (start.q_ned_frd.inverse() * end.q_ned_frd).scaled_axis() / dt;
            let imu = ImuSample {
                timestamp_us: us(t),
                accel_frd_m_s2: f + vec_noise(&mut rng, ACCEL_NOISE * IMU_RATE_HZ.sqrt()),
                gyro_frd_rad_s: mean_rate + vec_noise(&mut rng, GYRO_NOISE * IMU_RATE_HZ.sqrt()),
            };
            events.push((us(t), 0, Event::Predict(PredictInput::Imu(imu))));
        } else if k % (IMU_RATE_HZ / CABLE_RATE_HZ) as usize == 0 {
            let motion = drone_motion(t);
            let mut drones = [DroneMotion::default(); MAX_DRONES];
            for (d, m) in drones.iter_mut().zip(motion) {
                *d = DroneMotion {
                    pos_ned_m: m.pos_ned_m + vec_noise(&mut rng, DRONE_KIN_POS_SIGMA_M),
                    vel_ned_m_s: m.vel_ned_m_s + vec_noise(&mut rng, DRONE_KIN_VEL_SIGMA_M_S),
                    acc_ned_m_s2: m.acc_ned_m_s2 + vec_noise(&mut rng, DRONE_KIN_ACC_SIGMA_M_S2),
                };
            }
            let sample = CableSample {
                timestamp_us: us(t),
                drones,
                count: DRONES,
            };
            events.push((us(t), 0, Event::Predict(PredictInput::Cable(sample))));
        }
    }
    let frames = (scenario.duration_s * CAMERA_RATE_HZ) as usize;
    for f in 0..frames {
        for i in 0..DRONES {
            // Cameras are not synchronized: each runs at its own phase.
            let t = (f as f64 + i as f64 / DRONES as f64) / CAMERA_RATE_HZ + 0.001;
            if let Some((d, start, len)) = scenario.blackout
                && d == i
                && t >= start
                && t < start + len
            {
                continue;
            }
            if rng.random::<f64>() < scenario.dropout_probability {
                continue;
            }
            let Some(clean) = project_marker(t, i, scenario.marker_side_m) else {
                continue;
            };
            let corners = clean.map(|[u, v]| {
                [
                    u + gauss(&mut rng, scenario.pixel_sigma_px),
                    v + gauss(&mut rng, scenario.pixel_sigma_px),
                ]
            });
            let truth_pose = drone_pose(t, i);
            let noisy_att = UnitQuaternion::from_scaled_axis(vec_noise(&mut rng, DRONE_ATT_SIGMA_RAD));
            let obs = MarkerObservation {
                timestamp_us: us(t),
                drone: i,
                corners_px: corners,
                drone_pose: DronePose {
                    pos_ned_m: truth_pose.pos_ned_m + vec_noise(&mut rng, scenario.drone_pos_sigma_m),
                    q_ned_frd: noisy_att * truth_pose.q_ned_frd,
                },
            };
            metrics.observations += 1;
            if let Ok(sol) = ippe_square(&corners, scenario.marker_side_m, &camera().intrinsics) {
                let expected = crate::vision::expected_cam_from_marker(
                    &truth_pose,
                    &camera(),
                    &MarkerMount::on_top(scenario.marker_side_m, TOP_M),
                    &truth(t).state.q_ned_frd,
                );
                if sol[0].cam_from_marker.angle_to(&expected) > 10f64.to_radians() {
                    metrics.ippe_flips += 1;
                }
            }
            let delay = scenario.latency_s + scenario.latency_jitter_s * rng.random::<f64>();
            events.push((us(t + delay), 1, Event::Marker(obs)));
        }
    }
    // Arrival order; at equal times the prediction comes first.
    events.sort_by_key(|(t, order, _)| (*t, *order));

    let mut est: Estimator = Estimator::new(config(scenario));
    let (mut pos_sq, mut att_sq, mut n, mut nees_sum) = (0.0, 0.0, 0usize, 0.0);
    let mut previous: Option<(UnitQuaternion<f64>, UnitQuaternion<f64>)> = None;
    for (_, _, event) in &events {
        match event {
            Event::Marker(obs) => {
                // Bad observations are refused with an error and must not stop the filter.
                let _ = est.update_marker(obs);
            }
            Event::Predict(input) => {
                est.predict(input).expect("inputs are generated in time order");
                let t = input.timestamp_us() as f64 * 1e-6;
                if t < 2.0 {
                    continue;
                }
                let out = est.estimate();
                let tr = truth(t).state;
                if out.source != super::filter::EstimateSource::Filter {
                    metrics.fallback_samples += 1;
                }
                let pos_err = (out.pos_ned_m - tr.pos_ned_m).norm();
                let att_err = out.q_ned_frd.angle_to(&tr.q_ned_frd).to_degrees();
                pos_sq += pos_err * pos_err;
                att_sq += att_err * att_err;
                metrics.max_att_err_deg = metrics.max_att_err_deg.max(att_err);
                n += 1;
                if let Some((q_est, q_true)) = previous {
                    let jump = q_est.angle_to(&out.q_ned_frd) - q_true.angle_to(&tr.q_ned_frd);
                    metrics.max_att_jump_deg = metrics.max_att_jump_deg.max(jump.to_degrees());
                }
                previous = Some((out.q_ned_frd, tr.q_ned_frd));
                if est.is_valid() {
                    let (x, p) = est.state();
                    let e = x.error_to(&tr);
                    let idx = [POS, POS + 1, POS + 2, VEL, VEL + 1, VEL + 2, ATT, ATT + 1, ATT + 2];
                    let sub_e = SVector::<f64, 9>::from_fn(|a, _| e[idx[a]]);
                    let sub_p = SMatrix::<f64, 9, 9>::from_fn(|a, b| p[(idx[a], idx[b])]);
                    if let Some(chol) = sub_p.cholesky() {
                        nees_sum += sub_e.dot(&chol.solve(&sub_e));
                        metrics.nees_samples += 1;
                        for (b, block) in metrics.mean_nees_blocks.iter_mut().enumerate() {
                            let be = sub_e.fixed_rows::<3>(3 * b).into_owned();
                            let bp = sub_p.fixed_view::<3, 3>(3 * b, 3 * b).into_owned();
                            if let Some(c) = bp.cholesky() {
                                *block += be.dot(&c.solve(&be));
                            }
                        }
                    }
                }
            }
        }
    }
    let stats = est.stats();
    metrics.pos_rms_m = (pos_sq / n.max(1) as f64).sqrt();
    metrics.att_rms_deg = (att_sq / n.max(1) as f64).sqrt();
    metrics.mean_nees = nees_sum / metrics.nees_samples.max(1) as f64;
    for block in metrics.mean_nees_blocks.iter_mut() {
        *block /= metrics.nees_samples.max(1) as f64;
    }
    metrics.gated = stats.gated;
    metrics.accepted = stats.accepted;
    metrics.too_late = stats.too_late;
    metrics
}
