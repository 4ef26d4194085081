//! Measurement update with a full load pose, Mahalanobis-gated.

use nalgebra::{SMatrix, SVector};

use super::state::{ATT, Cov, LoadState, N, POS, symmetrize};
use crate::vision::LoadPoseMeasurement;

/// The outcome of one gated update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Gate {
    Accepted { mahalanobis_sq: f64 },
    Rejected { mahalanobis_sq: f64 },
}

/// Error-state indices the pose measurement observes: position, then attitude.
const OBSERVED: [usize; 6] = [POS, POS + 1, POS + 2, ATT, ATT + 1, ATT + 2];

/// Squared Mahalanobis distance of `meas` from the state, and its innovation and covariance.
fn innovation(x: &LoadState, p: &Cov, meas: &LoadPoseMeasurement) -> (SVector<f64, 6>, SMatrix<f64, 6, 6>) {
    let mut r = SVector::<f64, 6>::zeros();
    r.fixed_rows_mut::<3>(0).copy_from(&(meas.pos_ned_m - x.pos_ned_m));
    r.fixed_rows_mut::<3>(3)
        .copy_from(&(x.q_ned_frd.inverse() * meas.q_ned_frd).scaled_axis());
    let mut s = meas.covariance;
    for (a, &i) in OBSERVED.iter().enumerate() {
        for (b, &j) in OBSERVED.iter().enumerate() {
            s[(a, b)] += p[(i, j)];
        }
    }
    (r, s)
}

/// Updates `x` and `p` with `meas` unless its squared Mahalanobis distance exceeds `gate_chi2`.
pub fn update_pose(x: &mut LoadState, p: &mut Cov, meas: &LoadPoseMeasurement, gate_chi2: f64) -> Gate {
    let (r, s) = innovation(x, p, meas);
    let Some(chol) = s.cholesky() else {
        return Gate::Rejected {
            mahalanobis_sq: f64::INFINITY,
        };
    };
    let s_inv_r = chol.solve(&r);
    let mahalanobis_sq = r.dot(&s_inv_r);
    if mahalanobis_sq.is_nan() || mahalanobis_sq > gate_chi2 {
        return Gate::Rejected { mahalanobis_sq };
    }
    // P H^T: the observed columns of P.
    let mut pht = SMatrix::<f64, N, 6>::zeros();
    for (a, &j) in OBSERVED.iter().enumerate() {
        pht.set_column(a, &p.column(j));
    }
    let gain = pht * chol.inverse();
    x.inject(&(gain * r));
    *p -= gain * pht.transpose();
    symmetrize(p);
    Gate::Accepted { mahalanobis_sq }
}
