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

use super::super::body::{RigidBody, V3, is_zero};
use super::Cables;

/// One segment's linearisation, multipliers and solver state.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Segment {
    /// Unit direction from the drone-side node to the load-side node (at the linearisation).
    pub(crate) dir: V3,
    /// Accumulated multiplier of the step (<= 0: tension only) and its last increment.
    pub(crate) lambda: f64,
    dlambda: f64,
    /// Diagonal of `J W J^T + alpha/dt^2` (the coupling to the next segment, through their
    /// shared node, is taken as the sweep reaches it).
    base_diag: f64,
    // Thomas sweep: modified super-diagonal, solutions for the right-hand side and the unit last row.
    cprime: f64,
    y: f64,
    z: f64,
    /// Violation `|p_b - p_a| - L` at the last iterate, m.
    pub(crate) stretch_m: f64,
    pub(crate) damp_impulse: f64,
    pub(crate) active: bool,
    pub(crate) taut_prev: bool,
}

impl Default for Segment {
    fn default() -> Self {
        Self {
            dir: V3::z(),
            lambda: 0.0,
            dlambda: 0.0,
            base_diag: 0.0,
            cprime: 0.0,
            y: 0.0,
            z: 0.0,
            stretch_m: 0.0,
            damp_impulse: 0.0,
            active: false,
            taut_prev: false,
        }
    }
}

/// One cable's lever terms at its two ends, from the linearisation.
#[derive(Debug, Clone, Copy, Default)]
struct Levers {
    /// World offsets of the attachments from the drone's and the load's centres of mass.
    r_drone: V3,
    r_load: V3,
    /// Single-segment cables: the drone's inverse inertia times its lever arm cross direction.
    irn_drone: V3,
    /// At the load: lever arm cross direction, and the load's inverse inertia times it.
    rn_load: V3,
    irn_load: V3,
}

/// Per-cable and per-load buffers, sized once.
#[derive(Debug, Clone)]
pub struct Scratch {
    levers: Vec<Levers>,
    base_s: Vec<f64>,
    s_mat: Vec<f64>,
    m_mat: Vec<f64>,
    b: Vec<f64>,
    x: Vec<f64>,
}

impl Scratch {
    pub fn new(n: usize) -> Self {
        Self {
            levers: vec![Levers::default(); n],
            base_s: vec![0.0; n * n],
            s_mat: vec![0.0; n * n],
            m_mat: vec![0.0; n * n],
            b: vec![0.0; n],
            x: vec![0.0; n],
        }
    }
}

/// Generalised inverse mass of a body for a unit pull along `dir` at world offset `r` (zero for a
/// held body, whose inverses are).
#[inline]
fn body_w(body: &RigidBody, r: &V3, dir: &V3) -> f64 {
    let rn = r.cross(dir);
    body.step_inv_mass + rn.dot(&(body.inv_inertia_world * rn))
}

/// Solves `A x = b` for a symmetric positive definite `A` (n x n, row-major) by an LDL^T
/// factorisation in place (the strict lower triangle of `a` becomes L, `b` the forward solution).
/// LDL^T rather than Cholesky: no square roots, so the chain of pivots is a division each, which
/// is the solve's latency. A non-positive pivot (a constraint with no mobility) gets a zero
/// multiplier.
fn spd_solve(n: usize, a: &mut [f64], b: &mut [f64], x: &mut [f64]) {
    // The formations people fly, sized at compile time: the loops unroll and lose their bounds
    // checks (the 3-drone solve took 360 instructions a step, most of them loop overhead).
    match n {
        2 => ldl_solve(2, a, b, x),
        3 => ldl_solve(3, a, b, x),
        4 => ldl_solve(4, a, b, x),
        _ => ldl_solve(n, a, b, x),
    }
}

