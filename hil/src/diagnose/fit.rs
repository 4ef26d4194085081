//! Fitting an effect's parameters to training flights: a coarse grid over each parameter's range
//! (the costs are not convex: latency and wind have side minima), then golden-section refinement
//! around the best grid point, one parameter at a time (coordinate descent) for effects with several.

use super::effects::ParamSpec;

const GRID_POINTS: usize = 9;
const GOLDEN_ITERATIONS: usize = 14;
const COORDINATE_ROUNDS: usize = 2;

fn to_unit(spec: &ParamSpec, v: f64) -> f64 {
    if spec.log_scale {
        (v.ln() - spec.min.ln()) / (spec.max.ln() - spec.min.ln())
    } else {
        (v - spec.min) / (spec.max - spec.min)
    }
}

fn from_unit(spec: &ParamSpec, u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    if spec.log_scale {
        (spec.min.ln() + u * (spec.max.ln() - spec.min.ln())).exp()
    } else {
        spec.min + u * (spec.max - spec.min)
    }
}

/// Minimises `cost` over the box `specs`, starting from `start`; returns the best point and its cost.
pub fn minimise(specs: &[ParamSpec], start: &[f64], mut cost: impl FnMut(&[f64]) -> f64) -> (Vec<f64>, f64) {
    let mut x = start.to_vec();
    let mut best = cost(&x);
    // A second round of coordinate descent only helps when there is another coordinate.
    let rounds = if specs.len() > 1 { COORDINATE_ROUNDS } else { 1 };
    for round in 0..rounds {
        for (j, spec) in specs.iter().enumerate() {
            let mut eval = |u: f64, x: &mut Vec<f64>| {
                let saved = x[j];
                x[j] = from_unit(spec, u);
                let c = cost(x);
                x[j] = saved;
                c
            };
            // The grid only in the first round; later rounds refine near the current point.
            let mut best_u = to_unit(spec, x[j]);
            let mut best_c = best;
            let (mut lo, mut hi) = if round == 0 {
                let step = 1.0 / (GRID_POINTS - 1) as f64;
                for g in 0..GRID_POINTS {
                    let u = g as f64 * step;
                    let c = eval(u, &mut x);
                    if c < best_c {
                        best_c = c;
                        best_u = u;
                    }
                }
                (best_u - step, best_u + step)
            } else {
                (best_u - 0.1, best_u + 0.1)
            };
            lo = lo.max(0.0);
            hi = hi.min(1.0);
            let ratio = 0.5 * (5f64.sqrt() - 1.0);
            let mut a = hi - ratio * (hi - lo);
            let mut b = lo + ratio * (hi - lo);
            let mut ca = eval(a, &mut x);
            let mut cb = eval(b, &mut x);
            for _ in 0..GOLDEN_ITERATIONS {
                if ca < cb {
                    hi = b;
                    b = a;
                    cb = ca;
                    a = hi - ratio * (hi - lo);
                    ca = eval(a, &mut x);
                } else {
                    lo = a;
                    a = b;
                    ca = cb;
                    b = lo + ratio * (hi - lo);
                    cb = eval(b, &mut x);
                }
            }
            for (u, c) in [(a, ca), (b, cb)] {
                if c < best_c {
                    best_c = c;
                    best_u = u;
                }
            }
            if best_c < best {
                x[j] = from_unit(spec, best_u);
                best = best_c;
            }
        }
    }
    (x, best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_minimum_of_a_bowl_with_a_side_dip() {
        let specs = [
            ParamSpec {
                name: "a",
                min: -1.0,
                max: 1.0,
                log_scale: false,
            },
            ParamSpec {
                name: "b",
                min: 10.0,
                max: 1000.0,
                log_scale: true,
            },
        ];
        let cost = |x: &[f64]| {
            let dip = -0.5 * (-(x[0] + 0.8).powi(2) / 0.001).exp();
            (x[0] - 0.3).powi(2) + (x[1].ln() - 200f64.ln()).powi(2) + dip
        };
        let (x, c) = minimise(&specs, &[0.0, 100.0], cost);
        assert!(
            (x[0] - 0.3).abs() < 1e-3 && (x[1] - 200.0).abs() < 1.0,
            "{x:?} cost {c}"
        );
    }
}
