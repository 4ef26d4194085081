//! Direct Gauss-Newton solve of all cable constraints at once.
//!
//! One iteration linearises every segment `C_s = |p_b - p_a| - L_s` and solves
//! `(J W J^T + alpha/dt^2) dlambda = -C - alpha/dt^2 lambda` for all segments of all cables exactly.
//! Within one cable the matrix is tridiagonal (neighbouring segments share a node); cables couple
//! only through the load, i.e. through their last segments. So each cable is solved by the Thomas
//! algorithm twice (for its right-hand side and for a unit load at its last row), the N last
//! multipliers come from a small dense N x N system (the Schur complement on the load), and the
//! rest follows by back-substitution: O(N K + N^3) per iteration, exact for any mass ratio (a
//! 1.6 kg load on 1 g chain nodes, which Gauss-Seidel projection would leave stretched).
//! Multipliers are clamped so no segment pushes; slack segments drop out of the system.

use super::super::body::{RigidBody, V3};
use super::Cables;

/// Per-step buffers, sized once.
#[derive(Debug, Clone)]
pub struct Scratch {
    base_diag: Vec<f64>,
    base_off: Vec<f64>,
    base_s: Vec<f64>,
    diag: Vec<f64>,
    off: Vec<f64>,
    rhs: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    cprime: Vec<f64>,
    dlambda: Vec<f64>,
    r_drone: Vec<V3>,
    r_load: Vec<V3>,
    s_mat: Vec<f64>,
    m_mat: Vec<f64>,
    b: Vec<f64>,
    x: Vec<f64>,
}

impl Scratch {
    pub fn new(n: usize, k: usize) -> Self {
        Self {
            base_diag: vec![0.0; n * k],
            base_off: vec![0.0; n * k],
            base_s: vec![0.0; n * n],
            diag: vec![0.0; n * k],
            off: vec![0.0; n * k],
            rhs: vec![0.0; n * k],
            y: vec![0.0; n * k],
            z: vec![0.0; n * k],
            cprime: vec![0.0; n * k],
            dlambda: vec![0.0; n * k],
            r_drone: vec![V3::zeros(); n],
            r_load: vec![V3::zeros(); n],
            s_mat: vec![0.0; n * n],
            m_mat: vec![0.0; n * n],
            b: vec![0.0; n],
            x: vec![0.0; n],
        }
    }
}

/// Generalised inverse mass of a body for a unit pull along `dir` at world offset `r`, for the
/// world inverse inertia `inv_i`.
#[inline]
fn body_w(body: &RigidBody, inv_i: &nalgebra::Matrix3<f64>, r: &V3, dir: &V3) -> f64 {
    if body.held {
        return 0.0;
    }
    let rn = r.cross(dir);
    body.inv_mass() + rn.dot(&(inv_i * rn))
}

/// Solves `A x = b` for a symmetric positive definite `A` (n x n, row-major) by Cholesky, in place.
/// A non-positive pivot (a constraint with no mobility) gets a zero multiplier.
fn spd_solve(n: usize, a: &mut [f64], b: &mut [f64], x: &mut [f64]) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let d = if d > 1e-300 { d.sqrt() } else { 0.0 };
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = if d > 0.0 { s / d } else { 0.0 };
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        let d = a[i * n + i];
        b[i] = if d > 0.0 { s / d } else { 0.0 };
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * x[k];
        }
        let d = a[i * n + i];
        x[i] = if d > 0.0 { s / d } else { 0.0 };
    }
}

