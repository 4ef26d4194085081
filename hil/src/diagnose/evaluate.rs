//! Replays the model over a flight with periodic re-initialisation from the logged state and
//! measures the residual: per sample, per window, and as the gap of DESIGN.md §6.

use nalgebra::Vector3;
use serde::Serialize;

use super::flight::Flight;
use super::model::{Params, attachment_points, predict, restart_state};

/// How the replay restarts: every `window_s` from the logged state, scoring the samples inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replay {
    pub window_s: f64,
    /// A window starts only with the load this far above its resting height (cables carrying it).
    pub min_height_m: f64,
}

impl Default for Replay {
    fn default() -> Self {
        Self {
            window_s: 3.0,
            min_height_m: 0.15,
        }
    }
}

/// One scored sample.
#[derive(Debug, Clone, Copy)]
pub struct Residual {
    pub flight: usize,
    pub sample: usize,
    pub window: usize,
    /// Predicted minus measured load position, NED.
    pub pos_m: Vector3<f64>,
    /// Measured-to-predicted rotation, load body frame (roll, pitch, yaw parts), radians.
    pub att_rad: Vector3<f64>,
}

/// The gap of the contract: RMS load position and attitude error; drone positions are the
/// replay's input here, so there is no drone gap (null).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gap {
    pub load_pos_rms_m: f64,
    pub load_att_rms_deg: f64,
    pub drone_pos_rms_m: Option<f64>,
}

/// All residuals of a set of flights under one parameter set.
#[derive(Debug, Clone, Default)]
pub struct Residuals {
    pub samples: Vec<Residual>,
    /// Window count per flight.
    pub windows: Vec<usize>,
}

/// Metres of position error an attitude error of one radian weighs as in the fit's cost: the
/// load's size, so a tilt counts like the displacement of its edge.
pub const ATT_WEIGHT_M_PER_RAD: f64 = 0.3;

impl Residuals {
    pub fn gap(&self) -> Gap {
        let n = self.samples.len().max(1) as f64;
        let pos = self.samples.iter().map(|r| r.pos_m.norm_squared()).sum::<f64>() / n;
        let att = self.samples.iter().map(|r| r.att_rad.norm_squared()).sum::<f64>() / n;
        Gap {
            load_pos_rms_m: pos.sqrt(),
            load_att_rms_deg: att.sqrt().to_degrees(),
            drone_pos_rms_m: None,
        }
    }

    /// The fit's cost: mean squared position error plus weighted attitude error.
    pub fn cost(&self) -> f64 {
        let n = self.samples.len().max(1) as f64;
        self.samples
            .iter()
            .map(|r| r.pos_m.norm_squared() + (ATT_WEIGHT_M_PER_RAD * r.att_rad.norm()).powi(2))
            .sum::<f64>()
            / n
    }

    /// Mean cost of each window, in a fixed order (flight, window), for paired comparisons.
    pub fn window_costs(&self) -> Vec<f64> {
        let total: usize = self.windows.iter().sum();
        let offsets: Vec<usize> = self
            .windows
            .iter()
            .scan(0, |acc, &w| {
                let o = *acc;
                *acc += w;
                Some(o)
            })
            .collect();
        let mut sum = vec![0.0; total];
        let mut count = vec![0usize; total];
        for r in &self.samples {
            let i = offsets[r.flight] + r.window;
            sum[i] += r.pos_m.norm_squared() + (ATT_WEIGHT_M_PER_RAD * r.att_rad.norm()).powi(2);
            count[i] += 1;
        }
        sum.iter()
            .zip(&count)
            .map(|(s, &c)| if c > 0 { s / c as f64 } else { 0.0 })
            .collect()
    }
}

/// Window start samples of a flight: every `window_s`, at a valid, lifted sample.
pub fn window_starts(flight: &Flight, replay: &Replay) -> Vec<usize> {
    let mut starts = Vec::new();
    let mut next_t = f64::NEG_INFINITY;
    for k in 0..flight.len().saturating_sub(1) {
        let lifted = flight.ground_z_m - flight.load_pos[k].z > replay.min_height_m;
        if flight.t_s[k] >= next_t && flight.load_valid[k] && lifted {
            starts.push(k);
            next_t = flight.t_s[k] + replay.window_s;
        }
    }
    starts
}

/// The residuals of `params` on `flights`.
pub fn residuals(flights: &[Flight], params: &Params, replay: &Replay) -> Residuals {
    let mut result = Residuals::default();
    let mut times = Vec::new();
    let mut indices = Vec::new();
    let mut out = Vec::new();
    for (f, flight) in flights.iter().enumerate() {
        let attachments = attachment_points(flight, params);
        let starts = window_starts(flight, replay);
        for (w, &k0) in starts.iter().enumerate() {
            let t0 = flight.t_s[k0];
            times.clear();
            indices.clear();
            for k in k0 + 1..flight.len() {
                if flight.t_s[k] > t0 + replay.window_s + 1e-9 {
                    break;
                }
                if flight.load_valid[k] {
                    times.push(flight.t_s[k]);
                    indices.push(k);
                }
            }
            let start = restart_state(flight, params, &attachments, k0);
            predict(flight, params, &attachments, start, t0, &times, &mut out);
            for (state, &k) in out.iter().zip(&indices) {
                let err = flight.load_att[k].inverse() * state.att;
                result.samples.push(Residual {
                    flight: f,
                    sample: k,
                    window: w,
                    pos_m: state.pos - flight.load_pos[k],
                    att_rad: err.scaled_axis(),
                });
            }
        }
        result.windows.push(starts.len());
    }
    result
}