/// [`spd_solve`]'s factorisation and substitutions, inlined into each size it is called with.
#[inline(always)]
fn ldl_solve(n: usize, a: &mut [f64], b: &mut [f64], x: &mut [f64]) {
    let (a, b, x) = (&mut a[..n * n], &mut b[..n], &mut x[..n]);
    let mut pivot = [0.0; crate::world::MAX_DRONES];
    // Reciprocal pivots (0 for a dropped one): one division per row serves every use of it.
    let mut inv_pivot = [0.0; crate::world::MAX_DRONES];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k] * pivot[k];
        }
        let inv_d = if d > 1e-300 { 1.0 / d } else { 0.0 };
        pivot[j] = d;
        inv_pivot[j] = inv_d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k] * pivot[k];
            }
            a[i * n + j] = s * inv_d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s;
    }
    for i in (0..n).rev() {
        let mut s = b[i] * inv_pivot[i];
        for k in i + 1..n {
            s -= a[k * n + i] * x[k];
        }
        x[i] = s;
    }
}

impl Segment {
    /// The active-set rule for the violation just measured into `stretch_m`. A segment that was
    /// taut last step stays in the system while it is within a hair (`near_m` < 0) of its length:
    /// its multiplier then settles it, instead of the active set flickering between iterations
    /// (the chain's light nodes make that costly).
    #[inline]
    fn update_active(&mut self, near_m: f64) {
        let near = self.stretch_m > near_m && self.taut_prev;
        self.active = self.base_diag > 1e-12 && (self.stretch_m > 0.0 || self.lambda < 0.0 || near);
    }

    /// Adds the increment `dl` to the multiplier, clamped to tension only (the accumulated
    /// multiplier stays <= 0); keeps and returns the increment actually taken.
    #[inline]
    fn accumulate(&mut self, dl: f64) -> f64 {
        let new = (self.lambda + dl).min(0.0);
        self.dlambda = new - self.lambda;
        self.lambda = new;
        self.dlambda
    }
}

/// The Thomas algorithm's forward sweep over one cable's rows, in order.
#[derive(Debug, Clone, Copy, Default)]
struct Sweep {
    /// The previous row's coupling to this one, its modified super-diagonal and solution.
    e_prev: f64,
    cp_prev: f64,
    y_prev: f64,
}

impl Sweep {
    /// Sweeps `seg`'s row, whose coupling to the next row is `off`; keeps c' and y in `seg` and
    /// returns the reciprocal of the modified diagonal (one division serves y, c' and z).
    #[inline(always)]
    fn row(&mut self, seg: &mut Segment, alpha_t: f64, off: f64) -> f64 {
        let (diag, rhs) = if seg.active {
            (seg.base_diag, -seg.stretch_m - alpha_t * seg.lambda)
        } else {
            (1.0, 0.0)
        };
        let inv_m = 1.0 / (diag - self.e_prev * self.cp_prev);
        let y = (rhs - self.e_prev * self.y_prev) * inv_m;
        let cp = off * inv_m;
        seg.cprime = cp;
        seg.y = y;
        *self = Self {
            e_prev: off,
            cp_prev: cp,
            y_prev: y,
        };
        inv_m
    }
}

/// Each cable's index, segments (`k` of them), drone and load attachment point (FRD).
#[inline]
fn per_cable<'a>(
    segs: &'a mut [Segment],
    k: usize,
    drones: &'a [RigidBody],
    load_attach_frd: &'a [V3],
) -> impl Iterator<Item = (usize, &'a mut [Segment], &'a RigidBody, &'a V3)> {
    segs.chunks_exact_mut(k)
        .zip(drones)
        .zip(load_attach_frd)
        .enumerate()
        .map(|(c, ((segs, drone), attach))| (c, segs, drone, attach))
}

/// The load's coupling of the last segments of different cables (the off-diagonal of the Schur
/// complement on the load), from the directions and load lever terms of the linearisation; `segs`
/// holds `k` segments per cable.
#[inline(always)]
fn schur_base(sc: &mut Scratch, segs: &[Segment], n: usize, k: usize, load_inv_m: f64) {
    let km1 = k - 1;
    let lasts = || segs.chunks_exact(k).map(|cable| cable[km1].dir).zip(&sc.levers);
    for (c, (row, (nc, lev))) in sc.base_s.chunks_exact_mut(n).zip(lasts()).enumerate() {
        for (c2, (out, (nc2, lev2))) in row.iter_mut().zip(lasts()).enumerate() {
            *out = if c == c2 {
                0.0
            } else {
                load_inv_m * nc.dot(&nc2) + lev.rn_load.dot(&lev2.irn_load)
            };
        }
    }
}

