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

/// 1 / sqrt(1 + e). A step's rotation has e = |w dt / 2|^2 of 1e-6 or so, where four terms of the
/// series are exact to the last bit (the next is below 3e-17 for |e| < 1e-4); the square root and
/// division they replace were most of a step's latency.
#[inline]
fn inv_sqrt_1p(e: f64) -> f64 {
    if e.abs() < 1e-4 {
        1.0 + e * (-0.5 + e * (0.375 - e * 0.3125))
    } else {
        1.0 / (1.0 + e).sqrt()
    }
}

/// 1 / |q (1, v)| for a unit `q`: the series above for |(1, v)|, and a Newton step for |q|, which is
/// 1 up to rounding (so drift cannot build up).
#[inline]
fn inv_norm_of_product(q: &UnitQuaternion<f64>, v: &V3) -> f64 {
    (1.5 - 0.5 * q.norm_squared()) * inv_sqrt_1p(v.norm_squared())
}

/// `q (1, v)` normalised, for a unit `q`.
#[inline]
fn times_unit_normalised(q: &UnitQuaternion<f64>, v: &V3) -> UnitQuaternion<f64> {
    let dq = Quaternion::new(1.0, v.x, v.y, v.z);
    UnitQuaternion::new_unchecked(q.into_inner() * dq * inv_norm_of_product(q, v))
}

