//! The catch-all: a small network for what no named effect explains (issue 9; the thesis's Ch. 5
//! idea of a learned cable, which never converged there), reported as the unexplained residual.
//!
//! The network learns each cable's law from the relative motion of the cable's two ends: from the
//! chord over the cable's length and the upper end's velocity it predicts where the cable
//! effectively pulls from, as a shift of its upper end, and the model's stiff cable gives the
//! force from there. A force added to a stiff cable would be absorbed along it, and three taut
//! cables fix the load's position whatever force acts: a shifted end is what can stand for a cable
//! that is longer, stretches, lags or sags. (The lower end's velocity is left out: through it a
//! shift would feed back on the load's own motion as a damper far too stiff for the replay's step.)
//!
//! The hidden layer is random and fixed (a random-feature network); its output layer and a linear
//! path beside it, `scale (W2 tanh(W1 x + b1) + W3 x + b2)`, are trained: first on the logged
//! geometry (each shifted upper end a cable's length from the logged lower end), then inside the
//! replay loop by Levenberg-Marquardt on the residuals the named effects are fitted to, the
//! Jacobian taken by re-running the replay once per weight. The replay's response to a shift is
//! too stiff for its linearisation to find the basin from zero; from the geometric fit it refines.
//! Every fourth restart window of the training flights is left out of both fits and picks the
//! step kept (early stopping), the zero term included.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::evaluate::{Replay, Residual, replayed_starts, residuals, scored_samples, window_starts};
use super::flight::Flight;
use super::model::{Params, attachment_points};

/// Inputs: the chord over the cable's length (3), the upper end's velocity (3).
pub const INPUTS: usize = 6;
pub const HIDDEN: usize = 8;
/// What each output is a trained combination of: the hidden units, the inputs (a linear path
/// beside the hidden layer) and a constant.
const BASIS: usize = HIDDEN + INPUTS + 1;
/// The trained weights: three outputs of the basis (output row r of basis m at 3 m + r).
pub const TRAINED: usize = 3 * BASIS;
/// Velocities enter in units of this, so that the features of a carried load stay near 1.
const SPEED_SCALE_M_S: f64 = 2.0;
/// Levenberg-Marquardt iterations; each re-runs the replay once per trained weight.
pub const ITERATIONS: usize = 4;
/// Metres of shift per unit of output: what a cable length error or a latency at carrying speed
/// moves an end by.
const SHIFT_SCALE_M: f64 = 0.1;
/// The largest shift, approached smoothly.
const MAX_SHIFT_M: f64 = 0.3;
/// Finite-difference step of a weight (dimensionless; 0.1 mm once scaled).
const STEP: f64 = 1e-3;
const SEED: u64 = 9;
/// Training windows replayed at most (about three minutes of flight).
const MAX_WINDOWS: usize = 64;

/// The network: random hidden layer, trained output layer (with a linear path beside the hidden
/// layer: what a latency or a stiffness makes is first order in the inputs).
#[derive(Debug, Clone, PartialEq)]
pub struct CableNet {
    w1: SMatrix<f64, HIDDEN, INPUTS>,
    b1: SVector<f64, HIDDEN>,
    /// Output rows over the basis: hidden units, inputs, 1 (in units of `SHIFT_SCALE_M`).
    out: SMatrix<f64, 3, BASIS>,
}

/// The basis the trained weights multiply: the hidden units, the inputs, 1.
type Basis = SVector<f64, BASIS>;

impl CableNet {
    /// Random hidden layer (unit-variance pre-activations for unit features), zero output.
    pub fn untrained(seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        let gain = 1.0 / (INPUTS as f64).sqrt();
        Self {
            w1: SMatrix::from_fn(|_, _| normal() * gain),
            b1: SVector::from_fn(|_, _| normal() * 0.5),
            out: SMatrix::zeros(),
        }
    }

    /// The trained weights, column-major: output `r` of basis function `m` at `3 m + r`.
    pub fn weights(&self) -> &[f64] {
        self.out.as_slice()
    }

    pub fn set_weights(&mut self, w: &[f64]) {
        self.out.copy_from_slice(w);
    }

    fn basis(&self, chord_per_length: &Vector3<f64>, upper_vel: &Vector3<f64>) -> Basis {
        let (c, v) = (chord_per_length, upper_vel / SPEED_SCALE_M_S);
        let x = SVector::<f64, INPUTS>::from([c.x, c.y, c.z, v.x, v.y, v.z]);
        let hidden = (self.w1 * x + self.b1).map(f64::tanh);
        Basis::from_iterator(hidden.iter().chain(x.iter()).copied().chain([1.0]))
    }

    /// The shift before saturation: linear in the weights.
    fn raw_shift(&self, phi: &Basis) -> Vector3<f64> {
        self.out * phi * SHIFT_SCALE_M
    }

