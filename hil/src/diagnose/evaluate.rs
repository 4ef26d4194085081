//! Replays the model over a flight with periodic re-initialisation from the logged state and
//! measures the residual: per sample, per window, and as the gap of DESIGN.md §6.

use nalgebra::Vector3;
use serde::Serialize;

use super::flight::{DroneCursor, Flight};
use super::model::{Params, Prediction, attachment_points, predict, restart_state};
use slung_firmware::estimator::GRAVITY_M_S2;

/// How the replay restarts: every `window_s` from the logged state, scoring the samples inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replay {
    pub window_s: f64,
    /// A window starts only with the load this far above its resting height (cables carrying it).
    pub min_height_m: f64,
    /// Only every this many windows is replayed (1: all); they are numbered among themselves.
    pub every: usize,
}

impl Default for Replay {
    fn default() -> Self {
        Self {
            window_s: 3.0,
            min_height_m: 0.15,
            every: 1,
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
    /// Mean over the drones of the squared force residual, N^2 (zero without a force channel):
    /// the force the cables must have exerted on each drone, from its measured motion and attitude,
    /// against the model's, both in the plane across the drone's thrust.
    pub drone_force_sq_n2: f64,
}

/// The gap of the contract: RMS load position and attitude error; drone positions are the
/// replay's input here, so there is no drone gap (null). The drones' force balance is, where
/// their mass is known: RMS per drone of its force residual.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gap {
    pub load_pos_rms_m: f64,
    pub load_att_rms_deg: f64,
    pub drone_pos_rms_m: Option<f64>,
    pub drone_force_rms_n: Option<f64>,
}

/// All residuals of a set of flights under one parameter set.
#[derive(Debug, Clone, Default)]
pub struct Residuals {
    pub samples: Vec<Residual>,
    /// Window count per flight.
    pub windows: Vec<usize>,
    /// Whether the drones' force balance was scored (their mass is known).
    pub has_force_channel: bool,
}

/// Metres of position error an attitude error of one radian weighs as in the fit's cost: the
/// load's size, so a tilt counts like the displacement of its edge.
pub const ATT_WEIGHT_M_PER_RAD: f64 = 0.3;
/// Metres a newton of drone force residual weighs as: 0.05 N (about the force floor of drones
/// flown on 3 mm-noisy odometry, whose velocities give their acceleration) like 2.5 mm of load
/// position, itself about half the position floor of such flights.
pub const FORCE_WEIGHT_M_PER_N: f64 = 0.05;

/// One sample's contribution to the fit's cost.
fn sample_cost(r: &Residual) -> f64 {
    r.pos_m.norm_squared()
        + (ATT_WEIGHT_M_PER_RAD * r.att_rad.norm()).powi(2)
        + FORCE_WEIGHT_M_PER_N.powi(2) * r.drone_force_sq_n2
}

impl Residuals {
    pub fn gap(&self) -> Gap {
        let n = self.samples.len().max(1) as f64;
        let pos = self.samples.iter().map(|r| r.pos_m.norm_squared()).sum::<f64>() / n;
        let att = self.samples.iter().map(|r| r.att_rad.norm_squared()).sum::<f64>() / n;
        let force = self.samples.iter().map(|r| r.drone_force_sq_n2).sum::<f64>() / n;
        Gap {
            load_pos_rms_m: pos.sqrt(),
            load_att_rms_deg: att.sqrt().to_degrees(),
            drone_pos_rms_m: None,
            drone_force_rms_n: self.has_force_channel.then(|| force.sqrt()),
        }
    }

    /// The fit's cost: mean squared position error plus weighted attitude and force errors.
    pub fn cost(&self) -> f64 {
        let n = self.samples.len().max(1) as f64;
        self.samples.iter().map(sample_cost).sum::<f64>() / n
    }

    /// The residuals as one vector whose squared norm is [`Residuals::cost`]: per sample its
    /// position, weighted attitude and weighted force residual, over the square root of the count.
    pub fn vector(&self) -> nalgebra::DVector<f64> {
        self.vector_where(|_| true)
    }