impl Cables {
    /// Projects drones, nodes and load onto the cable constraints (`iterations` quasi-Newton steps).
    ///
    /// Directions, lever arms and inertias are those at the start of the step (SHAKE); only the
    /// violations are re-evaluated each iteration. That keeps the matrix symmetric and the scheme
    /// symplectic, so an undamped system keeps its energy.
    pub(crate) fn solve(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, dt_s: f64, iterations: usize) {
        let (n, k) = (self.n, self.k);
        let alpha_t = self.compliance / (dt_s * dt_s);
        let w_node = if k > 1 { 1.0 / self.node_mass_kg } else { 0.0 };
        // Single-segment cables linearise once at the start of the step (SHAKE: symplectic, keeps
        // the energy of an undamped system). Chains re-linearise at every iterate (PBD): SHAKE is only
        // conditionally stable for the transverse waves of light nodes under tension, projection at
        // the current iterate is unconditionally stable at the price of some numerical damping.
        let shake = k == 1;
        self.linearize(drones, load, alpha_t, w_node, shake);
        let coupled = !load.held && n > 1;
        // Every step starts from zero multipliers. (Warm-starting chains from the last step's
        // tensions converges faster in steady flight but diverges after snaps on light chains.)
        self.lambda.iter_mut().for_each(|l| *l = 0.0);
        for iteration in 0..iterations {
            if !shake && iteration > 0 {
                self.linearize(drones, load, alpha_t, w_node, false);
            }
            // Violations at the current iterate and the active set.
            for (c, drone) in drones.iter().enumerate().take(n) {
                let mut a = drone.corrected_offset(&self.drone_attach_frd).1;
                for s in 0..k {
                    let i = c * k + s;
                    let b = if s + 1 == k {
                        load.corrected_offset(&self.load_attach_frd[c]).1
                    } else {
                        self.p_pos[c * (k - 1) + s]
                    };
                    let cval = (b - a).norm() - self.seg_len_m;
                    self.stretch_m[i] = cval;
                    let sc = &mut self.scratch;
                    // A segment that was taut last step stays in the system while it is within a
                    // hair of its length: its multiplier then settles it, instead of the active set
                    // flickering between iterations (the chain's light nodes make that costly).
                    let near = cval > -1e-3 * self.seg_len_m && self.taut_prev[i];
                    let active = sc.base_diag[i] > 1e-12 && (cval > 0.0 || self.lambda[i] < 0.0 || near);
                    self.active[i] = active;
                    if active {
                        sc.diag[i] = sc.base_diag[i];
                        sc.rhs[i] = -cval - alpha_t * self.lambda[i];
                    } else {
                        sc.diag[i] = 1.0;
                        sc.rhs[i] = 0.0;
                    }
                    a = b;
                }
                for s in 0..k.saturating_sub(1) {
                    let i = c * k + s;
                    self.scratch.off[i] = if self.active[i] && self.active[i + 1] {
                        self.scratch.base_off[i]
                    } else {
                        0.0
                    };
                }
            }
            // Thomas algorithm per cable for rhs (y) and the unit last row (z).
            for c in 0..n {
                let base = c * k;
                let sc = &mut self.scratch;
                let mut y_prev = 0.0;
                let mut z_prev = 0.0;
                for s in 0..k {
                    let i = base + s;
                    let (e_prev, cp_prev) = if s == 0 {
                        (0.0, 0.0)
                    } else {
                        (sc.off[i - 1], sc.cprime[i - 1])
                    };
                    let m = sc.diag[i] - e_prev * cp_prev;
                    sc.cprime[i] = if s + 1 < k { sc.off[i] / m } else { 0.0 };
                    let unit = if s + 1 == k { 1.0 } else { 0.0 };
                    sc.y[i] = (sc.rhs[i] - e_prev * y_prev) / m;
                    sc.z[i] = (unit - e_prev * z_prev) / m;
                    y_prev = sc.y[i];
                    z_prev = sc.z[i];
                }
                for s in (0..k.saturating_sub(1)).rev() {
                    let i = base + s;
                    sc.y[i] -= sc.cprime[i] * sc.y[i + 1];
                    sc.z[i] -= sc.cprime[i] * sc.z[i + 1];
                }
            }
            // The last segments' multipliers from the Schur complement on the load:
            // (I + Z S) x = y with Z = diag(z_last), symmetric as (Z^-1 + S) x = Z^-1 y.
            if coupled {
                let sc = &mut self.scratch;
                for c in 0..n {
                    let ic = c * k + k - 1;
                    let zinv = 1.0 / sc.z[ic];
                    for c2 in 0..n {
                        let ic2 = c2 * k + k - 1;
                        let sv = if self.active[ic] && self.active[ic2] {
                            sc.base_s[c * n + c2]
                        } else {
                            0.0
                        };
                        sc.s_mat[c * n + c2] = sv;
                        sc.m_mat[c * n + c2] = if c == c2 { zinv } else { sv };
                    }
                    sc.b[c] = sc.y[ic] * zinv;
                }
                spd_solve(n, &mut sc.m_mat, &mut sc.b, &mut sc.x);
            }
            for c in 0..n {
                let sigma = if coupled {
                    (0..n)
                        .map(|c2| self.scratch.s_mat[c * n + c2] * self.scratch.x[c2])
                        .sum()
                } else {
                    0.0
                };
                for s in 0..k {
                    let i = c * k + s;
                    let dl = if self.active[i] {
                        self.scratch.y[i] - self.scratch.z[i] * sigma
                    } else {
                        0.0
                    };
                    // Tension only: the accumulated multiplier stays <= 0.
                    let new = (self.lambda[i] + dl).min(0.0);
                    self.scratch.dlambda[i] = new - self.lambda[i];
                    self.lambda[i] = new;
                }
            }
            self.apply(drones, load, w_node);
        }
        for i in 0..n * k {
            self.taut_prev[i] = self.lambda[i] < 0.0;
        }
        for d in drones.iter_mut() {
            d.commit();
        }
        load.commit();
    }

