//! Ground contact at z = 0 (NED): a stiff spring-damper per contact point and regularised Coulomb
//! friction. The stiffness is set from the body's weight so it rests with a small, fixed compression,
//! which keeps the contact frequency well inside the step's stability limit.

use super::body::{RigidBody, V3};
use super::config::GroundConfig;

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
        }
    }

    /// Records how far the contact points reach, so a body far above the ground costs one compare.
    pub fn reaching(mut self, points_frd: &[V3]) -> Self {
        self.reach_m = points_frd.iter().map(|p| p.norm()).fold(0.0, f64::max);
        self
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
