//! Prediction: the load IMU when there is one, else the cable model.

use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

use super::cable::{CableDynamics, DroneMotion, GRAVITY_M_S2, LoadModel, MAX_DRONES, cable_dynamics};
use super::state::{ATT, Cov, LoadState, N, POS, RATE, VEL, symmetrize};

/// One sample of the load's IMU (FRD body frame): means over the interval ending at
/// `timestamp_us`, as PX4's integrated SensorCombined gives them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub timestamp_us: u64,
    /// Specific force (what an accelerometer reads), m/s^2.
    pub accel_frd_m_s2: Vector3<f64>,
    pub gyro_frd_rad_s: Vector3<f64>,
}

/// The drones' motion at one instant, for the cable model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CableSample {
    pub timestamp_us: u64,
    pub drones: [DroneMotion; MAX_DRONES],
    /// How many of `drones` are filled in.
    pub count: usize,
}

/// What drives one prediction step.
// Stored by value in the history ring (no heap to box into); the size gap is the point.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PredictInput {
    Imu(ImuSample),
    Cable(CableSample),
}

impl PredictInput {
    pub fn timestamp_us(&self) -> u64 {
        match self {
            Self::Imu(s) => s.timestamp_us,
            Self::Cable(s) => s.timestamp_us,
        }
    }
}

/// Process noise densities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessNoise {
    /// Accelerometer white noise, m/s^2/sqrt(Hz).
    pub accel_m_s2_rt_hz: f64,
    /// Gyro white noise, rad/s/sqrt(Hz).
    pub gyro_rad_s_rt_hz: f64,
    /// Error of the cable model's acceleration, m/s^2/sqrt(Hz).
    pub cable_accel_m_s2_rt_hz: f64,
    /// Error of the cable model's angular acceleration, rad/s^2/sqrt(Hz).
    pub cable_ang_accel_rad_s2_rt_hz: f64,
}

/// The longest step integrated in one go; longer gaps are split.
pub const MAX_STEP_S: f64 = 0.01;

/// How long the cable model's Jacobian is used for before it is taken again, within one input
/// and across inputs ([`CableJacobian`]): two of the longest steps, a few inputs at the daemon's
/// rates.
pub const JACOBIAN_REUSE_S: f64 = 0.02;
const JACOBIAN_REUSE_US: u64 = (JACOBIAN_REUSE_S * 1e6) as u64;

/// The cable model's last Jacobian and the step time it was taken at. It is kept across inputs
/// too: a late measurement's replay re-runs steps within [`JACOBIAN_REUSE_S`] of where their
/// Jacobian was taken the first time, before or after (the replay steps back in time).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CableJacobian(Option<(u64, SMatrix<f64, 6, N>)>);

impl CableJacobian {
    /// After a jump of the state (a re-initialisation) the old one no longer applies.
    pub fn clear(&mut self) {
        self.0 = None;
    }
}

/// Propagates with one IMU sample held over `dt_s`.
pub fn predict_imu(x: &mut LoadState, p: &mut Cov, imu: &ImuSample, dt_s: f64, noise: &ProcessNoise) {
    let w = imu.gyro_frd_rad_s;
    // The sample is the mean over the interval: rotate it with the mid-interval attitude.
    let r = (x.q_ned_frd * UnitQuaternion::from_scaled_axis(w * (0.5 * dt_s))).to_rotation_matrix();
    let acc = r * imu.accel_frd_m_s2 + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    let dt2 = 0.5 * dt_s * dt_s;

    let mut f = Cov::identity();
    let df = -(r.matrix() * imu.accel_frd_m_s2.cross_matrix());
    f.fixed_view_mut::<3, 3>(POS, VEL)
        .copy_from(&(Matrix3::identity() * dt_s));
    f.fixed_view_mut::<3, 3>(POS, ATT).copy_from(&(df * dt2));
    f.fixed_view_mut::<3, 3>(VEL, ATT).copy_from(&(df * dt_s));
    f.fixed_view_mut::<3, 3>(ATT, ATT).copy_from(
        UnitQuaternion::from_scaled_axis(-w * dt_s)
            .to_rotation_matrix()
            .matrix(),
    );
    // The rate state is the gyro reading itself, so its old error does not carry over.
    f.fixed_view_mut::<3, 3>(RATE, RATE).fill(0.0);

    x.pos_ned_m += x.vel_ned_m_s * dt_s + acc * dt2;
    x.vel_ned_m_s += acc * dt_s;
    x.q_ned_frd *= UnitQuaternion::from_scaled_axis(w * dt_s);
    x.ang_vel_frd_rad_s = w;

    let qa = noise.accel_m_s2_rt_hz * noise.accel_m_s2_rt_hz * dt_s;
    let qg = noise.gyro_rad_s_rt_hz * noise.gyro_rad_s_rt_hz;
    let mut q = Cov::zeros();
    for k in 0..3 {
        q[(POS + k, POS + k)] = qa * dt_s * dt_s / 3.0;
        q[(POS + k, VEL + k)] = qa * dt_s / 2.0;
        q[(VEL + k, POS + k)] = qa * dt_s / 2.0;
        q[(VEL + k, VEL + k)] = qa;
        q[(ATT + k, ATT + k)] = qg * dt_s;
        // One gyro sample's variance: the density over the sample's bandwidth.
        q[(RATE + k, RATE + k)] = qg / dt_s.max(1e-4);
    }
    propagate_covariance(p, &f, &q);
}