    /// [`Residuals::vector`] of the samples `keep` picks: its squared norm is their mean cost.
    pub fn vector_where(&self, keep: impl Fn(&Residual) -> bool) -> nalgebra::DVector<f64> {
        let kept: Vec<&Residual> = self.samples.iter().filter(|r| keep(r)).collect();
        let norm = 1.0 / (kept.len().max(1) as f64).sqrt();
        let mut v = Vec::with_capacity(7 * kept.len());
        for r in kept {
            v.extend(r.pos_m.iter().copied());
            v.extend(r.att_rad.iter().map(|a| ATT_WEIGHT_M_PER_RAD * a));
            v.push(FORCE_WEIGHT_M_PER_N * r.drone_force_sq_n2.max(0.0).sqrt());
        }
        nalgebra::DVector::from_vec(v) * norm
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
            sum[i] += sample_cost(r);
            count[i] += 1;
        }
        sum.iter()
            .zip(&count)
            .map(|(s, &c)| if c > 0 { s / c as f64 } else { 0.0 })
            .collect()
    }
}

/// Start samples of the windows replayed (each `replay.every`-th of [`window_starts`]).
pub fn replayed_starts(flight: &Flight, replay: &Replay) -> Vec<usize> {
    window_starts(flight, replay)
        .into_iter()
        .step_by(replay.every.max(1))
        .collect()
}

/// The samples a window starting at sample `start` scores: the valid ones after it, up to
/// `replay.window_s` later.
pub fn scored_samples<'a>(flight: &'a Flight, replay: &Replay, start: usize) -> impl Iterator<Item = usize> + 'a {
    let end_s = flight.t_s[start] + replay.window_s + 1e-9;
    (start + 1..flight.len())
        .take_while(move |&k| flight.t_s[k] <= end_s)
        .filter(|&k| flight.load_valid[k])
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

/// The residuals of `params` on `flights`. The restart windows are independent, so they are
/// replayed on every core, in contiguous runs joined in order: the result does not depend on
/// how many threads there were.
pub fn residuals(flights: &[Flight], params: &Params, replay: &Replay) -> Residuals {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    residuals_on(flights, params, replay, threads)
}

fn residuals_on(flights: &[Flight], params: &Params, replay: &Replay, threads: usize) -> Residuals {
    let attachments: Vec<Vec<Vector3<f64>>> = flights.iter().map(|f| attachment_points(f, params)).collect();
    let mut windows = Vec::with_capacity(flights.len());
    let mut tasks = Vec::new();
    for (f, flight) in flights.iter().enumerate() {
        let starts = replayed_starts(flight, replay);
        windows.push(starts.len());
        tasks.extend(starts.into_iter().enumerate().map(|(index, start)| Window {
            flight: f,
            index,
            start,
        }));
    }
    let threads = threads.clamp(1, tasks.len().max(1));
    let run = |chunk: &[Window]| {
        let mut samples = Vec::new();
        let mut scratch = Scratch::default();
        for window in chunk {
            let f = window.flight;
            window_residuals(
                &flights[f],
                params,
                &attachments[f],
                replay,
                window,
                &mut scratch,
                &mut samples,
            );
        }
        samples
    };
    let chunk_len = tasks.len().div_ceil(threads).max(1);
    let samples = if threads <= 1 {
        run(&tasks)
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = tasks
                .chunks(chunk_len)
                .map(|chunk| scope.spawn(move || run(chunk)))
                .collect();
            let mut all = Vec::new();
            for h in handles {
                // A panic in a replay thread is a bug: pass it on.
                all.extend(h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
            }
            all
        })
    };
    Residuals {
        samples,
        windows,
        has_force_channel: params.has_force_channel(),
    }
}

/// One restart window: which flight, its number there, its first sample.
struct Window {
    flight: usize,
    index: usize,
    start: usize,
}

/// Buffers one thread reuses from window to window.
#[derive(Default)]
struct Scratch {
    times: Vec<f64>,
    indices: Vec<usize>,
    out: Prediction,
}

