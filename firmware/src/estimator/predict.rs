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

/// Propagates with the cable model driven by the drones' motion.
///
/// Returns `false` (and only adds process noise) when the cable geometry is degenerate.
pub fn predict_cable(
    x: &mut LoadState,
    p: &mut Cov,
    sample: &CableSample,
    dt_s: f64,
    model: &LoadModel,
    noise: &ProcessNoise,
) -> bool {
    let drones = &sample.drones[..sample.count.min(MAX_DRONES)];
    let nominal = cable_dynamics(x, drones, model);
    let (acc, alpha) = match nominal {
        Some(CableDynamics {
            acc_ned_m_s2,
            ang_acc_frd_rad_s2,
            ..
        }) => (acc_ned_m_s2, ang_acc_frd_rad_s2),
        None => (Vector3::zeros(), Vector3::zeros()),
    };

    // Jacobian of (acc, alpha) with respect to the error state, by forward differences: the
    // cables pull a displaced load back, and the filter must know it to stay consistent.
    let mut jac = SMatrix::<f64, 6, N>::zeros();
    if nominal.is_some() {
        const EPS: f64 = 1e-6;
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
    }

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
    nominal.is_some()
}

fn propagate_covariance(p: &mut Cov, f: &Cov, q: &Cov) {
    *p = f * *p * f.transpose() + q;
    symmetrize(p);
}
