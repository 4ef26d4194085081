//! Cables between the drones and the load: `taut`, `elastic` and `chain` in one formulation.
//!
//! Every cable is a path of K segments (K = 1 for `taut` and `elastic`) from an attachment point on a
//! drone, through K-1 lumped cable masses, to an attachment point on the load. Each segment is a
//! unilateral distance constraint `|p_b - p_a| <= L` solved at position level (XPBD): compliance
//! `L / EA` makes it elastic, zero compliance inextensible, and its multiplier is the tension, so the
//! taut model's tensions come from the constraint exactly as in Eq. 3.1-3.4. Kevlar's EA of 1e5 N is
//! thus unconditionally stable at a 1 ms step. The solve is direct rather than iterative: see
//! [`solver`]. Segments never push: a slack segment carries nothing.

pub mod solver;

use super::body::{RigidBody, V3};
use super::config::{CableConfig, CableModel};

/// Forces of one cable at its two ends.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CableTension {
    /// Tension of the segment at the drone, N.
    pub drone_end_n: f64,
    /// Tension of the segment at the load, N.
    pub load_end_n: f64,
    /// Force the cable applies to the drone, NED, N.
    pub force_on_drone_ned_n: [f64; 3],
    /// Force the cable applies to the load, NED, N.
    pub force_on_load_ned_n: [f64; 3],
    /// Whether any segment is taut.
    pub taut: bool,
}

/// All cables of the world, with every buffer the step needs allocated up front.
#[derive(Debug, Clone)]
pub struct Cables {
    pub(crate) model: CableModel,
    pub(crate) n: usize,
    pub(crate) k: usize,
    pub(crate) seg_len_m: f64,
    /// Compliance per segment (1 / stiffness), m/N.
    pub(crate) compliance: f64,
    pub(crate) damping_ratio: f64,
    pub(crate) node_mass_kg: f64,
    pub(crate) node_drag: f64,
    pub(crate) drone_attach_frd: V3,
    pub(crate) load_attach_frd: Vec<V3>,
    // Interior nodes, index c * (k - 1) + j.
    pub(crate) p_pos: Vec<V3>,
    pub(crate) p_vel: Vec<V3>,
    pub(crate) p_prev: Vec<V3>,
    /// Per segment, index c * k + s: one record each, so the solver's sweeps touch one slice.
    pub(crate) segs: Vec<solver::Segment>,
    pub(crate) scratch: solver::Scratch,
    pub(crate) tensions: Vec<CableTension>,
}

impl Cables {
    /// Cables for `n` drones; `load_attach_frd[i]` is cable i's attachment on the load.
    pub fn new(cfg: &CableConfig, n: usize, drone_attach_frd: V3, load_attach_frd: Vec<V3>) -> Self {
        let k = if cfg.model == CableModel::Chain {
            cfg.links.max(1)
        } else {
            1
        };
        let seg_len_m = cfg.length_m / k as f64;
        let compliance = match (cfg.model, cfg.stiffness_n) {
            (CableModel::Taut, _) | (_, None) => 0.0,
            (_, Some(ea)) => seg_len_m / ea,
        };
        let interior = n * (k - 1);
        Self {
            model: cfg.model,
            n,
            k,
            seg_len_m,
            compliance,
            damping_ratio: cfg.damping_ratio,
            // `WorldConfig::check` keeps chain nodes above `MIN_CHAIN_NODE_KG`.
            node_mass_kg: cfg.linear_density_kg_m * seg_len_m,
            node_drag: 0.5 * cfg.drag_cd * cfg.diameter_m * seg_len_m,
            drone_attach_frd,
            load_attach_frd,
            p_pos: vec![V3::zeros(); interior],
            p_vel: vec![V3::zeros(); interior],
            p_prev: vec![V3::zeros(); interior],
            segs: vec![solver::Segment::default(); n * k],
            scratch: solver::Scratch::new(n),
            tensions: vec![CableTension::default(); n],
        }
    }

    pub fn model(&self) -> CableModel {
        self.model
    }

    pub fn segments_per_cable(&self) -> usize {
        self.k
    }

    /// Interior node masses exist only for chains with a linear density.
    pub fn has_nodes(&self) -> bool {
        self.k > 1
    }

    /// Mass to lump on each end body: half a segment for chains, half the cable otherwise.
    pub fn end_mass_kg(cfg: &CableConfig) -> f64 {
        let k = if cfg.model == CableModel::Chain {
            cfg.links.max(1)
        } else {
            1
        };
        0.5 * cfg.linear_density_kg_m * cfg.length_m / k as f64
    }

    /// World position of cable `c`'s drone and load attachments.
    pub fn end_points(&self, c: usize, drone: &RigidBody, load: &RigidBody) -> (V3, V3) {
        (
            drone.pos_ned_m + drone.rot * self.drone_attach_frd,
            load.pos_ned_m + load.rot * self.load_attach_frd[c],
        )
    }

    /// Node `j` (0 = drone attachment, k = load attachment) of cable `c`.
    pub fn node(&self, c: usize, j: usize, drone: &RigidBody, load: &RigidBody) -> V3 {
        if j == 0 {
            drone.pos_ned_m + drone.rot * self.drone_attach_frd
        } else if j == self.k {
            load.pos_ned_m + load.rot * self.load_attach_frd[c]
        } else {
            self.p_pos[c * (self.k - 1) + j - 1]
        }
    }