/// One restart window: the model from the logged state at its first sample for
/// `replay.window_s`, against the logged load.
fn window_residuals(
    flight: &Flight,
    params: &Params,
    attachments: &[Vector3<f64>],
    replay: &Replay,
    window: &Window,
    scratch: &mut Scratch,
    samples: &mut Vec<Residual>,
) {
    let Scratch { times, indices, out } = scratch;
    let k0 = window.start;
    let t0 = flight.t_s[k0];
    times.clear();
    indices.clear();
    for k in scored_samples(flight, replay, k0) {
        times.push(flight.t_s[k]);
        indices.push(k);
    }
    let start = restart_state(flight, params, attachments, k0);
    predict(flight, params, attachments, start, t0, times, out);
    let drones = flight.drones();
    let mut cursor = flight.drone_cursor();
    let mut previous_t = t0;
    // Each interval's force residual per drone (its end, its span, the residual), the window's
    // last FORCE_AVERAGE_S of them.
    let mut recent: Vec<(f64, f64, Vector3<f64>)> = Vec::new();
    let mut means = vec![(0.0, Vector3::zeros()); drones];
    for (j, (state, &k)) in out.states.iter().zip(indices.iter()).enumerate() {
        let err = flight.load_att[k].inverse() * state.att;
        let t = flight.t_s[k];
        let drone_force_sq_n2 = if params.has_force_channel() {
            recent.retain(|&(end, _, _)| end > t - FORCE_AVERAGE_S + 1e-9);
            for i in 0..drones {
                let modelled = out.drone_forces[j * drones + i];
                let r = force_residual(&mut cursor, params, i, previous_t, t, &modelled);
                recent.push((t, t - previous_t, r));
            }
            // Intervals ending together belong to the drones in order.
            means.fill((0.0, Vector3::zeros()));
            for (n, &(_, span, r)) in recent.iter().enumerate() {
                let (weight, total) = &mut means[n % drones];
                *weight += span;
                *total += r * span;
            }
            means
                .iter()
                .map(|(w, r)| if *w > 0.0 { (r / *w).norm_squared() } else { 0.0 })
                .sum::<f64>()
                / drones.max(1) as f64
        } else {
            0.0
        };
        previous_t = t;
        samples.push(Residual {
            flight: window.flight,
            sample: k,
            window: window.index,
            pos_m: state.pos - flight.load_pos[k],
            att_rad: err.scaled_axis(),
            drone_force_sq_n2,
        });
    }
}

/// The span a sample's force residual is the mean over (within its window): the effects the
/// force balance shows (masses, drag, wind) change at the mission's pace, while what the 10 Hz
/// replay cannot follow (the drones' and cables' fast motion) and the velocities' noise average out.
const FORCE_AVERAGE_S: f64 = 0.5;

