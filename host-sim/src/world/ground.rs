//! Ground contact at z = 0 (NED): a stiff spring-damper per contact point and regularised Coulomb
//! friction. The stiffness is set from the body's weight so it rests with a small, fixed compression,
//! which keeps the contact frequency well inside the step's stability limit.

use nalgebra::{SMatrix, SVector};

use super::body::{RigidBody, V3};
use super::config::GroundConfig;

/// Headroom kept below the contact's stability limit by [`Contact::step_limit_s`].
const STEP_MARGIN: f64 = 0.8;

/// Contact parameters for one body with `points` contact points.
#[derive(Debug, Clone, Copy)]
pub struct Contact {
    stiffness_n_m: f64,
    damping_n_s_m: f64,
    friction: f64,
    /// Below this slip speed friction is viscous, so resting bodies do not chatter.
    slip_eps_m_s: f64,
    /// Farthest contact point from the centre of mass (see [`Contact::reaching`]), m.
    reach_m: f64,
    /// The body's mass and each carrying point's share of its weight at rest.
    mass_kg: f64,
    rest_normal_n: f64,
}

impl Contact {
    pub fn new(cfg: &GroundConfig, mass_kg: f64, points: usize, gravity_m_s2: f64) -> Self {
        // Weight shared by the points that normally carry it (half of a box's corners).
        let share = mass_kg / points as f64;
        let k = share * gravity_m_s2 / cfg.compression_m;
        Self {
            stiffness_n_m: k,
            damping_n_s_m: 2.0 * cfg.damping_ratio * (k * share).sqrt(),
            friction: cfg.friction,
            slip_eps_m_s: 0.05,
            reach_m: f64::INFINITY,
            mass_kg,
            rest_normal_n: share * gravity_m_s2,
        }
    }

    /// Records how far the contact points reach, so a body far above the ground costs one compare.
    pub fn reaching(mut self, points_frd: &[V3]) -> Self {
        self.reach_m = points_frd.iter().map(|p| p.norm()).fold(0.0, f64::max);
        self
    }

    /// The longest step at which the body, with principal `inertia_kg_m2`, resting level on its
    /// lowest `points_frd` stays well inside the stability limit of the world's explicit
    /// (symplectic Euler) step: [`STEP_MARGIN`] of the largest step whose amplification matrix, for
    /// the contact linearised at rest (normal springs and dampers, friction in its viscous regime),
    /// has no eigenvalue outside the unit circle. Coupled modes (a foot's spring pitches the body as
    /// well as lifting it) are what bound it, so it takes the whole 6-DOF system rather than a
    /// per-point frequency.
    pub fn step_limit_s(&self, inertia_kg_m2: &V3, points_frd: &[V3]) -> f64 {
        let lowest = points_frd.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
        let resting = || points_frd.iter().filter(move |p| p.z >= lowest - 1e-9);
        if resting().next().is_none() {
            return f64::INFINITY;
        }
        let mass_kg = self.mass_kg;
        let friction_n_s_m = self.friction * self.rest_normal_n / self.slip_eps_m_s;
        let mut stiffness = SMatrix::<f64, 6, 6>::zeros();
        let mut damping = SMatrix::<f64, 6, 6>::zeros();
        // Generalised direction of a force along `dir` at `r`: (dir, r x dir).
        let row = |r: &V3, dir: V3| {
            let m = r.cross(&dir);
            SVector::<f64, 6>::from_column_slice(&[dir.x, dir.y, dir.z, m.x, m.y, m.z])
        };
        for r in resting() {
            let n = row(r, V3::z());
            stiffness += n * n.transpose() * self.stiffness_n_m;
            damping += n * n.transpose() * self.damping_n_s_m;
            for t in [V3::x(), V3::y()] {
                let t = row(r, t);
                damping += t * t.transpose() * friction_n_s_m;
            }
        }
        let inv_mass = SVector::<f64, 6>::from_column_slice(&[
            1.0 / mass_kg,
            1.0 / mass_kg,
            1.0 / mass_kg,
            1.0 / inertia_kg_m2.x,
            1.0 / inertia_kg_m2.y,
            1.0 / inertia_kg_m2.z,
        ]);
        let (a_k, a_c) = (
            SMatrix::from_diagonal(&inv_mass) * stiffness,
            SMatrix::from_diagonal(&inv_mass) * damping,
        );
        // v' = v - h (A_c v + A_k x), x' = x + h v': stable while every eigenvalue has |.| <= 1
        // (free directions keep a double eigenvalue at 1, hence the tolerance).
        let stable = |h: f64| {
            let eye = SMatrix::<f64, 6, 6>::identity();
            let vv = eye - a_c * h;
            let vx = -a_k * h;
            let mut step = SMatrix::<f64, 12, 12>::zeros();
            step.fixed_view_mut::<6, 6>(0, 0).copy_from(&vv);
            step.fixed_view_mut::<6, 6>(0, 6).copy_from(&vx);
            step.fixed_view_mut::<6, 6>(6, 0).copy_from(&(vv * h));
            step.fixed_view_mut::<6, 6>(6, 6).copy_from(&(eye + vx * h));
            step.complex_eigenvalues().iter().all(|e| e.norm() <= 1.0 + 1e-6)
        };
        // The stable steps run from zero to the limit: bisect for it on a log scale.
        let (mut lo, mut hi) = (1e-6_f64, 1.0_f64);
        if !stable(lo) {
            return 0.0;
        }
        for _ in 0..50 {
            let mid = (lo * hi).sqrt();
            if stable(mid) { lo = mid } else { hi = mid }
        }
        STEP_MARGIN * lo
    }

