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
    /// The same balance along the thrust, N^2, where the log holds the thrust the autopilots
    /// asked for (else zero): a channel of its own, as its noise (the thrust setpoint's, sampled)
    /// is not the balance's across the thrust.
    pub drone_thrust_sq_n2: f64,
    /// Whether the two are scored here: only once their average spans FORCE_AVERAGE_S of the
    /// window, the restart's transient in the model's cable tensions rung down.
    pub force_scored: bool,
}

/// The gap of the contract: RMS load position and attitude error; drone positions are the
/// replay's input here, so there is no drone gap (null). The drones' force balance is, where
/// their mass is known: RMS per drone of its force residual across the thrust and, where the
/// thrust is logged, along it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gap {
    pub load_pos_rms_m: f64,
    pub load_att_rms_deg: f64,
    pub drone_pos_rms_m: Option<f64>,
    pub drone_force_rms_n: Option<f64>,
    pub drone_thrust_rms_n: Option<f64>,
}

/// All residuals of a set of flights under one parameter set.
#[derive(Debug, Clone, Default)]
pub struct Residuals {
    pub samples: Vec<Residual>,
    /// Window count per flight.
    pub windows: Vec<usize>,
    /// Whether the drones' force balance was scored (their mass is known)...
    pub has_force_channel: bool,
    /// ... and along their thrust (some flight logged it).
    pub has_thrust_channel: bool,
}

/// Metres of position error an attitude error of one radian weighs as in the fit's cost: the
/// load's size, so a tilt counts like the displacement of its edge.
pub const ATT_WEIGHT_M_PER_RAD: f64 = 0.3;
/// Metres a newton of drone force residual weighs as: 0.05 N (about twice the force floor of
/// drones flown on 3 mm-noisy odometry, whose velocities give their acceleration) like 2.5 mm of
/// load position, itself about half the position floor of such flights.
pub const FORCE_WEIGHT_M_PER_N: f64 = 0.05;
/// The same along the thrust: 0.1 N, about twice its floor (0.05 N with the thrust setpoint logged
/// at 50 Hz, as PX4 logs it: the setpoint's jitter, sampled, averages out over FORCE_AVERAGE_S
/// only that far), like 2.5 mm of load position.
pub const THRUST_WEIGHT_M_PER_N: f64 = 0.025;

/// Entries per sample in [`Residuals::vector`].
pub const RESIDUAL_VECTOR_LEN: usize = 8;

/// One sample's contribution to the fit's cost.
fn sample_cost(r: &Residual) -> f64 {
    r.pos_m.norm_squared()
        + (ATT_WEIGHT_M_PER_RAD * r.att_rad.norm()).powi(2)
        + FORCE_WEIGHT_M_PER_N.powi(2) * r.drone_force_sq_n2
        + THRUST_WEIGHT_M_PER_N.powi(2) * r.drone_thrust_sq_n2
}

impl Residuals {
    pub fn gap(&self) -> Gap {
        let n = self.samples.len().max(1) as f64;
        let pos = self.samples.iter().map(|r| r.pos_m.norm_squared()).sum::<f64>() / n;
        let att = self.samples.iter().map(|r| r.att_rad.norm_squared()).sum::<f64>() / n;
        let scored = self.samples.iter().filter(|r| r.force_scored);
        let n_force = scored.clone().count().max(1) as f64;
        let force = scored.clone().map(|r| r.drone_force_sq_n2).sum::<f64>() / n_force;
        let thrust = scored.map(|r| r.drone_thrust_sq_n2).sum::<f64>() / n_force;
        Gap {
            load_pos_rms_m: pos.sqrt(),
            load_att_rms_deg: att.sqrt().to_degrees(),
            drone_pos_rms_m: None,
            drone_force_rms_n: self.has_force_channel.then(|| force.sqrt()),
            drone_thrust_rms_n: self.has_thrust_channel.then(|| thrust.sqrt()),
        }
    }

    /// The fit's cost: mean squared position error plus weighted attitude and force errors.
    pub fn cost(&self) -> f64 {
        let n = self.samples.len().max(1) as f64;
        self.samples.iter().map(sample_cost).sum::<f64>() / n
    }

