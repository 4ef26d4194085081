//! Rigid-body state and the unconstrained half of the step.
//!
//! The step is position-based: each body first moves freely under its forces (symplectic Euler), the
//! cable solver then corrects positions and orientations, and velocities are recovered from the
//! corrected motion (see `cable::solver`). Orientation uses the first-order quaternion update and its
//! exact inverse, so an uncorrected body keeps its angular velocity bit for bit in exact arithmetic.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

pub type V3 = Vector3<f64>;

/// Whether every component is zero (cheaper than comparing with `V3::zeros()` element-wise).
#[inline]
pub(crate) fn is_zero(v: &V3) -> bool {
    v.x == 0.0 && v.y == 0.0 && v.z == 0.0
}

/// A rigid body: pose in NED, attitude body (FRD) to NED, body rates in FRD.
#[derive(Debug, Clone)]
pub struct RigidBody {
    pub mass_kg: f64,
    pub inertia_kg_m2: V3,
    pub pos_ned_m: V3,
    pub vel_ned_m_s: V3,
    pub att: UnitQuaternion<f64>,
    pub omega_frd_rad_s: V3,
    /// Held bodies do not move (infinite mass); tests pin drones or the load with it.
    pub held: bool,
    pub(crate) prev_pos: V3,
    pub(crate) prev_att: UnitQuaternion<f64>,
    /// Frames at the start of the step: the constraint solve linearises there (SHAKE), which keeps
    /// it symplectic; linearising at the corrected pose (plain PBD) bleeds energy.
    pub(crate) prev_rot: Matrix3<f64>,
    pub(crate) prev_inv_inertia_world: Matrix3<f64>,
    /// Rotation body to NED and world-frame inverse inertia at the predicted pose.
    pub(crate) rot: Matrix3<f64>,
    pub(crate) inv_inertia_world: Matrix3<f64>,
    /// Accumulated this step: force in NED, torque in FRD.
    pub(crate) force_ned: V3,
    pub(crate) torque_frd: V3,
    pub(crate) pending_dx: V3,
    pub(crate) pending_dtheta: V3,
}

impl RigidBody {
    pub fn new(mass_kg: f64, inertia_kg_m2: V3) -> Self {
        Self {
            mass_kg,
            inertia_kg_m2,
            pos_ned_m: V3::zeros(),
            vel_ned_m_s: V3::zeros(),
            att: UnitQuaternion::identity(),
            omega_frd_rad_s: V3::zeros(),
            held: false,
            prev_pos: V3::zeros(),
            prev_att: UnitQuaternion::identity(),
            prev_rot: Matrix3::identity(),
            prev_inv_inertia_world: Matrix3::zeros(),
            rot: Matrix3::identity(),
            inv_inertia_world: Matrix3::zeros(),
            force_ned: V3::zeros(),
            torque_frd: V3::zeros(),
            pending_dx: V3::zeros(),
            pending_dtheta: V3::zeros(),
        }
    }

    pub fn inv_mass(&self) -> f64 {
        if self.held { 0.0 } else { 1.0 / self.mass_kg }
    }

    /// Point velocity of a body-fixed point at world offset `r_ned` from the centre of mass.
    pub fn point_velocity(&self, r_ned: &V3) -> V3 {
        self.vel_ned_m_s + (self.rot * self.omega_frd_rad_s).cross(r_ned)
    }

    /// Refreshes the rotation matrix and world inverse inertia for the current attitude.
    pub(crate) fn refresh_frames(&mut self) {
        self.rot = self.att.to_rotation_matrix().into_inner();
        self.inv_inertia_world = self.inv_inertia_at(&self.rot);
    }

    /// World inverse inertia R diag(1/I) R^T for the rotation `rot` (zero when held).
    fn inv_inertia_at(&self, rot: &Matrix3<f64>) -> Matrix3<f64> {
        if self.held {
            return Matrix3::zeros();
        }
        // R diag(d) R^T with the columns of R scaled first: a fixed-size product nalgebra unrolls.
        let scaled = Matrix3::from_columns(&[
            rot.column(0) / self.inertia_kg_m2.x,
            rot.column(1) / self.inertia_kg_m2.y,
            rot.column(2) / self.inertia_kg_m2.z,
        ]);
        scaled * rot.transpose()
    }