    /// Lays every cable's nodes between its ends: straight if the ends are a cable length apart,
    /// otherwise as a vee hanging in the vertical plane of the chord, each half half the cable long.
    pub fn lay_out(&mut self, drones: &[RigidBody], load: &RigidBody) {
        if self.k == 1 {
            return;
        }
        let km1 = self.k - 1;
        for (c, drone) in drones.iter().enumerate().take(self.n) {
            let (a, b) = self.end_points(c, drone, load);
            let chord = b - a;
            let dist = chord.norm();
            let half = self.seg_len_m * self.k as f64 / 2.0;
            let depth = (half * half - (dist / 2.0).powi(2)).max(0.0).sqrt();
            // Downward direction perpendicular to the chord (straight down for a vertical-free chord).
            let u = if dist > 1e-9 { chord / dist } else { V3::x() };
            let mut down = V3::z() - u * u.z;
            down = if down.norm() > 1e-9 { down.normalize() } else { V3::x() };
            let apex = a + chord * 0.5 + down * depth;
            for j in 1..self.k {
                let f = j as f64 / self.k as f64;
                let mut p = if f <= 0.5 {
                    a + (apex - a) * (2.0 * f)
                } else {
                    apex + (b - apex) * (2.0 * f - 1.0)
                };
                p.z = p.z.min(0.0);
                let idx = c * km1 + j - 1;
                self.p_pos[idx] = p;
                self.p_prev[idx] = p;
                self.p_vel[idx] = V3::zeros();
            }
        }
        for seg in &mut self.segs {
            seg.lambda = 0.0;
            seg.taut_prev = false;
        }
    }

    /// Gravity, drag and ground for the interior nodes, then free motion (symplectic Euler).
    pub(crate) fn predict_nodes(&mut self, dt_s: f64, gravity_m_s2: f64, wind_ned: &V3, density: f64, ground: bool) {
        if self.k == 1 {
            return;
        }
        let km1 = self.k - 1;
        let has_mass = self.node_mass_kg > 0.0;
        let dv_gravity = gravity_m_s2 * dt_s;
        // Drag per unit speed and node mass, times the step.
        let drag_dt = density * self.node_drag / self.node_mass_kg * dt_s;
        let cables = self
            .p_pos
            .chunks_exact_mut(km1)
            .zip(self.p_vel.chunks_exact_mut(km1))
            .zip(self.p_prev.chunks_exact_mut(km1));
        for ((pos, vel), prev_pos) in cables {
            for j in 0..km1 {
                let mut v = vel[j];
                if has_mass {
                    v.z += dv_gravity;
                    // Drag across the local tangent, semi-implicit so the lightest nodes stay stable.
                    // The neighbour before has moved already this step, the one after not yet.
                    let prev = if j == 0 { pos[j] } else { pos[j - 1] };
                    let next = if j + 1 == km1 { pos[j] } else { pos[j + 1] };
                    let rel = v - wind_ned;
                    if rel.norm_squared() > 1e-8 {
                        let t = next - prev;
                        let tn2 = t.norm_squared();
                        let perp = if tn2 > 1e-18 {
                            rel - t * (rel.dot(&t) / tn2)
                        } else {
                            rel
                        };
                        let c = drag_dt * perp.norm();
                        v -= perp * (c / (1.0 + c));
                    }
                }
                prev_pos[j] = pos[j];
                let p = &mut pos[j];
                *p += v * dt_s;
                if ground && p.z > 0.0 {
                    p.z = 0.0;
                }
                vel[j] = v;
            }
        }
    }

    /// Velocities of the interior nodes from their corrected motion; nodes on the ground stick.
    pub(crate) fn finish_nodes(&mut self, dt_s: f64, ground: bool) {
        let nodes = self.p_pos.iter_mut().zip(&mut self.p_vel).zip(&self.p_prev);
        for ((p, vel), prev) in nodes {
            if ground && p.z >= 0.0 {
                p.z = 0.0;
                let mut v = (*p - prev) / dt_s;
                v.x *= 0.5;
                v.y *= 0.5;
                v.z = v.z.min(0.0);
                *vel = v;
            } else {
                *vel = (*p - prev) / dt_s;
            }
        }
    }

    /// Tensions and end forces of cable `c` after the last step.
    pub fn tension(&self, c: usize) -> CableTension {
        self.tensions[c]
    }

    /// Elastic energy stored in stretched segments, J.
    pub fn elastic_energy_j(&self) -> f64 {
        if self.compliance == 0.0 {
            return 0.0;
        }
        self.segs
            .iter()
            .filter(|s| s.active)
            .map(|s| 0.5 * s.stretch_m.max(0.0).powi(2) / self.compliance)
            .sum()
    }

    /// Kinetic and potential energy of the interior nodes, J (potential at `half_dt_s` before now).
    pub fn node_energy_j(&self, gravity_m_s2: f64, half_dt_s: f64) -> f64 {
        self.p_pos
            .iter()
            .zip(&self.p_vel)
            .map(|(p, v)| self.node_mass_kg * (0.5 * v.norm_squared() - gravity_m_s2 * (p.z - v.z * half_dt_s)))
            .sum()
    }
}
