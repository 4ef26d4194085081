//! Another simulator's runs of the same missions (the musls authors' 15-link Gazebo model) against
//! the held-out real flights, beside ours, on the same stages: each track aligned on the stage's
//! start, as data/musls/FORMAT.md measures it, and our model run open loop over the whole stage.

use std::path::PathBuf;

use anyhow::Context;
use nalgebra::Vector3;
use serde::Serialize;

use super::flight::Flight;
use super::model::{Params, Prediction, attachment_points, predict, restart_state};

/// The stage compared: the one every musls log holds.
const STAGE: &str = "LINEAR_SHM";

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub reference: String,
    pub real: String,
    pub stage: &'static str,
    pub duration_s: f64,
    /// The reference simulator's load track against the real one, aligned on the stage start.
    pub reference_load_rms_m: f64,
    /// Our nominal and final models, open loop from the real stage start over the whole stage.
    pub ours_nominal_load_rms_m: f64,
    pub ours_final_load_rms_m: f64,
}

fn stage_range(flight: &Flight) -> Option<(usize, usize)> {
    let first = flight.phase.iter().position(|p| *p == STAGE)?;
    let len = flight.phase[first..].iter().take_while(|p| **p == STAGE).count();
    (len > 2).then_some((first, first + len - 1))
}

/// Load position relative to the stage start at `dt` seconds in (linear interpolation).
fn relative_at(flight: &Flight, first: usize, last: usize, dt: f64) -> Option<Vector3<f64>> {
    let t = flight.t_s[first] + dt;
    if t > flight.t_s[last] {
        return None;
    }
    let k = flight.t_s[first..=last].partition_point(|&x| x <= t) + first;
    let k = k.clamp(first + 1, last);
    let (t0, t1) = (flight.t_s[k - 1], flight.t_s[k]);
    let s = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    let p = flight.load_pos[k - 1] * (1.0 - s) + flight.load_pos[k] * s;
    Some(p - flight.load_pos[first])
}

fn open_loop_rms(real: &Flight, params: &Params, first: usize, last: usize) -> f64 {
    let idx: Vec<usize> = (first + 1..=last).filter(|&k| real.load_valid[k]).collect();
    let times: Vec<f64> = idx.iter().map(|&k| real.t_s[k]).collect();
    let mut out = Prediction::default();
    let attachments = attachment_points(real, params);
    let start = restart_state(real, params, &attachments, first);
    predict(real, params, &attachments, start, real.t_s[first], &times, &mut out);
    let out = &out.states;
    let sum: f64 = out
        .iter()
        .zip(&idx)
        .map(|(s, &k)| (s.pos - real.load_pos[k]).norm_squared())
        .sum();
    (sum / out.len().max(1) as f64).sqrt()
}

pub fn compare(
    references: &[PathBuf],
    holdout: &[Flight],
    nominal: &Params,
    fitted: &Params,
) -> anyhow::Result<Vec<Comparison>> {
    let mut out = Vec::new();
    for path in references {
        let log = crate::logs::musls::read(path).context("--reference-sim log")?;
        let sim = Flight::from_musls(&log);
        let Some((s0, s1)) = stage_range(&sim) else {
            continue;
        };
        for real in holdout {
            let Some((r0, r1)) = stage_range(real) else {
                continue;
            };
            let duration = (real.t_s[r1] - real.t_s[r0]).min(sim.t_s[s1] - sim.t_s[s0]);
            let mut sum = 0.0;
            let mut n = 0usize;
            for k in r0..=r1 {
                let dt = real.t_s[k] - real.t_s[r0];
                if dt > duration || !real.load_valid[k] {
                    continue;
                }
                if let Some(p_sim) = relative_at(&sim, s0, s1, dt) {
                    sum += (p_sim - (real.load_pos[k] - real.load_pos[r0])).norm_squared();
                    n += 1;
                }
            }
            if n == 0 {
                continue;
            }
            let r_last = (r0..=r1)
                .rev()
                .find(|&k| real.t_s[k] - real.t_s[r0] <= duration)
                .unwrap_or(r0);
            out.push(Comparison {
                reference: sim.name.clone(),
                real: real.name.clone(),
                stage: STAGE,
                duration_s: duration,
                reference_load_rms_m: (sum / n as f64).sqrt(),
                ours_nominal_load_rms_m: open_loop_rms(real, nominal, r0, r_last),
                ours_final_load_rms_m: open_loop_rms(real, fitted, r0, r_last),
            });
        }
    }
    Ok(out)
}