    /// Directions, lever arms and the constant parts of the system matrix, at the start of the step
    /// (`at_start`) or at the current iterate.
    fn linearize(&mut self, drones: &[RigidBody], load: &RigidBody, alpha_t: f64, w_node: f64, at_start: bool) {
        let (n, k) = (self.n, self.k);
        // Lever arm and attachment position at the start of the step or at the current iterate.
        let frames = |b: &RigidBody, attach: &V3| {
            if at_start {
                let r = b.prev_rot * attach;
                (r, b.prev_pos + r)
            } else {
                b.corrected_offset(attach)
            }
        };
        let load_inv_i = load.prev_inv_inertia_world;
        for (c, drone) in drones.iter().enumerate().take(n) {
            let drone_inv_i = drone.prev_inv_inertia_world;
            let sc = &mut self.scratch;
            let (r_d, mut a) = frames(drone, &self.drone_attach_frd);
            let (r_l, load_point) = frames(load, &self.load_attach_frd[c]);
            sc.r_drone[c] = r_d;
            sc.r_load[c] = r_l;
            for s in 0..k {
                let i = c * k + s;
                let b = if s + 1 == k {
                    load_point
                } else if at_start {
                    self.p_prev[c * (k - 1) + s]
                } else {
                    self.p_pos[c * (k - 1) + s]
                };
                let d = b - a;
                let len = d.norm();
                if len > 1e-9 {
                    let dir = d / len;
                    self.dir[i] = dir;
                    let wa = if s == 0 {
                        body_w(drone, &drone_inv_i, &sc.r_drone[c], &dir)
                    } else {
                        w_node
                    };
                    let wb = if s + 1 == k {
                        body_w(load, &load_inv_i, &sc.r_load[c], &dir)
                    } else {
                        w_node
                    };
                    sc.base_diag[i] = wa + wb + alpha_t;
                } else {
                    sc.base_diag[i] = 0.0;
                }
                a = b;
            }
            for s in 0..k.saturating_sub(1) {
                let i = c * k + s;
                sc.base_off[i] = -w_node * self.dir[i].dot(&self.dir[i + 1]);
            }
        }
        if !load.held && n > 1 {
            let inv_m = load.inv_mass();
            for c in 0..n {
                let ic = c * k + k - 1;
                for c2 in 0..n {
                    let ic2 = c2 * k + k - 1;
                    let (nc, nc2) = (self.dir[ic], self.dir[ic2]);
                    let rn1 = self.scratch.r_load[c].cross(&nc);
                    let rn2 = self.scratch.r_load[c2].cross(&nc2);
                    self.scratch.base_s[c * n + c2] = if c == c2 {
                        0.0
                    } else {
                        inv_m * nc.dot(&nc2) + rn1.dot(&(load_inv_i * rn2))
                    };
                }
            }
        }
    }

    /// Moves bodies and nodes by the multiplier increments of the last solve.
    fn apply(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, w_node: f64) {
        let inv_i = |b: &RigidBody| b.prev_inv_inertia_world;
        let (n, k) = (self.n, self.k);
        let mut load_dx = V3::zeros();
        let mut load_dth = V3::zeros();
        let load_inv_i = inv_i(load);
        for (c, drone) in drones.iter_mut().enumerate().take(n) {
            let base = c * k;
            let dl0 = self.scratch.dlambda[base];
            if dl0 != 0.0 && !drone.held {
                let g = -self.dir[base];
                let r = self.scratch.r_drone[c];
                let dx = g * (drone.inv_mass() * dl0);
                let dth = inv_i(drone) * r.cross(&g) * dl0;
                drone.apply_correction(&dx, &dth);
            }
            let il = base + k - 1;
            let dll = self.scratch.dlambda[il];
            if dll != 0.0 && !load.held {
                let g = self.dir[il];
                load_dx += g * (load.inv_mass() * dll);
                load_dth += load_inv_i * self.scratch.r_load[c].cross(&g) * dll;
            }
            for j in 1..k {
                let (sa, sb) = (base + j - 1, base + j);
                let dx = (self.dir[sa] * self.scratch.dlambda[sa] - self.dir[sb] * self.scratch.dlambda[sb]) * w_node;
                self.p_pos[c * (k - 1) + j - 1] += dx;
            }
        }
        if load_dx != V3::zeros() || load_dth != V3::zeros() {
            load.apply_correction(&load_dx, &load_dth);
        }
    }