impl Cables {
    /// Projects drones, nodes and load onto the cable constraints (`iterations` Gauss-Newton steps).
    ///
    /// Chains re-linearise at every iterate (PBD): SHAKE (see [`Cables::solve_single`]) is only
    /// conditionally stable for the transverse waves of light nodes under tension, projection at
    /// the current iterate is unconditionally stable at the price of some numerical damping.
    pub(crate) fn solve(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, dt_s: f64, iterations: usize) {
        if self.k == 1 {
            self.solve_single(drones, load, dt_s, iterations);
            return;
        }
        let (n, k) = (self.n, self.k);
        let alpha_t = self.compliance / (dt_s * dt_s);
        let w_node = 1.0 / self.node_mass_kg;
        let coupled = !load.held && n > 1;
        // Every step starts from zero multipliers. (Warm-starting chains from the last step's
        // tensions converges faster in steady flight but diverges after snaps on light chains.)
        for seg in &mut self.segs {
            seg.lambda = 0.0;
        }
        let km1 = k - 1;
        let near_m = -1e-3 * self.seg_len_m;
        for _ in 0..iterations {
            // Linearising at the current iterate also measures its violations, and the Thomas
            // sweeps run on the rows as they come.
            self.linearize_and_sweep(drones, load, alpha_t, w_node, near_m);
            // The last segments' multipliers from the Schur complement on the load:
            // (I + Z S) x = y with Z = diag(z_last), symmetric as (Z^-1 + S) x = Z^-1 y.
            if coupled {
                let sc = &mut self.scratch;
                for c in 0..n {
                    let last = &self.segs[c * k + km1];
                    let zinv = 1.0 / last.z;
                    let row = c * n..(c + 1) * n;
                    let s_row = &mut sc.s_mat[row.clone()];
                    let m_row = &mut sc.m_mat[row.clone()];
                    let base_row = &sc.base_s[row];
                    for (c2, ((sv_out, m_out), base)) in
                        s_row.iter_mut().zip(m_row.iter_mut()).zip(base_row).enumerate()
                    {
                        let sv = if last.active && self.segs[c2 * k + km1].active {
                            *base
                        } else {
                            0.0
                        };
                        *sv_out = sv;
                        *m_out = if c == c2 { zinv } else { sv };
                    }
                    sc.b[c] = last.y * zinv;
                }
                spd_solve(n, &mut sc.m_mat, &mut sc.b, &mut sc.x);
            }
            self.accumulate_and_apply(drones, load, w_node, coupled);
        }
        self.finish_step(drones, load);
    }