/// Equal steps of an input's propagation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steps {
    pub from_us: u64,
    pub dt_s: f64,
    pub count: u32,
}

/// Propagates with the cable model driven by the drones' motion over `steps`.
///
/// The model's Jacobian is used for up to [`JACOBIAN_REUSE_S`] of steps ([`CableJacobian`]): it
/// costs an evaluation of the model per error-state component, and steps are a few milliseconds
/// apart. Returns `false` when the cable geometry was degenerate at some step (that step only
/// adds process noise).
pub fn predict_cable(
    x: &mut LoadState,
    p: &mut Cov,
    sample: &CableSample,
    steps: Steps,
    model: &LoadModel,
    noise: &ProcessNoise,
    jacobian: &mut CableJacobian,
) -> bool {
    let drones = &sample.drones[..sample.count.min(MAX_DRONES)];
    let dt_s = steps.dt_s;
    let mut all_valid = true;
    for step in 0..steps.count {
        let step_us = steps.from_us + libm::round(f64::from(step) * dt_s * 1e6) as u64;
        let Some(CableDynamics {
            acc_ned_m_s2: acc,
            ang_acc_frd_rad_s2: alpha,
            ..
        }) = cable_dynamics(x, drones, model)
        else {
            let zero = Vector3::zeros();
            step_cable(x, p, &zero, &zero, &SMatrix::zeros(), dt_s, noise);
            all_valid = false;
            continue;
        };
        let j = match jacobian.0 {
            Some((taken_us, j)) if step_us.abs_diff(taken_us) < JACOBIAN_REUSE_US => j,
            _ => {
                jacobian
                    .0
                    .insert((step_us, cable_jacobian(x, drones, model, &acc, &alpha)))
                    .1
            }
        };
        step_cable(x, p, &acc, &alpha, &j, dt_s, noise);
    }
    all_valid
}

/// Jacobian of the model's (acc, alpha) with respect to the error state, by forward
/// differences: the cables pull a displaced load back, and the filter must know it to stay
/// consistent.
fn cable_jacobian(
    x: &LoadState,
    drones: &[DroneMotion],
    model: &LoadModel,
    acc: &Vector3<f64>,
    alpha: &Vector3<f64>,
) -> SMatrix<f64, 6, N> {
    const EPS: f64 = 1e-6;
    let mut jac = SMatrix::<f64, 6, N>::zeros();
    for k in 0..N {
        let mut dx = super::state::ErrorVec::zeros();
        dx[k] = EPS;
        let mut perturbed = *x;
        perturbed.inject(&dx);
        if let Some(d) = cable_dynamics(&perturbed, drones, model) {
            let col_acc = (d.acc_ned_m_s2 - acc) / EPS;
            let col_alpha = (d.ang_acc_frd_rad_s2 - alpha) / EPS;
            jac.fixed_view_mut::<3, 1>(0, k).copy_from(&col_acc);
            jac.fixed_view_mut::<3, 1>(3, k).copy_from(&col_alpha);
        }
    }
    jac
}