    /// Implicit axial damping of elastic segments, then the tensions and end forces of the step.
    pub(crate) fn damp_and_report(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, dt_s: f64) {
        let (n, k) = (self.n, self.k);
        let w_node = if k > 1 && self.node_mass_kg > 0.0 {
            1.0 / self.node_mass_kg
        } else {
            0.0
        };
        let damp = self.compliance > 0.0 && self.damping_ratio > 0.0;
        for (c, drone) in drones.iter_mut().enumerate().take(n) {
            let r_d = drone.rot * self.drone_attach_frd;
            let r_l = load.rot * self.load_attach_frd[c];
            for s in 0..k {
                let i = c * k + s;
                self.damp_impulse[i] = 0.0;
                if !damp || !self.active[i] {
                    continue;
                }
                let dir = self.dir[i];
                let (va, wa) = if s == 0 {
                    (
                        drone.point_velocity(&r_d),
                        body_w(drone, &drone.inv_inertia_world, &r_d, &dir),
                    )
                } else {
                    (self.p_vel[c * (k - 1) + s - 1], w_node)
                };
                let (vb, wb) = if s + 1 == k {
                    (
                        load.point_velocity(&r_l),
                        body_w(load, &load.inv_inertia_world, &r_l, &dir),
                    )
                } else {
                    (self.p_vel[c * (k - 1) + s], w_node)
                };
                let w = wa + wb;
                if w < 1e-12 {
                    continue;
                }
                let c_s = 2.0 * self.damping_ratio * (1.0 / (self.compliance * w)).sqrt();
                let v_rel = (vb - va).dot(&dir);
                let p = -v_rel / (w + 1.0 / (c_s * dt_s));
                self.damp_impulse[i] = p;
                // Impulse p along dir on b, -p on a.
                if s == 0 {
                    apply_impulse(drone, &r_d, &(-dir * p));
                } else {
                    self.p_vel[c * (k - 1) + s - 1] -= dir * (p * w_node);
                }
                if s + 1 == k {
                    apply_impulse(load, &r_l, &(dir * p));
                } else {
                    self.p_vel[c * (k - 1) + s] += dir * (p * w_node);
                }
            }
        }
        for c in 0..n {
            let t = |i: usize| (-self.lambda[i] / (dt_s * dt_s) - self.damp_impulse[i] / dt_s).max(0.0);
            let (i0, il) = (c * k, c * k + k - 1);
            let (t0, tl) = (
                if self.active[i0] { t(i0) } else { 0.0 },
                if self.active[il] { t(il) } else { 0.0 },
            );
            let f_drone = self.dir[i0] * t0;
            let f_load = -self.dir[il] * tl;
            self.tensions[c] = super::CableTension {
                drone_end_n: t0,
                load_end_n: tl,
                force_on_drone_ned_n: [f_drone.x, f_drone.y, f_drone.z],
                force_on_load_ned_n: [f_load.x, f_load.y, f_load.z],
                taut: (0..k).any(|s| self.active[c * k + s] && t(c * k + s) > 0.0),
            };
        }
    }
}

/// Velocity change of a body from an impulse at world offset `r`.
fn apply_impulse(body: &mut RigidBody, r: &V3, impulse: &V3) {
    if body.held {
        return;
    }
    body.vel_ned_m_s += impulse * body.inv_mass();
    let dw_world = body.inv_inertia_world * r.cross(impulse);
    body.omega_frd_rad_s += body.rot.transpose() * dw_world;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spd_solve_matches_a_known_system() {
        let mut m = vec![2.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 4.0];
        let mut b = vec![3.0, 5.0, 5.0];
        let mut x = vec![0.0; 3];
        spd_solve(3, &mut m, &mut b, &mut x);
        for (v, want) in x.iter().zip([1.0, 1.0, 1.0]) {
            assert!((v - want).abs() < 1e-12, "{x:?}");
        }
    }
}