    /// [`Cables::solve`] for single-segment cables (`taut`, `elastic`): the system is the N x N
    /// matrix on the N multipliers itself (no nodes, no Thomas sweeps), with every lever-arm
    /// product kept for the corrections.
    ///
    /// Directions, lever arms and inertias are those at the start of the step (SHAKE); only the
    /// violations are re-evaluated each iteration. That keeps the matrix symmetric and the scheme
    /// symplectic, so an undamped system keeps its energy.
    fn solve_single(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, dt_s: f64, iterations: usize) {
        let n = self.n;
        let alpha_t = self.compliance / (dt_s * dt_s);
        let load_inv_i = load.inv_inertia_world;
        let load_inv_m = load.step_inv_mass;
        let drones = &mut drones[..n];
        let segs = &mut self.segs[..n];
        let sc = &mut self.scratch;
        let (seg_len_m, drone_attach) = (self.seg_len_m, self.drone_attach_frd);
        // Cables hooked at the drones' centres of mass (the default) have no lever on them.
        let drone_lever = !is_zero(&drone_attach);
        // The directions of all cables first: their lengths are the setup's latency, and in a loop
        // of their own the cables' chains overlap.
        let cables = segs.iter_mut().zip(sc.levers.iter_mut()).zip(drones.iter());
        for (((seg, lev), drone), attach) in cables.zip(&self.load_attach_frd) {
            lev.r_drone = if drone_lever {
                drone.prev_rot * drone_attach
            } else {
                V3::zeros()
            };
            lev.r_load = load.prev_rot * attach;
            let d = (load.prev_pos + lev.r_load) - (drone.prev_pos + lev.r_drone);
            let len = d.norm();
            seg.lambda = 0.0;
            // A cable of zero length has no direction, and no row in the system.
            seg.dir = if len > 1e-9 { d * (1.0 / len) } else { V3::zeros() };
        }
        let cables = segs.iter_mut().zip(sc.levers.iter_mut()).zip(drones.iter());
        for ((seg, lev), drone) in cables {
            let dir = seg.dir;
            let (rn_d, irn_d) = if drone_lever {
                let rn_d = lev.r_drone.cross(&dir);
                (rn_d, drone.inv_inertia_world * rn_d)
            } else {
                (V3::zeros(), V3::zeros())
            };
            let rn_l = lev.r_load.cross(&dir);
            let irn_l = load_inv_i * rn_l;
            // Held bodies have zero inverse mass and inertia, so they add no mobility.
            seg.base_diag = if is_zero(&dir) {
                0.0
            } else {
                drone.step_inv_mass + rn_d.dot(&irn_d) + load_inv_m + rn_l.dot(&irn_l) + alpha_t
            };
            lev.irn_drone = irn_d;
            lev.rn_load = rn_l;
            lev.irn_load = irn_l;
        }
        let coupled = !load.held && n > 1;
        if coupled {
            schur_base(sc, segs, n, 1, load_inv_m);
        }
        let near_m = -1e-3 * self.seg_len_m;
        for _ in 0..iterations {
            // Violations at the current iterate, the active set and the right-hand side.
            let rows = segs.iter_mut().zip(sc.b.iter_mut()).zip(drones.iter());
            for (((seg, rhs), drone), attach) in rows.zip(&self.load_attach_frd) {
                let a = if drone_lever {
                    drone.corrected_offset(&drone_attach).1
                } else {
                    drone.corrected_position()
                };
                let b = load.corrected_offset(attach).1;
                seg.stretch_m = (b - a).norm() - seg_len_m;
                seg.update_active(near_m);
                *rhs = if seg.active {
                    -seg.stretch_m - alpha_t * seg.lambda
                } else {
                    0.0
                };
            }
            if coupled {
                // Inactive rows are identity rows with a zero right-hand side and no coupling.
                let rows = sc.m_mat.chunks_exact_mut(n).zip(sc.base_s.chunks_exact(n));
                for (c, ((m_row, base_row), seg)) in rows.zip(segs.iter()).enumerate() {
                    for (c2, ((m, base), seg2)) in m_row.iter_mut().zip(base_row).zip(segs.iter()).enumerate() {
                        *m = if c == c2 {
                            if seg.active { seg.base_diag } else { 1.0 }
                        } else if seg.active && seg2.active {
                            *base
                        } else {
                            0.0
                        };
                    }
                }
                spd_solve(n, &mut sc.m_mat, &mut sc.b, &mut sc.x);
            } else {
                for (x, (b, seg)) in sc.x.iter_mut().zip(sc.b.iter().zip(segs.iter())) {
                    *x = if seg.active { b / seg.base_diag } else { 0.0 };
                }
            }
            let mut load_dx = V3::zeros();
            let mut load_dth = V3::zeros();
            let cables = segs.iter_mut().zip(drones.iter_mut()).zip(sc.levers.iter().zip(&sc.x));
            for ((seg, drone), (lev, x)) in cables {
                let dl = seg.accumulate(if seg.active { *x } else { 0.0 });
                if dl == 0.0 {
                    continue;
                }
                // The drone end is pulled along -dir, the load end along +dir.
                drone.apply_correction(&(seg.dir * (-drone.step_inv_mass * dl)), &(lev.irn_drone * -dl));
                load_dx += seg.dir * (load_inv_m * dl);
                load_dth += lev.irn_load * dl;
            }
            if !is_zero(&load_dx) || !is_zero(&load_dth) {
                load.apply_correction(&load_dx, &load_dth);
            }
        }
        self.finish_step(drones, load);
    }

