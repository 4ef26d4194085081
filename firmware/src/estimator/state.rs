//! The filter's nominal state and its 12-dof error state.
//!
//! Error state: [dp (NED), dv (NED), dtheta (load FRD, R_true = R Exp(dtheta)), dw (FRD)].

use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

/// Error-state dimension.
pub const N: usize = 12;
/// Offsets of the error-state blocks.
pub const POS: usize = 0;
pub const VEL: usize = 3;
pub const ATT: usize = 6;
pub const RATE: usize = 9;

pub type Cov = SMatrix<f64, N, N>;
pub type ErrorVec = SVector<f64, N>;

/// The load's nominal state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadState {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    /// Rotates load FRD vectors into NED.
    pub q_ned_frd: UnitQuaternion<f64>,
    pub ang_vel_frd_rad_s: Vector3<f64>,
}

impl LoadState {
    /// Adds an error-state correction (the ESKF injection).
    pub fn inject(&mut self, dx: &ErrorVec) {
        self.pos_ned_m += dx.fixed_rows::<3>(POS);
        self.vel_ned_m_s += dx.fixed_rows::<3>(VEL);
        self.q_ned_frd *= UnitQuaternion::from_scaled_axis(dx.fixed_rows::<3>(ATT).into_owned());
        self.ang_vel_frd_rad_s += dx.fixed_rows::<3>(RATE);
    }

    /// The error `truth - self` as an error-state vector (for consistency checks).
    pub fn error_to(&self, truth: &LoadState) -> ErrorVec {
        let mut e = ErrorVec::zeros();
        e.fixed_rows_mut::<3>(POS)
            .copy_from(&(truth.pos_ned_m - self.pos_ned_m));
        e.fixed_rows_mut::<3>(VEL)
            .copy_from(&(truth.vel_ned_m_s - self.vel_ned_m_s));
        e.fixed_rows_mut::<3>(ATT)
            .copy_from(&(self.q_ned_frd.inverse() * truth.q_ned_frd).scaled_axis());
        e.fixed_rows_mut::<3>(RATE)
            .copy_from(&(truth.ang_vel_frd_rad_s - self.ang_vel_frd_rad_s));
        e
    }
}

/// Keeps P symmetric against round-off.
pub fn symmetrize(p: &mut Cov) {
    *p = 0.5 * (*p + p.transpose());
}