    /// Free motion over `dt_s` under the accumulated force and torque plus gravity.
    pub(crate) fn predict(&mut self, dt_s: f64, gravity_m_s2: f64) {
        self.prev_pos = self.pos_ned_m;
        self.prev_att = self.att;
        // `rot` is kept current by every attitude change (`commit`, `refresh_frames`).
        self.prev_rot = self.rot;
        self.prev_inv_inertia_world = self.inv_inertia_at(&self.prev_rot);
        if self.held {
            self.vel_ned_m_s = V3::zeros();
            self.omega_frd_rad_s = V3::zeros();
        } else {
            let acc = self.force_ned / self.mass_kg + V3::new(0.0, 0.0, gravity_m_s2);
            self.vel_ned_m_s += acc * dt_s;
            let w = self.omega_frd_rad_s;
            let iw = self.inertia_kg_m2.component_mul(&w);
            let alpha = (self.torque_frd - w.cross(&iw)).component_div(&self.inertia_kg_m2);
            self.omega_frd_rad_s += alpha * dt_s;
            self.pos_ned_m += self.vel_ned_m_s * dt_s;
            let h = self.omega_frd_rad_s * (0.5 * dt_s);
            let dq = Quaternion::new(1.0, h.x, h.y, h.z);
            self.att = UnitQuaternion::new_normalize(self.att.into_inner() * dq);
        }
        self.force_ned = V3::zeros();
        self.torque_frd = V3::zeros();
        self.rot = self.att.to_rotation_matrix().into_inner();
        // The inverse inertia at the start of the step serves the whole step: it only enters
        // linearisations and impulses, where a rotation of w dt changes nothing that matters.
        self.inv_inertia_world = self.prev_inv_inertia_world;
    }

    /// Accumulates a position-level correction: translation `dx` and world rotation vector `dtheta`.
    /// The solver sees it at once through [`RigidBody::corrected_offset`]; [`RigidBody::commit`]
    /// folds it into the pose once per step (corrections are tiny, so first order is exact enough).
    pub(crate) fn apply_correction(&mut self, dx: &V3, dtheta: &V3) {
        if self.held {
            return;
        }
        self.pending_dx += dx;
        self.pending_dtheta += dtheta;
    }

    /// World offset of a body-frame point and its world position, with pending corrections.
    #[inline]
    pub(crate) fn corrected_offset(&self, point_frd: &V3) -> (V3, V3) {
        let r0 = self.rot * point_frd;
        let r = r0 + self.pending_dtheta.cross(&r0);
        (r, self.pos_ned_m + self.pending_dx + r)
    }

    /// Folds the pending corrections into position and attitude.
    pub(crate) fn commit(&mut self) {
        if is_zero(&self.pending_dx) && is_zero(&self.pending_dtheta) {
            return;
        }
        self.pos_ned_m += self.pending_dx;
        let d = self.pending_dtheta;
        let q = self.att.into_inner();
        let dq = Quaternion::new(0.0, d.x, d.y, d.z) * q * 0.5;
        self.att = UnitQuaternion::new_normalize(q + dq);
        self.rot = self.att.to_rotation_matrix().into_inner();
        self.pending_dx = V3::zeros();
        self.pending_dtheta = V3::zeros();
    }

    /// Recovers velocities from the corrected motion over the step (inverse of `predict`).
    pub(crate) fn finish(&mut self, dt_s: f64) {
        if self.held {
            return;
        }
        self.vel_ned_m_s = (self.pos_ned_m - self.prev_pos) / dt_s;
        let mut dq = self.prev_att.inverse() * self.att;
        if dq.w < 0.0 {
            dq = UnitQuaternion::new_unchecked(-dq.into_inner());
        }
        // The predictor used q (1, w dt/2) normalised, so w = 2 vec(dq) / (dq.w dt) inverts it exactly.
        self.omega_frd_rad_s = dq.imag() * (2.0 / (dq.w * dt_s));
    }

    pub fn kinetic_energy_j(&self) -> f64 {
        0.5 * self.mass_kg * self.vel_ned_m_s.norm_squared()
            + 0.5
                * self
                    .omega_frd_rad_s
                    .dot(&self.inertia_kg_m2.component_mul(&self.omega_frd_rad_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_body_keeps_its_spin_through_predict_and_finish() {
        let mut b = RigidBody::new(1.0, V3::new(0.1, 0.1, 0.1));
        b.omega_frd_rad_s = V3::new(0.0, 0.0, 3.0);
        b.refresh_frames();
        for _ in 0..1000 {
            b.predict(0.001, 0.0);
            b.finish(0.001);
        }
        assert!((b.omega_frd_rad_s.z - 3.0).abs() < 1e-9);
    }

    #[test]
    fn falling_body_follows_gravity() {
        let mut b = RigidBody::new(2.0, V3::new(0.1, 0.1, 0.1));
        for _ in 0..1000 {
            b.predict(0.001, 9.81);
            b.finish(0.001);
        }
        assert!((b.vel_ned_m_s.z - 9.81).abs() < 1e-9);
        // Symplectic Euler: z = g t^2 / 2 + g t dt / 2.
        assert!((b.pos_ned_m.z - 0.5 * 9.81 * (1.0 + 0.001)).abs() < 1e-9);
    }
}