    /// Directions, lever arms, violations and the constant parts of the system matrix of a chain at
    /// the current iterate, the active set, and the Thomas algorithm on each cable's tridiagonal
    /// rows for the right-hand side (y) and the unit last row (z). One pass per cable: row s is
    /// swept as soon as segment s + 1, which couples to it, is linearised. Inactive rows are
    /// identity rows with a zero right-hand side and no coupling.
    fn linearize_and_sweep(&mut self, drones: &[RigidBody], load: &RigidBody, alpha_t: f64, w_node: f64, near_m: f64) {
        let km1 = self.k - 1;
        let seg_len_m = self.seg_len_m;
        let load_inv_i = load.inv_inertia_world;
        let load_inv_m = load.step_inv_mass;
        let sc = &mut self.scratch;
        for (c, segs, drone, load_attach) in per_cable(&mut self.segs, self.k, drones, &self.load_attach_frd) {
            let nodes = &self.p_pos[c * km1..(c + 1) * km1];
            let (r_d, mut a) = drone.corrected_offset(&self.drone_attach_frd);
            let (r_l, load_point) = load.corrected_offset(load_attach);
            sc.levers[c].r_drone = r_d;
            sc.levers[c].r_load = r_l;
            let mut sweep = Sweep::default();
            let mut last_ok = false;
            for s in 0..=km1 {
                let b = if s == km1 { load_point } else { nodes[s] };
                let seg = &mut segs[s];
                let d = b - a;
                let len = d.norm();
                seg.stretch_m = len - seg_len_m;
                if len > 1e-9 {
                    let dir = d * (1.0 / len);
                    seg.dir = dir;
                    let wa = if s == 0 { body_w(drone, &r_d, &dir) } else { w_node };
                    // The load's share of the last segment is added below, with its lever terms.
                    seg.base_diag = if s == km1 { wa } else { wa + w_node + alpha_t };
                    last_ok = s == km1;
                } else {
                    seg.base_diag = 0.0;
                }
                a = b;
                if s == km1 {
                    // The load end: n x (I^-1 (r x n)) serves both the diagonal and the Schur
                    // coupling.
                    let rn = r_l.cross(&seg.dir);
                    let irn = load_inv_i * rn;
                    sc.levers[c].rn_load = rn;
                    sc.levers[c].irn_load = irn;
                    if last_ok {
                        let wb = load_inv_m + rn.dot(&irn);
                        seg.base_diag = seg.base_diag + wb + alpha_t;
                    }
                }
                seg.update_active(near_m);
                if s > 0 {
                    let (before, after) = segs.split_at_mut(s);
                    let (prev, seg) = (&mut before[s - 1], &after[0]);
                    let off = if prev.active && seg.active {
                        -w_node * prev.dir.dot(&seg.dir)
                    } else {
                        0.0
                    };
                    sweep.row(prev, alpha_t, off);
                }
            }
            // The unit right-hand side sits in the last row only.
            let last = &mut segs[km1];
            last.z = sweep.row(last, alpha_t, 0.0);
            let (mut y_next, mut z_next) = (last.y, last.z);
            for seg in segs[..km1].iter_mut().rev() {
                seg.y -= seg.cprime * y_next;
                seg.z = -(seg.cprime * z_next);
                (y_next, z_next) = (seg.y, seg.z);
            }
        }
        if !load.held && self.n > 1 {
            schur_base(sc, &self.segs, self.n, self.k, load_inv_m);
        }
    }

    /// Closes a step: remembers which segments ended taut (the active-set rule's hysteresis) and
    /// folds the corrections into the bodies.
    #[inline]
    fn finish_step(&mut self, drones: &mut [RigidBody], load: &mut RigidBody) {
        for seg in &mut self.segs {
            seg.taut_prev = seg.lambda < 0.0;
        }
        for d in drones.iter_mut() {
            d.commit();
        }
        load.commit();
    }