/// One step of `dt_s` with the model's accelerations and their Jacobian.
fn step_cable(
    x: &mut LoadState,
    p: &mut Cov,
    acc: &Vector3<f64>,
    alpha: &Vector3<f64>,
    jac: &SMatrix<f64, 6, N>,
    dt_s: f64,
    noise: &ProcessNoise,
) {
    let w = x.ang_vel_frd_rad_s;
    let dt2 = 0.5 * dt_s * dt_s;
    let mut f = Cov::identity();
    f.fixed_view_mut::<3, 3>(POS, VEL)
        .copy_from(&(Matrix3::identity() * dt_s));
    f.fixed_view_mut::<3, 3>(ATT, ATT).copy_from(
        UnitQuaternion::from_scaled_axis(-w * dt_s)
            .to_rotation_matrix()
            .matrix(),
    );
    f.fixed_view_mut::<3, 3>(ATT, RATE)
        .copy_from(&(Matrix3::identity() * dt_s));
    let ja = jac.fixed_rows::<3>(0);
    let jw = jac.fixed_rows::<3>(3);
    let mut rows_p = f.fixed_rows_mut::<3>(POS);
    rows_p += ja * dt2;
    let mut rows_v = f.fixed_rows_mut::<3>(VEL);
    rows_v += ja * dt_s;
    let mut rows_w = f.fixed_rows_mut::<3>(RATE);
    rows_w += jw * dt_s;

    x.pos_ned_m += x.vel_ned_m_s * dt_s + acc * dt2;
    x.vel_ned_m_s += acc * dt_s;
    x.q_ned_frd *= UnitQuaternion::from_scaled_axis(w * dt_s + alpha * dt2);
    x.ang_vel_frd_rad_s += alpha * dt_s;

    let qa = noise.cable_accel_m_s2_rt_hz * noise.cable_accel_m_s2_rt_hz;
    let qw = noise.cable_ang_accel_rad_s2_rt_hz * noise.cable_ang_accel_rad_s2_rt_hz;
    let mut q = Cov::zeros();
    for k in 0..3 {
        q[(POS + k, POS + k)] = qa * dt_s * dt_s * dt_s / 3.0;
        q[(POS + k, VEL + k)] = qa * dt_s * dt_s / 2.0;
        q[(VEL + k, POS + k)] = qa * dt_s * dt_s / 2.0;
        q[(VEL + k, VEL + k)] = qa * dt_s;
        q[(ATT + k, ATT + k)] = qw * dt_s * dt_s * dt_s / 3.0;
        q[(ATT + k, RATE + k)] = qw * dt_s * dt_s / 2.0;
        q[(RATE + k, ATT + k)] = qw * dt_s * dt_s / 2.0;
        q[(RATE + k, RATE + k)] = qw * dt_s;
    }
    propagate_covariance(p, &f, &q);
}

fn propagate_covariance(p: &mut Cov, f: &Cov, q: &Cov) {
    *p = f * *p * f.transpose() + q;
    symmetrize(p);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::testsim::{DRONES, Scenario, config, drone_motion, truth};

    /// The thesis circle at `t_s`: the load's true state and its drones.
    fn circling(t_s: f64) -> (LoadState, CableSample) {
        let mut drones = [DroneMotion::default(); MAX_DRONES];
        drones[..DRONES].copy_from_slice(&drone_motion(t_s));
        let sample = CableSample {
            timestamp_us: (t_s * 1e6) as u64,
            drones,
            count: DRONES,
        };
        (truth(t_s).state, sample)
    }

    /// Calls of `steps` steps of `dt_s` each, one after the other from 1 s, sharing `jacobian`
    /// (none: each call a fresh one).
    fn run(steps_per_call: &[u32], dt_s: f64, mut jacobian: Option<&mut CableJacobian>) -> (LoadState, Cov) {
        let (mut x, sample) = circling(1.0);
        let mut p = Cov::identity() * 1e-3;
        let thesis = config(&Scenario::thesis(0, false));
        let mut from_us = sample.timestamp_us;
        for &steps in steps_per_call {
            let mut fresh = CableJacobian::default();
            let jacobian = jacobian.as_deref_mut().unwrap_or(&mut fresh);
            let span = Steps {
                from_us,
                dt_s,
                count: steps,
            };
            assert!(predict_cable(
                &mut x,
                &mut p,
                &sample,
                span,
                &thesis.load,
                &thesis.process,
                jacobian
            ));
            from_us += (f64::from(steps) * dt_s * 1e6).round() as u64;
        }
        (x, p)
    }

    #[test]
    fn the_cable_jacobian_is_kept_for_twenty_milliseconds_of_steps() {
        // One input's two 6.5 ms steps keep the first one's Jacobian; the mean takes the model
        // at each step either way.
        let (x_kept, p_kept) = run(&[2], 0.0065, None);
        let (x_fresh, p_fresh) = run(&[1, 1], 0.0065, None);
        assert_eq!(x_kept, x_fresh);
        assert_ne!(p_kept, p_fresh, "the second step took a Jacobian of its own");
        // Over the step the load moves 1 cm against drones held at the sample and the Jacobian
        // by 1.4 %: the covariance moves by a fraction of that.
        let change = (p_kept - p_fresh).norm() / p_fresh.norm();
        assert!(change < 0.01, "covariance changed by {change:e}");
        // Kept across inputs too: two inputs of one step share it as one input of two does.
        let mut shared = CableJacobian::default();
        assert_eq!(run(&[1, 1], 0.0065, Some(&mut shared)), (x_kept, p_kept));
        // Four 10 ms steps take it again at the third, as two inputs of two steps do.
        let (x_long, p_long) = run(&[4], 0.01, None);
        let (x_pairs, p_pairs) = run(&[2, 2], 0.01, None);
        assert_eq!((x_long, p_long), (x_pairs, p_pairs));
        let mut shared = CableJacobian::default();
        assert_eq!(run(&[1, 1, 1, 1], 0.01, Some(&mut shared)), (x_long, p_long));
    }
}
