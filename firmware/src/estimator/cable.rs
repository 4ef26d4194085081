//! The cable model: load accelerations from the drones' motion (thesis Eq. 4.23, 4.24).
//!
//! With taut, massless, inextensible cables each cable keeps |x_i - (x_L + R r_i)| = l_i, so
//! its second derivative vanishes. With the load's Newton-Euler equations (Eq. 3.3, 3.4, NED:
//! m a = sum t_i u_i + m g e3) that is linear in the tensions t_i: the drones' accelerations
//! determine them. A negative tension means a slack cable; it is dropped and the rest re-solved.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::state::LoadState;

/// Most drones the estimator handles.
pub const MAX_DRONES: usize = 4;

/// Standard gravity, m/s^2 (NED: +z).
pub const GRAVITY_M_S2: f64 = 9.806_65;

/// A cable this much shorter than its length, drone to attachment, is slack.
pub const SLACK_MARGIN_M: f64 = 0.1;

/// One drone's translational motion (from its autopilot's estimate).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DroneMotion {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    pub acc_ned_m_s2: Vector3<f64>,
}

/// The load and its cables.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadModel {
    pub mass_kg: f64,
    pub inertia_kg_m2: Matrix3<f64>,
    /// Attachment point of each drone's cable, load FRD frame (r_i).
    pub attach_frd_m: [Vector3<f64>; MAX_DRONES],
    pub cable_length_m: [f64; MAX_DRONES],
}

/// Load accelerations and cable tensions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CableDynamics {
    pub acc_ned_m_s2: Vector3<f64>,
    pub ang_acc_frd_rad_s2: Vector3<f64>,
    pub tension_n: [f64; MAX_DRONES],
}

/// Accelerations of the load in `state` hanging from `drones` (the first `drones.len()` cables).
///
/// `None` when the inertia is singular or the cable geometry is degenerate.
pub fn cable_dynamics(state: &LoadState, drones: &[DroneMotion], model: &LoadModel) -> Option<CableDynamics> {
    let n = drones.len().min(MAX_DRONES);
    let r_wl = state.q_ned_frd.to_rotation_matrix();
    let j_inv = model.inertia_kg_m2.try_inverse()?;
    let w = state.ang_vel_frd_rad_s;
    let alpha_free = -(j_inv * w.cross(&(model.inertia_kg_m2 * w)));

    let mut dirs = [Vector3::zeros(); MAX_DRONES];
    let mut dirs_body = [Vector3::zeros(); MAX_DRONES];
    let mut a = SMatrix::<f64, MAX_DRONES, MAX_DRONES>::identity();
    let mut b = SVector::<f64, MAX_DRONES>::zeros();
    let mut lever = [Vector3::zeros(); MAX_DRONES];
    let mut slack = [false; MAX_DRONES];
    for i in 0..n {
        let r = model.attach_frd_m[i];
        let attach = state.pos_ned_m + r_wl * r;
        let attach_vel = state.vel_ned_m_s + r_wl * w.cross(&r);
        let d = drones[i].pos_ned_m - attach;
        let len = d.norm();
        if len.is_nan() || len <= 1e-6 {
            return None;
        }
        dirs[i] = d / len;
        dirs_body[i] = r_wl.inverse() * dirs[i];
        // The constraint's own geometry: d . (a_i - a_attach) + |v_i - v_attach|^2 = 0.
        lever[i] = d;
        slack[i] = len < model.cable_length_m[i] - SLACK_MARGIN_M;
        let rel_vel = drones[i].vel_ned_m_s - attach_vel;
        let attach_acc_free =
            Vector3::new(0.0, 0.0, GRAVITY_M_S2) + r_wl * (alpha_free.cross(&r) + w.cross(&w.cross(&r)));
        b[i] = lever[i].dot(&(drones[i].acc_ned_m_s2 - attach_acc_free)) + rel_vel.norm_squared();
    }
    for i in 0..n {
        let r_i = model.attach_frd_m[i];
        for j in 0..n {
            // Attachment i's acceleration per newton of tension in cable j.
            let alpha_j = j_inv * model.attach_frd_m[j].cross(&dirs_body[j]);
            let acc_ij = dirs[j] / model.mass_kg + r_wl * alpha_j.cross(&r_i);
            a[(i, j)] = lever[i].dot(&acc_ij);
        }
    }

    let mut active = slack.map(|s| !s);
    let mut tension = [0.0; MAX_DRONES];
    // Each pass drops at least one slack cable, so n + 1 passes always suffice.
    for _ in 0..=n {
        let mut a_act = a;
        let mut b_act = b;
        for i in 0..n {
            if !active[i] {
                a_act.row_mut(i).fill(0.0);
                a_act.column_mut(i).fill(0.0);
                a_act[(i, i)] = 1.0;
                b_act[i] = 0.0;
            }
        }
        let t = a_act.lu().solve(&b_act)?;
        let mut changed = false;
        for i in 0..n {
            tension[i] = if active[i] { t[i] } else { 0.0 };
            if active[i] && t[i] < 0.0 {
                active[i] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    for t in tension.iter_mut().take(n) {
        *t = t.max(0.0);
    }

    let mut force = Vector3::zeros();
    let mut torque = Vector3::zeros();
    for i in 0..n {
        force += dirs[i] * tension[i];
        torque += model.attach_frd_m[i].cross(&(dirs_body[i] * tension[i]));
    }
    Some(CableDynamics {
        acc_ned_m_s2: force / model.mass_kg + Vector3::new(0.0, 0.0, GRAVITY_M_S2),
        ang_acc_frd_rad_s2: j_inv * torque + alpha_free,
        tension_n: tension,
    })
}