    /// Takes each segment's multiplier increment (the cable's own solution less the load's coupling
    /// through the Schur solution) and moves bodies and nodes by it.
    fn accumulate_and_apply(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, w_node: f64, coupled: bool) {
        let (n, k) = (self.n, self.k);
        let km1 = k - 1;
        let mut load_dx = V3::zeros();
        let mut load_dth = V3::zeros();
        let load_inv_i = load.inv_inertia_world;
        let load_inv_m = load.step_inv_mass;
        let cables = self.segs.chunks_exact_mut(k).zip(drones.iter_mut());
        for (c, (segs, drone)) in cables.enumerate() {
            let sigma: f64 = if coupled {
                let row = &self.scratch.s_mat[c * n..(c + 1) * n];
                row.iter().zip(&self.scratch.x).map(|(s, x)| s * x).sum()
            } else {
                0.0
            };
            let nodes = &mut self.p_pos[c * km1..(c + 1) * km1];
            let mut prev: Option<&Segment> = None;
            for (s, seg) in segs.iter_mut().enumerate() {
                seg.accumulate(if seg.active { seg.y - seg.z * sigma } else { 0.0 });
                if let Some(sa) = prev {
                    nodes[s - 1] += (sa.dir * sa.dlambda - seg.dir * seg.dlambda) * w_node;
                }
                prev = Some(seg);
            }
            let dl0 = segs[0].dlambda;
            if dl0 != 0.0 && !drone.held {
                let g = -segs[0].dir;
                let r = self.scratch.levers[c].r_drone;
                let dx = g * (drone.step_inv_mass * dl0);
                let dth = drone.inv_inertia_world * r.cross(&g) * dl0;
                drone.apply_correction(&dx, &dth);
            }
            let dll = segs[km1].dlambda;
            if dll != 0.0 && !load.held {
                let g = segs[km1].dir;
                load_dx += g * (load_inv_m * dll);
                load_dth += load_inv_i * self.scratch.levers[c].r_load.cross(&g) * dll;
            }
        }
        if !is_zero(&load_dx) || !is_zero(&load_dth) {
            load.apply_correction(&load_dx, &load_dth);
        }
    }

    /// Implicit axial damping of elastic segments, then the tensions and end forces of the step.
    pub(crate) fn damp_and_report(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, dt_s: f64) {
        // Without damping every damper impulse stays at its initial zero.
        if self.compliance > 0.0 && self.damping_ratio > 0.0 {
            self.damp(drones, load, dt_s);
        }
        self.report_tensions(dt_s);
    }

    /// Implicit axial damping of elastic segments, in order from each drone to the load.
    fn damp(&mut self, drones: &mut [RigidBody], load: &mut RigidBody, dt_s: f64) {
        let k = self.k;
        let km1 = k - 1;
        let w_node = if k > 1 && self.node_mass_kg > 0.0 {
            1.0 / self.node_mass_kg
        } else {
            0.0
        };
        // Interior segments all see the same mobility, so their damper is the same.
        let c_of = |w: f64| 2.0 * self.damping_ratio * (1.0 / (self.compliance * w)).sqrt();
        let w_interior = w_node + w_node;
        let inv_denom_interior = 1.0 / (w_interior + 1.0 / (c_of(w_interior) * dt_s));
        let cables = self.segs.chunks_exact_mut(k).zip(drones.iter_mut());
        for (c, (segs, drone)) in cables.enumerate() {
            let vel = &mut self.p_vel[c * km1..(c + 1) * km1];
            let r_d = drone.rot * self.drone_attach_frd;
            let r_l = load.rot * self.load_attach_frd[c];
            // The segments at the bodies, with their lever arms; interior ones are node to node.
            let damp_end =
                |s: usize, seg: &mut Segment, drone: &mut RigidBody, load: &mut RigidBody, vel: &mut [V3]| {
                    seg.damp_impulse = 0.0;
                    if !seg.active {
                        return;
                    }
                    let dir = seg.dir;
                    let (va, wa) = if s == 0 {
                        (drone.point_velocity(&r_d), body_w(drone, &r_d, &dir))
                    } else {
                        (vel[s - 1], w_node)
                    };
                    let (vb, wb) = if s == km1 {
                        (load.point_velocity(&r_l), body_w(load, &r_l, &dir))
                    } else {
                        (vel[s], w_node)
                    };
                    let w = wa + wb;
                    if w < 1e-12 {
                        return;
                    }
                    let v_rel = (vb - va).dot(&dir);
                    let p = -v_rel / (w + 1.0 / (c_of(w) * dt_s));
                    seg.damp_impulse = p;
                    // Impulse p along dir on b, -p on a.
                    if s == 0 {
                        apply_impulse(drone, &r_d, &(-dir * p));
                    } else {
                        vel[s - 1] -= dir * (p * w_node);
                    }
                    if s == km1 {
                        apply_impulse(load, &r_l, &(dir * p));
                    } else {
                        vel[s] += dir * (p * w_node);
                    }
                };
            // In order from the drone to the load: each impulse sees the previous ones.
            let Some((first, rest)) = segs.split_first_mut() else {
                continue;
            };
            damp_end(0, first, drone, load, vel);
            let Some((last, interior)) = rest.split_last_mut() else {
                continue;
            };
            for (j, seg) in interior.iter_mut().enumerate() {
                seg.damp_impulse = 0.0;
                if !seg.active || w_interior < 1e-12 {
                    continue;
                }
                let dir = seg.dir;
                let v_rel = (vel[j + 1] - vel[j]).dot(&dir);
                let p = -v_rel * inv_denom_interior;
                seg.damp_impulse = p;
                vel[j] -= dir * (p * w_node);
                vel[j + 1] += dir * (p * w_node);
            }
            damp_end(km1, last, drone, load, vel);
        }
    }