/// `(1, v) q` normalised, for a unit `q`.
#[inline]
fn unit_times_normalised(v: &V3, q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let dq = Quaternion::new(1.0, v.x, v.y, v.z);
    UnitQuaternion::new_unchecked(dq * q.into_inner() * inv_norm_of_product(q, v))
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
    /// Rotation at the start of the step: the constraint solve linearises there (SHAKE), which
    /// keeps it symplectic; linearising at the corrected pose (plain PBD) bleeds energy.
    pub(crate) prev_rot: Matrix3<f64>,
    /// Rotation body to NED at the current (predicted, then corrected) pose.
    pub(crate) rot: Matrix3<f64>,
    /// World inverse inertia at the start of the step, which serves the whole step: it only enters
    /// linearisations and impulses, where a rotation of w dt changes nothing that matters.
    pub(crate) inv_inertia_world: Matrix3<f64>,
    /// Whether a constraint may pull the body off its centre of mass (a cable attached off it):
    /// only then does anything read `inv_inertia_world`, which otherwise stays zero and costs
    /// nothing per step. Drones hooked at their centres (the default) are not.
    pub(crate) levered: bool,
    /// Inverse mass and principal inverse inertia for this step, so the hot paths multiply instead
    /// of dividing. Zero when held, as `inv_inertia_world` is: that is how the solver and impulses
    /// leave a held body in place.
    pub(crate) step_inv_mass: f64,
    step_inv_inertia: V3,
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
            rot: Matrix3::identity(),
            inv_inertia_world: Matrix3::zeros(),
            levered: true,
            step_inv_mass: 0.0,
            step_inv_inertia: V3::zeros(),
            force_ned: V3::zeros(),
            torque_frd: V3::zeros(),
            pending_dx: V3::zeros(),
            pending_dtheta: V3::zeros(),
        }
    }

    /// Point velocity of a body-fixed point at world offset `r_ned` from the centre of mass.
    pub fn point_velocity(&self, r_ned: &V3) -> V3 {
        self.vel_ned_m_s + (self.rot * self.omega_frd_rad_s).cross(r_ned)
    }

    /// Refreshes the rotation matrix and world inverse inertia for the current attitude.
    pub(crate) fn refresh_frames(&mut self) {
        self.rot = self.att.to_rotation_matrix().into_inner();
        self.refresh_inverses();
    }

    /// The step's inverse mass and inertia (the mass properties and `held` are public and may
    /// change between steps), and the world inverse inertia R diag(1/I) R^T at `rot`.
    fn refresh_inverses(&mut self) {
        if self.held {
            self.step_inv_mass = 0.0;
            self.step_inv_inertia = V3::zeros();
            self.inv_inertia_world = Matrix3::zeros();
            return;
        }
        self.step_inv_mass = 1.0 / self.mass_kg;
        self.step_inv_inertia = self.inertia_kg_m2.map(|i| 1.0 / i);
        if !self.levered {
            return;
        }
        // R diag(d) R^T with the columns of R scaled first: a fixed-size product nalgebra unrolls.
        let rot = &self.rot;
        let d = &self.step_inv_inertia;
        let scaled = Matrix3::from_columns(&[rot.column(0) * d.x, rot.column(1) * d.y, rot.column(2) * d.z]);
        self.inv_inertia_world = scaled * rot.transpose();
    }

    /// Free motion over `dt_s` under the accumulated force and torque plus gravity.
    pub(crate) fn predict(&mut self, dt_s: f64, gravity_m_s2: f64) {
        self.prev_pos = self.pos_ned_m;
        self.prev_att = self.att;
        // `rot` is kept current by every attitude change (`commit`, `refresh_frames`).
        self.prev_rot = self.rot;
        self.refresh_inverses();
        if self.held {
            self.vel_ned_m_s = V3::zeros();
            self.omega_frd_rad_s = V3::zeros();
        } else {
            let acc = self.force_ned * self.step_inv_mass + V3::new(0.0, 0.0, gravity_m_s2);
            self.vel_ned_m_s += acc * dt_s;
            let w = self.omega_frd_rad_s;
            let iw = self.inertia_kg_m2.component_mul(&w);
            let alpha = (self.torque_frd - w.cross(&iw)).component_mul(&self.step_inv_inertia);
            self.omega_frd_rad_s += alpha * dt_s;
            self.pos_ned_m += self.vel_ned_m_s * dt_s;
            let h = self.omega_frd_rad_s * (0.5 * dt_s);
            self.att = times_unit_normalised(&self.att, &h);
        }
        self.force_ned = V3::zeros();
        self.torque_frd = V3::zeros();
        self.rot = self.att.to_rotation_matrix().into_inner();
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

    /// World position of the centre of mass, with pending corrections.
    #[inline]
    pub(crate) fn corrected_position(&self) -> V3 {
        self.pos_ned_m + self.pending_dx
    }

    /// World offset of a body-frame point and its world position, with pending corrections.
    #[inline]
    pub(crate) fn corrected_offset(&self, point_frd: &V3) -> (V3, V3) {
        let r0 = self.rot * point_frd;
        let r = r0 + self.pending_dtheta.cross(&r0);
        (r, self.corrected_position() + r)
    }

    /// Folds the pending corrections into position and attitude.
    pub(crate) fn commit(&mut self) {
        self.pos_ned_m += self.pending_dx;
        self.pending_dx = V3::zeros();
        // A cable pulling through the centre of mass (the drones' default attachment) turns nothing.
        if !is_zero(&self.pending_dtheta) {
            // (1, theta / 2) q turns q by the small world rotation vector theta.
            self.att = unit_times_normalised(&(self.pending_dtheta * 0.5), &self.att);
            self.rot = self.att.to_rotation_matrix().into_inner();
            self.pending_dtheta = V3::zeros();
        }
    }

    /// Recovers velocities from the corrected motion over the step (inverse of `predict`).
    pub(crate) fn finish(&mut self, dt_s: f64) {
        if self.held {
            return;
        }
        self.vel_ned_m_s = (self.pos_ned_m - self.prev_pos) * (1.0 / dt_s);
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
    fn inverse_square_root_series_matches_the_exact_one_on_both_sides_of_its_switch() {
        for e in [0.0f64, 1e-12, 1e-6, 9.99e-5, 1e-4, 1e-2, 3.0, -1e-6, -9.99e-5, -0.5] {
            let exact = 1.0 / (1.0 + e).sqrt();
            assert!((inv_sqrt_1p(e) - exact).abs() <= 2.0 * f64::EPSILON, "{e}");
        }
    }

    #[test]
    fn a_long_spin_keeps_the_attitude_a_unit_quaternion() {
        let mut b = RigidBody::new(1.0, V3::new(0.1, 0.2, 0.3));
        b.omega_frd_rad_s = V3::new(1.0, -2.0, 3.0);
        b.refresh_frames();
        for _ in 0..200_000 {
            b.predict(0.001, 0.0);
            b.pending_dtheta = V3::new(1e-7, 0.0, -1e-7);
            b.commit();
            b.finish(0.001);
        }
        assert!((b.att.norm() - 1.0).abs() < 1e-14, "{}", b.att.norm());
    }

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