    /// The residuals as one vector whose squared norm is [`Residuals::cost`]: per sample its
    /// position, weighted attitude and weighted force residuals, over the square root of the count.
    pub fn vector(&self) -> nalgebra::DVector<f64> {
        self.vector_where(|_| true)
    }

    /// [`Residuals::vector`] of the samples `keep` picks: its squared norm is their mean cost.
    pub fn vector_where(&self, keep: impl Fn(&Residual) -> bool) -> nalgebra::DVector<f64> {
        let kept: Vec<&Residual> = self.samples.iter().filter(|r| keep(r)).collect();
        let norm = 1.0 / (kept.len().max(1) as f64).sqrt();
        let mut v = Vec::with_capacity(RESIDUAL_VECTOR_LEN * kept.len());
        for r in kept {
            v.extend(r.pos_m.iter().copied());
            v.extend(r.att_rad.iter().map(|a| ATT_WEIGHT_M_PER_RAD * a));
            v.push(FORCE_WEIGHT_M_PER_N * r.drone_force_sq_n2.max(0.0).sqrt());
            v.push(THRUST_WEIGHT_M_PER_N * r.drone_thrust_sq_n2.max(0.0).sqrt());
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
    residuals_on(flights, params, replay, available_threads())
}

fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn residuals_on(flights: &[Flight], params: &Params, replay: &Replay, threads: usize) -> Residuals {
    Replayed::on(flights, params, replay, threads).residuals(flights, params)
}

/// The model's replays of every window of some flights under one parameter set, kept: a parameter
/// set that differs only in drone-side effects (the drones' thrust scale and rotor drag, which
/// only their force balance feels) is scored on them ([`Replayed::residuals`]) without replaying.
pub struct Replayed {
    runs: Vec<(Window, WindowRun)>,
    windows: Vec<usize>,
}

impl Replayed {
    pub fn new(flights: &[Flight], params: &Params, replay: &Replay) -> Self {
        Self::on(flights, params, replay, available_threads())
    }

    fn on(flights: &[Flight], params: &Params, replay: &Replay, threads: usize) -> Self {
        let (tasks, windows) = windows_of(flights, replay);
        let attachments: Vec<Vec<Vector3<f64>>> = flights.iter().map(|f| attachment_points(f, params)).collect();
        let runs = in_parallel(&tasks, threads, |chunk| {
            chunk
                .iter()
                .map(|window| {
                    let f = window.flight;
                    (
                        *window,
                        WindowRun::new(&flights[f], params, &attachments[f], replay, window),
                    )
                })
                .collect()
        });
        Self { runs, windows }
    }

    /// The residuals of `params` on the `flights` these replays were made of; `params` must
    /// differ from theirs in drone-side effects only.
    pub fn residuals(&self, flights: &[Flight], params: &Params) -> Residuals {
        let mut samples = Vec::new();
        for (window, run) in &self.runs {
            score(&flights[window.flight], params, window, run, &mut samples);
        }
        residuals_from(flights, params, samples, self.windows.clone())
    }
}

fn residuals_from(flights: &[Flight], params: &Params, samples: Vec<Residual>, windows: Vec<usize>) -> Residuals {
    Residuals {
        samples,
        windows,
        has_force_channel: params.has_force_channel(),
        has_thrust_channel: params.has_force_channel()
            && flights.iter().any(|f| f.drone_thrust.iter().any(|t| !t.is_empty())),
    }
}

/// The restart windows of `flights`, in order, and how many each flight has.
fn windows_of(flights: &[Flight], replay: &Replay) -> (Vec<Window>, Vec<usize>) {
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
    (tasks, windows)
}

/// `run` over contiguous chunks of `tasks` on up to `threads` threads, the results joined in order.
fn in_parallel<T: Send>(tasks: &[Window], threads: usize, run: impl Fn(&[Window]) -> Vec<T> + Sync) -> Vec<T> {
    let threads = threads.clamp(1, tasks.len().max(1));
    if threads <= 1 {
        return run(tasks);
    }
    let chunk_len = tasks.len().div_ceil(threads).max(1);
    let run = &run;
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
}

/// One restart window: which flight, its number there, its first sample.
#[derive(Debug, Clone, Copy)]
struct Window {
    flight: usize,
    index: usize,
    start: usize,
}

/// One window's replay: the samples it scores, the model's prediction at them.
struct WindowRun {
    indices: Vec<usize>,
    out: Prediction,
}

impl WindowRun {
    /// The model from the logged state at the window's first sample for `replay.window_s`.
    fn new(flight: &Flight, params: &Params, attachments: &[Vector3<f64>], replay: &Replay, window: &Window) -> Self {
        let k0 = window.start;
        let indices: Vec<usize> = scored_samples(flight, replay, k0).collect();
        let times: Vec<f64> = indices.iter().map(|&k| flight.t_s[k]).collect();
        let start = restart_state(flight, params, attachments, k0);
        let mut out = Prediction::default();
        predict(flight, params, attachments, start, flight.t_s[k0], &times, &mut out);
        Self { indices, out }
    }
}

/// A window's replay against the logged load and the drones' force balance.
fn score(flight: &Flight, params: &Params, window: &Window, run: &WindowRun, samples: &mut Vec<Residual>) {
    let WindowRun { indices, out } = run;
    let drones = flight.drones();
    let mut cursor = flight.drone_cursor();
    let t_start = flight.t_s[window.start];
    let mut previous_t = t_start;
    // Each interval's force residual per drone (its end, its span, the residual), the window's
    // last FORCE_AVERAGE_S of them.
    let mut recent: Vec<(f64, f64, ForceResidual)> = Vec::new();
    let mut means = vec![(0.0, ForceResidual::default()); drones];
    for (j, (state, &k)) in out.states.iter().zip(indices.iter()).enumerate() {
        let err = flight.load_att[k].inverse() * state.att;
        let t = flight.t_s[k];
        let (mut drone_force_sq_n2, mut drone_thrust_sq_n2) = (0.0, 0.0);
        let force_scored = params.has_force_channel() && t - t_start >= FORCE_AVERAGE_S - 1e-9;
        if params.has_force_channel() {
            recent.retain(|&(end, _, _)| end > t - FORCE_AVERAGE_S + 1e-9);
            for i in 0..drones {
                let modelled = out.drone_forces[j * drones + i];
                let r = force_residual(&mut cursor, params, i, previous_t, t, &modelled);
                recent.push((t, t - previous_t, r));
            }
            // Intervals ending together belong to the drones in order.
            means.fill((0.0, ForceResidual::default()));
            for (n, (_, span, r)) in recent.iter().enumerate() {
                let (weight, total) = &mut means[n % drones];
                *weight += span;
                total.across += r.across * *span;
                total.along += r.along * *span;
            }
            for (w, r) in means.iter().filter(|(w, _)| *w > 0.0) {
                drone_force_sq_n2 += (r.across / *w).norm_squared();
                drone_thrust_sq_n2 += (r.along / *w).powi(2);
            }
            drone_force_sq_n2 /= drones.max(1) as f64;
            drone_thrust_sq_n2 /= drones.max(1) as f64;
        }
        if !force_scored {
            (drone_force_sq_n2, drone_thrust_sq_n2) = (0.0, 0.0);
        }
        previous_t = t;
        samples.push(Residual {
            flight: window.flight,
            sample: k,
            window: window.index,
            pos_m: state.pos - flight.load_pos[k],
            att_rad: err.scaled_axis(),
            drone_force_sq_n2,
            drone_thrust_sq_n2,
            force_scored,
        });
    }
}

/// The span a sample's force residual is the mean over (within its window): the effects the
/// force balance shows (masses, drag, wind) change at the mission's pace, while what the 10 Hz
/// replay cannot follow (the drones' and cables' fast motion) and the velocities' noise average out.
const FORCE_AVERAGE_S: f64 = 0.5;

/// Drone i's force balance over (t0, t1]: m a = -f b3 + m g e3 + F_cable + F_drag. The measured
/// side is the mean acceleration (the velocity change of the drone's spline) and the smoothed
/// thrust axis b3 at the interval's middle; the model's is the mean cable force `cable`, rotor
/// drag and, where the log holds the thrust f asked for, that times the thrust scale. Without f
/// the balance holds only across b3. Model minus measured.
fn force_residual(
    cursor: &mut DroneCursor<'_>,
    params: &Params,
    i: usize,
    t0: f64,
    t1: f64,
    cable: &Vector3<f64>,
) -> ForceResidual {
    // Logged drone states lag the truth by the latency, as in the model.
    let lag = params.sensor_latency_s;
    let (a, b) = (cursor.at(i, t0 + lag), cursor.at(i, t1 + lag));
    let mid_t = 0.5 * (t0 + t1) + lag;
    let mid = cursor.at(i, mid_t);
    let b3 = cursor.thrust_axis(i, mid_t);
    let acc = (b.vel - a.vel) / (t1 - t0).max(1e-6);
    let measured = (acc - Vector3::z() * GRAVITY_M_S2) * params.drone_mass_kg;
    let air = mid.vel - Vector3::from(params.wind_ned_m_s);
    let modelled = cable - air * params.drone_drag_n_s_m;
    let r = modelled - measured;
    let along = b3.dot(&r);
    ForceResidual {
        across: r - b3 * along,
        // The thrust was logged when it was asked for: it does not lag with the states.
        along: cursor
            .mean_thrust_n(i, t0, t1)
            .map_or(0.0, |f| along - f * params.thrust_scale),
    }
}

/// A drone's force residual across its thrust axis (N, NED) and along it (N, zero where the
/// thrust is not logged).
#[derive(Debug, Clone, Copy, Default)]
struct ForceResidual {
    across: Vector3<f64>,
    along: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnose::model::tests::hovering_flight;
    use crate::diagnose::thrust::ThrustTrack;

    #[test]
    fn residuals_do_not_depend_on_the_thread_count() {
        let p = rig_knowing_the_drones_mass();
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
        assert_eq!(v.len(), RESIDUAL_VECTOR_LEN * one.samples.len());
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

    /// The musls rig with the drones' mass known: the force balance is scored.
    fn rig_knowing_the_drones_mass() -> Params {
        Params {
            drone_mass_kg: 2.0,
            ..Params::musls_rig()
        }
    }

    /// Whether a residual is half a second into its window, the cables' stretch settled.
    fn settled(flight: &Flight, replay: &Replay, r: &Residual) -> bool {
        since_restart_s(flight, replay, r) > 0.5
    }

    fn since_restart_s(flight: &Flight, replay: &Replay, r: &Residual) -> f64 {
        let starts = window_starts(flight, replay);
        flight.t_s[r.sample] - flight.t_s[starts[r.window]]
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
        let p = rig_knowing_the_drones_mass();
        let replay = Replay::default();
        // Tilted as the cable's pull needs: nothing left once the cable's stretch has settled.
        let (flight, _) = hover_with_drone_tilt(&p, true);
        let res = residuals_on(std::slice::from_ref(&flight), &p, &replay, 1);
        let worst = res
            .samples
            .iter()
            .filter(|r| settled(&flight, &replay, r))
            .map(|r| r.drone_force_sq_n2.sqrt())
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "{worst} N left on a balanced drone");
        // Level: the cable's whole horizontal pull is unexplained.
        let (flight, forces) = hover_with_drone_tilt(&p, false);
        let horizontal = forces[0].xy().norm();
        let res = residuals_on(std::slice::from_ref(&flight), &p, &replay, 1);
        for r in res.samples.iter().filter(|r| settled(&flight, &replay, r)) {
            let n = r.drone_force_sq_n2.sqrt();
            assert!(
                (n / horizontal - 1.0).abs() < 0.01,
                "{n} N, the cable pulls {horizontal} N across"
            );
        }
        // The force balance is scored only once its average lies wholly after the restart, and its
        // gap is over those samples alone.
        for r in &res.samples {
            let since = since_restart_s(&flight, &replay, r);
            assert_eq!(
                r.force_scored,
                since > FORCE_AVERAGE_S - 1e-6,
                "{since} s after the restart"
            );
            assert!(r.force_scored || r.drone_force_sq_n2 == 0.0);
        }
        let gap = res.gap().drone_force_rms_n.expect("a force channel");
        assert!(
            (gap / horizontal - 1.0).abs() < 0.01,
            "gap {gap} N, pull {horizontal} N"
        );
    }

    #[test]
    fn kept_replays_score_a_drone_side_effect_as_a_fresh_replay_does() {
        let p = rig_knowing_the_drones_mass();
        let (mut flight, _) = hover_with_drone_tilt(&p, true);
        // Off its equilibrium, so the load swings, and a thrust logged.
        for (k, pos) in flight.load_pos.iter_mut().enumerate() {
            pos.y += 0.03 * (k as f64 * 0.2).sin();
        }
        let mut flight = flight.with_tracks_from_samples();
        let times: Vec<f64> = (0..=200).map(|k| k as f64 * 0.05).collect();
        flight.drone_thrust = vec![ThrustTrack::from_samples(&times, &vec![25.0; times.len()]); 3];
        let flights = [flight];
        let replay = Replay::default();
        let kept = Replayed::new(&flights, &p, &replay);
        let key = |r: &Residual| {
            (
                r.flight,
                r.window,
                r.sample,
                r.pos_m,
                r.att_rad,
                r.drone_force_sq_n2,
                r.drone_thrust_sq_n2,
            )
        };
        for changed in [
            Params {
                thrust_scale: 0.8,
                ..p.clone()
            },
            Params {
                drone_drag_n_s_m: 0.5,
                ..p.clone()
            },
        ] {
            let fresh = residuals(&flights, &changed, &replay);
            let scored = kept.residuals(&flights, &changed);
            assert_eq!(scored.windows, fresh.windows);
            assert!(scored.samples.iter().map(key).eq(fresh.samples.iter().map(key)));
            assert!(scored.has_thrust_channel);
        }
        let base = kept.residuals(&flights, &p).cost();
        let weak = kept
            .residuals(
                &flights,
                &Params {
                    thrust_scale: 0.8,
                    ..p.clone()
                },
            )
            .cost();
        assert!(weak != base, "the thrust scale is felt");
    }

    #[test]
    fn a_logged_thrust_balances_along_the_axis_too_and_shows_its_scale() {
        let p = rig_knowing_the_drones_mass();
        let replay = Replay::default();
        let (mut flight, forces) = hover_with_drone_tilt(&p, true);
        // The thrust each drone needs, logged at 50 Hz over the whole flight.
        let times: Vec<f64> = (0..=(flight.duration_s() * 50.0).ceil() as usize)
            .map(|k| flight.t_s[0] + k as f64 * 0.02)
            .collect();
        // Tracks without samples (a log without the thrust) make no thrust channel.
        flight.drone_thrust = vec![ThrustTrack::default(); 3];
        assert!(!residuals_on(std::slice::from_ref(&flight), &p, &replay, 1).has_thrust_channel);
        let needed: Vec<f64> = forces
            .iter()
            .map(|f| (Vector3::z() * (p.drone_mass_kg * GRAVITY_M_S2) + f).norm())
            .collect();
        flight.drone_thrust = needed
            .iter()
            .map(|&f| ThrustTrack::from_samples(&times, &vec![f; times.len()]))
            .collect();
        // The worst settled residual across the thrust axis and along it.
        let worst = |p: &Params| {
            let res = residuals_on(std::slice::from_ref(&flight), p, &replay, 1);
            assert!(res.has_thrust_channel);
            res.samples
                .iter()
                .filter(|r| settled(&flight, &replay, r))
                .map(|r| (r.drone_force_sq_n2.sqrt(), r.drone_thrust_sq_n2.sqrt()))
                .fold((0.0, 0.0), |(a, b), (x, y)| (f64::max(a, x), f64::max(b, y)))
        };
        let (across, along) = worst(&p);
        assert!(
            across < 0.02 && along < 0.02,
            "{across} N, {along} N left on a balanced drone"
        );
        // Rotors giving 10 % less than asked for leave a tenth of the thrust unbalanced, along it.
        let (across, weak) = worst(&Params {
            thrust_scale: 0.9,
            ..p.clone()
        });
        assert!(across < 0.02, "{across} N across");
        let expected = 0.1 * needed.iter().map(|f| f * f).sum::<f64>().sqrt() / 3f64.sqrt();
        assert!((weak / expected - 1.0).abs() < 0.01, "{weak} N against {expected} N");
    }
}