    /// Tensions and end forces of the step, from the multipliers and damper impulses.
    fn report_tensions(&mut self, dt_s: f64) {
        let km1 = self.k - 1;
        let (inv_dt, inv_dt2) = (1.0 / dt_s, 1.0 / (dt_s * dt_s));
        for (segs, out) in self.segs.chunks_exact(self.k).zip(&mut self.tensions) {
            let t = |seg: &Segment| (-seg.lambda * inv_dt2 - seg.damp_impulse * inv_dt).max(0.0);
            let (first, last) = (&segs[0], &segs[km1]);
            let interior = segs.get(1..km1).unwrap_or_default();
            let t0 = if first.active { t(first) } else { 0.0 };
            let tl = if last.active { t(last) } else { 0.0 };
            let f_drone = first.dir * t0;
            let f_load = -last.dir * tl;
            *out = super::CableTension {
                drone_end_n: t0,
                load_end_n: tl,
                force_on_drone_ned_n: [f_drone.x, f_drone.y, f_drone.z],
                force_on_load_ned_n: [f_load.x, f_load.y, f_load.z],
                // The end segments' tensions are at hand; only the interior ones remain to look at.
                taut: t0 > 0.0 || tl > 0.0 || interior.iter().any(|seg| seg.active && t(seg) > 0.0),
            };
        }
    }
}

/// Velocity change of a body from an impulse at world offset `r` (none for a held body, whose
/// inverses are zero).
fn apply_impulse(body: &mut RigidBody, r: &V3, impulse: &V3) {
    body.vel_ned_m_s += impulse * body.step_inv_mass;
    let dw_world = body.inv_inertia_world * r.cross(impulse);
    body.omega_frd_rad_s += body.rot.transpose() * dw_world;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `spd_solve` on a copy of `a` (row-major, n x n for n = `b.len()`), into a buffer it must
    /// overwrite.
    fn solved(a: &[f64], b: &[f64]) -> Vec<f64> {
        let (mut a, mut b, mut x) = (a.to_vec(), b.to_vec(), vec![9.0; b.len()]);
        spd_solve(b.len(), &mut a, &mut b, &mut x);
        x
    }

    #[test]
    fn spd_solve_matches_a_known_system() {
        let x = solved(&[2.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 4.0], &[3.0, 5.0, 5.0]);
        for (v, want) in x.iter().zip([1.0, 1.0, 1.0]) {
            assert!((v - want).abs() < 1e-12, "{x:?}");
        }
    }

    #[test]
    fn spd_solve_recovers_the_solution_of_a_dense_system() {
        // A = M^T M + I for a fixed M, b = A x for a known x.
        let n = 6;
        let m: Vec<f64> = (0..n * n).map(|i| ((i * 7 + 3) % 11) as f64 / 5.0 - 1.0).collect();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| m[k * n + i] * m[k * n + j]).sum::<f64>() + f64::from(u8::from(i == j));
            }
        }
        let want: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
        let b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| a[i * n + j] * want[j]).sum()).collect();
        let x = solved(&a, &b);
        for (v, w) in x.iter().zip(&want) {
            assert!((v - w).abs() < 1e-10, "{x:?}");
        }
    }

    #[test]
    fn spd_solve_gives_a_row_without_mobility_a_zero_multiplier() {
        let x = solved(&[2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0], &[2.0, 7.0, 8.0]);
        assert_eq!(x, vec![1.0, 0.0, 2.0]);
    }
}