/// Drone i's force balance over (t0, t1]: m a = -f b3 + m g e3 + F_cable + F_drag, with the
/// thrust f unknown, holds across the thrust axis b3. The measured side is the mean acceleration
/// (the velocity change of the drone's spline) and the smoothed thrust axis at the interval's
/// middle; the model's is the mean cable force `cable` plus rotor drag. Model minus measured.
fn force_residual(
    cursor: &mut DroneCursor<'_>,
    params: &Params,
    i: usize,
    t0: f64,
    t1: f64,
    cable: &Vector3<f64>,
) -> Vector3<f64> {
    // Logged drone states lag the truth by the latency, as in the model.
    let lag = params.sensor_latency_s;
    let (a, b) = (cursor.at(i, t0 + lag), cursor.at(i, t1 + lag));
    let mid_t = 0.5 * (t0 + t1) + lag;
    let mid = cursor.at(i, mid_t);
    let b3 = cursor.thrust_axis(i, mid_t);
    let across = |v: Vector3<f64>| v - b3 * b3.dot(&v);
    let acc = (b.vel - a.vel) / (t1 - t0).max(1e-6);
    let measured = (acc - Vector3::z() * GRAVITY_M_S2) * params.drone_mass_kg;
    let air = mid.vel - Vector3::from(params.wind_ned_m_s);
    let modelled = cable - air * params.drone_drag_n_s_m;
    across(modelled - measured)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnose::model::tests::hovering_flight;

    #[test]
    fn residuals_do_not_depend_on_the_thread_count() {
        let p = Params {
            drone_mass_kg: 2.0,
            ..Params::musls_rig()
        };
        let mut flights = vec![hovering_flight(3, 1.0, 12.0, &p), hovering_flight(3, 1.2, 9.0, &p)];
        // Off its equilibrium, so the windows differ from one another.
        for (k, pos) in flights[1].load_pos.iter_mut().enumerate() {
            pos.x += 0.02 * (k as f64 * 0.3).sin();
        }
        flights[1] = flights[1].clone().with_tracks_from_samples();
        let replay = Replay::default();
        let one = residuals_on(&flights, &p, &replay, 1);
        assert!(one.windows.iter().all(|&w| w >= 3), "{:?}", one.windows);
        assert!(
            one.samples.iter().any(|r| r.drone_force_sq_n2 > 0.0),
            "the force channel is scored"
        );
        // The vector the catch-all is trained on is the same cost, channel for channel.
        let v = one.vector();
        assert_eq!(v.len(), 7 * one.samples.len());
        assert!(
            (v.norm_squared() - one.cost()).abs() <= 1e-12 * one.cost(),
            "{} vs {}",
            v.norm_squared(),
            one.cost()
        );
        for threads in [2, 3, 64] {
            let many = residuals_on(&flights, &p, &replay, threads);
            assert_eq!(many.windows, one.windows);
            assert_eq!(many.samples.len(), one.samples.len());
            let same = many.samples.iter().zip(&one.samples).all(|(a, b)| {
                (a.flight, a.window, a.sample, a.pos_m, a.att_rad, a.drone_force_sq_n2)
                    == (b.flight, b.window, b.sample, b.pos_m, b.att_rad, b.drone_force_sq_n2)
            });
            assert!(same, "{threads} threads");
        }
    }

    /// Hovering drones held still, tilted as their force balance needs (`tilted`) or level.
    fn hover_with_drone_tilt(p: &Params, tilted: bool) -> (Flight, Vec<Vector3<f64>>) {
        let mut flight = hovering_flight(3, 1.0, 10.0, p);
        let attachments = attachment_points(&flight, p);
        // Each cable's static tension from geometry; the force on the drone pulls down its cable.
        let forces: Vec<Vector3<f64>> = (0..3)
            .map(|i| {
                let u = (flight.drone_pos[i][0] - flight.load_pos[0] - attachments[i]).normalize();
                let tension = p.load_mass_kg * GRAVITY_M_S2 / (3.0 * -u.z);
                -u * tension
            })
            .collect();
        if tilted {
            for (i, f) in forces.iter().enumerate() {
                // f b3 = m g e3 + F_cable at rest: the thrust axis balances both.
                let b3 = (Vector3::z() * (p.drone_mass_kg * GRAVITY_M_S2) + f).normalize();
                let att = nalgebra::UnitQuaternion::rotation_between(&Vector3::z(), &b3).expect("not opposite");
                flight.drone_att[i].fill(att);
            }
        }
        (flight.with_tracks_from_samples(), forces)
    }

    #[test]
    fn a_drone_at_rest_balances_its_cable_across_its_thrust_axis() {
        let p = Params {
            drone_mass_kg: 2.0,
            ..Params::musls_rig()
        };
        let replay = Replay::default();
        let settled = |flight: &Flight, r: &Residual| {
            let starts = window_starts(flight, &replay);
            flight.t_s[r.sample] - flight.t_s[starts[r.window]] > 0.5
        };
        // Tilted as the cable's pull needs: nothing left once the cable's stretch has settled.
        let (flight, _) = hover_with_drone_tilt(&p, true);
        let res = residuals_on(std::slice::from_ref(&flight), &p, &replay, 1);
        let worst = res
            .samples
            .iter()
            .filter(|r| settled(&flight, r))
            .map(|r| r.drone_force_sq_n2.sqrt())
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "{worst} N left on a balanced drone");
        // Level: the cable's whole horizontal pull is unexplained.
        let (flight, forces) = hover_with_drone_tilt(&p, false);
        let horizontal = forces[0].xy().norm();
        let res = residuals_on(std::slice::from_ref(&flight), &p, &replay, 1);
        for r in res.samples.iter().filter(|r| settled(&flight, r)) {
            let n = r.drone_force_sq_n2.sqrt();
            assert!(
                (n / horizontal - 1.0).abs() < 0.01,
                "{n} N, the cable pulls {horizontal} N across"
            );
        }
    }
}