    /// Adds contact forces and torques of the body-frame points to the body; returns the total
    /// normal force (positive when touching). `points_frd` are those given to [`Contact::reaching`].
    pub fn apply(&self, body: &mut RigidBody, points_frd: &[V3]) -> f64 {
        let mut normal_total = 0.0;
        // Far above the ground no point can touch it.
        if body.pos_ned_m.z + self.reach_m < 0.0 {
            return 0.0;
        }
        for p in points_frd {
            let r = body.rot * p;
            let z = body.pos_ned_m.z + r.z;
            if z <= 0.0 {
                continue;
            }
            let v = body.point_velocity(&r);
            let normal = (self.stiffness_n_m * z + self.damping_n_s_m * v.z).max(0.0);
            if normal == 0.0 {
                continue;
            }
            let vt = V3::new(v.x, v.y, 0.0);
            let speed = vt.norm();
            let friction = if speed > 0.0 {
                -vt * (self.friction * normal / speed.max(self.slip_eps_m_s))
            } else {
                V3::zeros()
            };
            let f = V3::new(0.0, 0.0, -normal) + friction;
            body.force_ned += f;
            body.torque_frd += body.rot.transpose() * r.cross(&f);
            normal_total += normal;
        }
        normal_total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ground(friction: f64) -> GroundConfig {
        GroundConfig {
            enabled: true,
            compression_m: 0.002,
            damping_ratio: 0.7,
            friction,
        }
    }

    #[test]
    fn one_frictionless_point_under_the_centre_has_the_damped_oscillators_step_limit() {
        let (mass, g) = (2.0, 9.81);
        let cfg = ground(0.0);
        let contact = Contact::new(&cfg, mass, 1, g);
        let limit = contact.step_limit_s(&V3::new(0.02, 0.02, 0.04), &[V3::zeros()]) / STEP_MARGIN;
        // Symplectic Euler on x'' + 2 z w x' + w^2 x = 0 is stable for w h < 2 (sqrt(1 + z^2) - z).
        let (w, z) = ((g / cfg.compression_m).sqrt(), cfg.damping_ratio);
        let want = 2.0 * ((1.0 + z * z).sqrt() - z) / w;
        assert!((limit / want - 1.0).abs() < 1e-3, "{limit} s, analytic {want} s");
    }

    /// Largest speed of a drone resting on its feet over the last half of 4 s of steps of `dt_s`.
    fn resting_speed(dt_s: f64) -> f64 {
        let p = crate::world::drone::DroneParams::x500();
        let feet = p.feet_frd_m.map(V3::from);
        let contact = Contact::new(&ground(0.6), p.mass_kg, 4, 9.81).reaching(&feet);
        let mut body = RigidBody::new(p.mass_kg, V3::from(p.inertia_kg_m2));
        // Nudged off its rest so every mode rings.
        body.pos_ned_m = V3::new(0.0, 0.0, -0.12 + 0.004);
        body.omega_frd_rad_s = V3::new(0.3, -0.2, 0.1);
        body.refresh_frames();
        let steps = (4.0 / dt_s) as usize;
        let mut fastest: f64 = 0.0;
        for i in 0..steps {
            contact.apply(&mut body, &feet);
            body.predict(dt_s, 9.81);
            body.finish(dt_s);
            if i > steps / 2 {
                fastest = fastest.max(body.vel_ned_m_s.norm() + body.omega_frd_rad_s.norm() * 0.17);
            }
        }
        fastest
    }

    #[test]
    fn a_drone_rests_still_at_the_step_limit_and_chatters_well_beyond_it() {
        let p = crate::world::drone::DroneParams::x500();
        let feet = p.feet_frd_m.map(V3::from);
        let limit = Contact::new(&ground(0.6), p.mass_kg, 4, 9.81).step_limit_s(&V3::from(p.inertia_kg_m2), &feet);
        assert!(resting_speed(limit) < 1e-9, "at {limit} s: {}", resting_speed(limit));
        let beyond = 1.6 * limit / STEP_MARGIN;
        assert!(resting_speed(beyond) > 1e-3, "at {beyond} s: {}", resting_speed(beyond));
    }
}