    /// The shift of a cable's upper end, metres (NED), from the chord over the cable's length and
    /// the upper end's velocity.
    pub fn shift_m(&self, chord_per_length: &Vector3<f64>, upper_vel: &Vector3<f64>) -> Vector3<f64> {
        let shift = self.raw_shift(&self.basis(chord_per_length, upper_vel));
        // Saturated softly: a shift far outside what the fit saw could throw the replay.
        shift / (1.0 + shift.norm() / MAX_SHIFT_M)
    }
}

/// What training did.
#[derive(Debug, Clone)]
pub struct Trained {
    /// `base` with the trained term (zero where no step helped the validation windows).
    pub model: Params,
    pub train_cost_before: f64,
    pub train_cost_after: f64,
    /// Steps tried (the geometric fit, then each Levenberg-Marquardt step) and the one the
    /// validation windows kept (0: none, the term stays zero).
    pub steps: usize,
    pub kept_step: usize,
    /// Replays of the training flights it took.
    pub replays: usize,
}

fn with_weights(base: &Params, net: &CableNet, w: &[f64]) -> Params {
    let mut net = net.clone();
    net.set_weights(w);
    Params {
        learned: Some(Arc::new(net)),
        ..base.clone()
    }
}

/// Every fourth restart window of the training flights validates rather than fits.
fn validates_window(window: usize) -> bool {
    window % 4 == 3
}

fn validates(r: &Residual) -> bool {
    validates_window(r.window)
}

/// Gauss-Newton iterations of the pre-fit on the logged geometry.
const PREFIT_ITERATIONS: usize = 6;
/// Weight of the shift's own size in the pre-fit, against the error in the cable's length.
const SHIFT_PENALTY: f64 = 0.01;
const PREFIT_RIDGE: f64 = 1e-3;

/// A first fit without the replay (equation error): with every cable of a lifted load taut, each
/// logged upper end, shifted, should lie a cable's length from the logged lower end. This finds
/// the basin the replay loop then refines in; the replay's response to a shift is too stiff for
/// its linearisation to find it from zero.
fn prefit(base: &Params, flights: &[Flight], replay: &Replay, net: &CableNet) -> DVector<f64> {
    let length = (base.cable_length_m + base.cable_length_error_m).max(0.1);
    let offset = Vector3::new(0.0, 0.0, base.attachment_offset_m);
    // Per cable and sample: the logged chord and the basis of its shift.
    let mut rows: Vec<(Vector3<f64>, Basis)> = Vec::new();
    for flight in flights {
        let attachments = attachment_points(flight, base);
        // The samples of the fitted windows, as the replay scores them.
        let fitted = replayed_starts(flight, replay)
            .into_iter()
            .enumerate()
            .filter(|&(window, _)| !validates_window(window));
        for k in fitted.flat_map(|(_, start)| scored_samples(flight, replay, start)) {
            let (pos, att) = (flight.load_fit[k].pos, flight.load_att[k]);
            for (i, r_body) in attachments.iter().enumerate() {
                let drone = flight.drone_at(i, flight.t_s[k] + base.sensor_latency_s);
                let chord = drone.pos + drone.att * offset - (pos + att * r_body);
                rows.push((chord, net.basis(&(chord / length), &drone.vel)));
            }
        }
    }
    let mut net = net.clone();
    let mut w = DVector::<f64>::zeros(TRAINED);
    if rows.is_empty() {
        return w;
    }
    // d(shift_r)/d(weight 3 m + r) = scale phi_m: the Jacobian rows of a direction `dir`.
    let jacobian_row = |dir: &Vector3<f64>, phi: &Basis| {
        DVector::<f64>::from_fn(TRAINED, |k, _| dir[k % 3] * phi[k / 3] * SHIFT_SCALE_M)
    };
    for _ in 0..PREFIT_ITERATIONS {
        net.set_weights(w.as_slice());
        let mut jtj = DMatrix::<f64>::zeros(TRAINED, TRAINED);
        let mut jtr = DVector::<f64>::zeros(TRAINED);
        for (chord, phi) in &rows {
            let shift = net.raw_shift(phi);
            let shifted = chord + shift;
            let distance = shifted.norm().max(1e-9);
            let j = jacobian_row(&(shifted / distance), phi);
            jtj.ger(1.0, &j, &j, 1.0);
            jtr.axpy(distance - length, &j, 1.0);
            // The shift is small: along the sphere round the lower end the fit is otherwise free.
            for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
                let j = jacobian_row(&axis, phi);
                jtj.ger(SHIFT_PENALTY, &j, &j, 1.0);
                jtr.axpy(SHIFT_PENALTY * shift.dot(&axis), &j, 1.0);
            }
        }
        let scale = jtj.diagonal().max().max(1e-12);
        // A ridge on the weights: the basis is nearly collinear, and weights that cancel on the
        // logged samples would not elsewhere.
        for k in 0..TRAINED {
            jtj[(k, k)] += PREFIT_RIDGE * scale;
            jtr[k] += PREFIT_RIDGE * scale * w[k];
        }
        let Some(chol) = jtj.cholesky() else { break };
        w -= chol.solve(&jtr);
    }
    w
}

/// Trains the term on top of `base` (the nominal model with the selected effects) on `flights`.
pub fn train(base: &Params, flights: &[Flight], replay: &Replay, mut progress: impl FnMut(usize)) -> Trained {
    // Long logs train on windows spread over them: each step replays them once per weight.
    let windows: usize = flights.iter().map(|f| window_starts(f, replay).len()).sum();
    let replay = &Replay {
        every: windows.div_ceil(MAX_WINDOWS).max(1),
        ..*replay
    };
    let net = CableNet::untrained(SEED);
    let mut replays = 0;
    // The fitted windows' residual vector and the validation windows' cost.
    let mut run = |w: &[f64]| {
        replays += 1;
        let r = residuals(flights, &with_weights(base, &net, w), replay);
        (
            r.vector_where(|s| !validates(s)),
            r.vector_where(validates).norm_squared(),
            r.cost(),
        )
    };
    let zero = DVector::<f64>::zeros(TRAINED);
    let (_, validation_zero, cost_before) = run(zero.as_slice());
    let mut w = prefit(base, flights, replay, &net);
    let (mut r, validation, cost) = run(w.as_slice());
    let mut fit_cost = r.norm_squared();
    // The pre-fit too is kept only if the validation windows like it.
    let mut kept = if validation < validation_zero {
        (w.clone(), validation, cost, 1)
    } else {
        (zero, validation_zero, cost_before, 0)
    };
    let mut damping = 1e-2;
    let mut steps = 1;
    for iteration in 0..ITERATIONS {
        progress(iteration);
        let mut jacobian = DMatrix::<f64>::zeros(r.len(), TRAINED);
        for j in 0..TRAINED {
            let mut probe = w.clone();
            probe[j] += STEP;
            let (rj, _, _) = run(probe.as_slice());
            if rj.len() == r.len() {
                jacobian.set_column(j, &((rj - &r) / STEP));
            }
        }
        let jtj = jacobian.tr_mul(&jacobian);
        let gradient = jacobian.tr_mul(&r);
        let scale = jtj.diagonal().max().max(1e-12);
        let mut improved = false;
        for _ in 0..3 {
            let mut a = jtj.clone();
            for k in 0..TRAINED {
                a[(k, k)] += damping * (jtj[(k, k)] + 1e-6 * scale);
            }
            let Some(chol) = a.cholesky() else {
                damping *= 4.0;
                continue;
            };
            let candidate = &w - chol.solve(&gradient);
            let (rc, validation, cost) = run(candidate.as_slice());
            if rc.len() == r.len() && rc.norm_squared() < fit_cost {
                fit_cost = rc.norm_squared();
                (w, r) = (candidate, rc);
                damping /= 3.0;
                improved = true;
                steps += 1;
                if validation < kept.1 {
                    kept = (w.clone(), validation, cost, steps);
                }
                break;
            }
            damping *= 4.0;
        }
        if !improved {
            break;
        }
    }
    Trained {
        model: with_weights(base, &net, kept.0.as_slice()),
        train_cost_before: cost_before,
        train_cost_after: kept.2,
        steps,
        kept_step: kept.3,
        replays,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shift_is_linear_in_the_trained_weights_and_zero_untrained() {
        let mut net = CableNet::untrained(1);
        let (c, v) = (Vector3::new(0.3, -0.2, -0.9), Vector3::new(1.5, -0.5, 0.0));
        assert_eq!(net.shift_m(&c, &v), Vector3::zeros());
        let phi = net.basis(&c, &v);
        let a: Vec<f64> = (0..TRAINED).map(|k| (k as f64 * 0.37).sin() * 0.1).collect();
        let b: Vec<f64> = (0..TRAINED).map(|k| (k as f64 * 0.11).cos() * 0.1).collect();
        let mut at = |w: &[f64]| {
            net.set_weights(w);
            net.raw_shift(&phi)
        };
        let (sa, sb) = (at(&a), at(&b));
        let sum: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x + 2.0 * y).collect();
        assert!((at(&sum) - (sa + sb * 2.0)).norm() < 1e-12);
        assert!(sa.norm() > 1e-3, "the basis is not all zero: {sa:?}");
        // Saturated: never beyond the bound, however large the weights.
        let huge: Vec<f64> = a.iter().map(|x| x * 1e6).collect();
        net.set_weights(&huge);
        assert!(net.shift_m(&c, &v).norm() < MAX_SHIFT_M);
        assert_eq!(net.weights(), huge.as_slice());
    }
}
