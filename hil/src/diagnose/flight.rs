//! A flight prepared for the gap diagnosis: the drones' measured motion (the model's input) and the
//! load's measured pose (what the model must predict), on one time base, in NED.

use anyhow::Context;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use slung_firmware::Phase;
use slung_firmware::daemon::DaemonConfig;
use slung_firmware::daemon::run::MOCAP_TOPIC;
use slung_proto::msg::VehicleOdometry;
use slung_proto::ulog::file::{Dataset, UlogFile, Value};

use super::model::Params;
use super::smoothing::{local_cubic_with_velocity, local_quadratic};
use super::thrust::ThrustTrack;
use crate::fly::DRONE_CONFIG_INFO_KEY;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use crate::logs::musls::{MuslsLog, StageName};

/// The time base of a flight read from a ULog: 10 Hz, as the musls logs.
const ULOG_SAMPLE_US: u64 = 100_000;
/// Half the span the drones' measured positions are smoothed over: their estimates' noise would
/// otherwise shake the cables' upper ends (and, through the cables' damping, the load). Drone
/// motion at the swing's frequencies passes with well under 1 % loss.
const DRONE_SMOOTHING_HALF_WIDTH_S: f64 = 0.3;
/// Half the span the load's restart velocity is fitted over: wide enough to average the motion
/// capture's noise at 100 Hz, short against the swing (a 2 % slope loss at 2 rad/s).
const LOAD_RATE_HALF_WIDTH_S: f64 = 0.15;

/// The drones' configuration a `fly` log holds, as the nominal model.
fn nominal_rig(log: &UlogFile) -> anyhow::Result<Option<Params>> {
    let Some(value) = log.info.get(DRONE_CONFIG_INFO_KEY) else {
        return Ok(None);
    };
    let Value::Str(text) = value else {
        anyhow::bail!("is not text");
    };
    let config = DaemonConfig::from_toml(text).map_err(|(key, problem)| anyhow::anyhow!("{key}: {problem}"))?;
    Ok(Some(Params::from_config(&config.core, &config.estimator)))
}

/// One logged series of positions or attitudes, interpolated between its samples.
pub(super) struct Series<T> {
    t_us: Vec<u64>,
    /// The same times in seconds, for fits.
    pub(super) t_s: Vec<f64>,
    pub(super) values: Vec<T>,
}

impl<T: Copy> Series<T> {
    /// `fields` of `d` made into values by `make` (None: a sample to skip); strictly increasing time.
    pub(super) fn of<const N: usize>(
        d: &Dataset,
        fields: [&str; N],
        make: impl Fn([f64; N]) -> Option<T>,
    ) -> anyhow::Result<Self> {
        let t_us = d.timestamps_us().context("no timestamp")?;
        let mut columns = Vec::with_capacity(N);
        for name in fields {
            columns.push(
                d.column(name)
                    .map(|c| c.to_f64_vec())
                    .with_context(|| format!("no field {name}"))?,
            );
        }
        let mut series = Series {
            t_us: Vec::with_capacity(t_us.len()),
            t_s: Vec::new(),
            values: Vec::with_capacity(t_us.len()),
        };
        for (k, &t) in t_us.iter().enumerate() {
            let raw: [f64; N] = core::array::from_fn(|j| columns[j][k]);
            if series.t_us.last().is_some_and(|&last| t <= last) || !raw.iter().all(|v| v.is_finite()) {
                continue;
            }
            if let Some(v) = make(raw) {
                series.t_us.push(t);
                series.values.push(v);
            }
        }
        if series.t_us.len() < 2 {
            anyhow::bail!("fewer than two valid samples");
        }
        series.t_s = series.t_us.iter().map(|&t| t as f64 * 1e-6).collect();
        Ok(series)
    }

    /// `blend(a, b, s)` between the samples around `t_us`; held at the ends.
    fn at(&self, t_us: u64, blend: impl Fn(&T, &T, f64) -> T) -> T {
        interpolate(&self.t_s, &self.values, t_us as f64 * 1e-6, blend)
    }
}

fn positions(d: &Dataset, fields: [&str; 3]) -> anyhow::Result<Series<Vector3<f64>>> {
    Series::of(d, fields, |[x, y, z]| Some(Vector3::new(x, y, z)))
}

/// The EKF's velocity in NED from `vehicle_odometry`, whichever frame it was sent in (read as the
/// daemon reads it); None where the log has none.
fn odometry_velocities(d: &Dataset) -> Option<Series<Vector3<f64>>> {
    let fields = [
        "velocity[0]",
        "velocity[1]",
        "velocity[2]",
        "velocity_frame",
        "q[0]",
        "q[1]",
        "q[2]",
        "q[3]",
    ];
    Series::of(d, fields, |[x, y, z, frame, qw, qx, qy, qz]| {
        let odometry = VehicleOdometry {
            velocity: [x, y, z].map(|v| v as f32),
            velocity_frame: frame as u8,
            q: [qw, qx, qy, qz].map(|v| v as f32),
            ..VehicleOdometry::default()
        };
        odometry.velocity_ned().map(|v| Vector3::from(v.map(f64::from)))
    })
    .ok()
}

fn attitudes(d: &Dataset) -> anyhow::Result<Series<UnitQuaternion<f64>>> {
    Series::of(d, ["q[0]", "q[1]", "q[2]", "q[3]"], |[w, x, y, z]| {
        let q = Quaternion::new(w, x, y, z);
        (q.norm() > 1e-6).then(|| UnitQuaternion::from_quaternion(q))
    })
}

/// `blend(a, b, s)` between the samples (at ascending `times`, at least one) around `t`; held at
/// the ends.
fn interpolate<T: Copy>(times: &[f64], values: &[T], t: f64, blend: impl Fn(&T, &T, f64) -> T) -> T {
    let k = times.partition_point(|&x| x <= t);
    if k == 0 {
        return values[0];
    }
    if k == times.len() {
        return values[k - 1];
    }
    let (t0, t1) = (times[k - 1], times[k]);
    blend(&values[k - 1], &values[k], (t - t0) / (t1 - t0))
}

fn lerp(a: &Vector3<f64>, b: &Vector3<f64>, s: f64) -> Vector3<f64> {
    a.lerp(b, s)
}

fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, s: f64) -> UnitQuaternion<f64> {
    a.slerp(b, s)
}

/// A body's track as logged: positions (and, for the load, attitudes) at their own sample times.
#[derive(Debug, Clone, Default)]
pub struct Track {
    pub t_s: Vec<f64>,
    pub pos: Vec<Vector3<f64>>,
    /// At the same times.
    pub att: Vec<UnitQuaternion<f64>>,
    /// Measured velocities (NED) at the same times; empty where not logged (mocap positions alone).
    pub vel: Vec<Vector3<f64>>,
    /// False for a sample to leave out (a repeat during a mocap dropout).
    pub valid: Vec<bool>,
}

impl Track {
    /// Positions, attitudes and velocities (where measured, else empty), every sample valid: a
    /// drone's track.
    fn drone(t_s: Vec<f64>, pos: Vec<Vector3<f64>>, att: Vec<UnitQuaternion<f64>>, vel: Vec<Vector3<f64>>) -> Self {
        Track {
            valid: vec![true; pos.len()],
            t_s,
            pos,
            att,
            vel,
        }
    }

    fn position(&self, k: usize) -> Option<Vector3<f64>> {
        self.valid[k].then(|| self.pos[k])
    }

    /// The position at `t_s` smoothed over `half_width_s` each side; interpolated where too few
    /// samples are in reach.
    fn smoothed(&self, t_s: f64, half_width_s: f64) -> Vector3<f64> {
        smoothed(&self.t_s, &self.pos, &self.valid, t_s, half_width_s)
    }

    /// Body z (NED) at `t_s`, smoothed over `half_width_s` each side as the positions are.
    fn smoothed_thrust_axis(&self, t_s: f64, half_width_s: f64) -> Vector3<f64> {
        let axis = |k: usize| self.valid[k].then(|| self.att[k] * Vector3::z());
        match local_quadratic(&self.t_s, axis, t_s, half_width_s) {
            Some(fit) if fit.value.norm() > 1e-6 => fit.value.normalize(),
            _ => interpolate(&self.t_s, &self.att, t_s, slerp) * Vector3::z(),
        }
    }

    /// Position and velocity at `t_s` from both measurements (the track has velocities; `noise`
    /// is its own), fitted over `half_width_s` each side; the positions alone where too few
    /// samples are in reach.
    fn smoothed_with_velocity(&self, noise: TrackNoise, t_s: f64, half_width_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let sample = |values: &[Vector3<f64>], k: usize| self.valid[k].then(|| values[k]);
        let sigmas = (noise.position_m, noise.velocity_m_s);
        match local_cubic_with_velocity(
            &self.t_s,
            |k| sample(&self.pos, k),
            |k| sample(&self.vel, k),
            sigmas,
            t_s,
            half_width_s,
        ) {
            Some(fit) => (fit.value, fit.rate),
            None => (
                self.smoothed(t_s, half_width_s),
                interpolate(&self.t_s, &self.vel, t_s, lerp),
            ),
        }
    }

    /// Position, velocity and body angular velocity at `t_s`, fitted over `LOAD_RATE_HALF_WIDTH_S`
    /// each side; `centre` is the attitude at `t_s`, which the rotations are taken relative to.
    /// Interpolated position and zero rates where too few samples are in reach.
    fn fit(&self, t_s: f64, centre: UnitQuaternion<f64>) -> LoadFit {
        let h = LOAD_RATE_HALF_WIDTH_S;
        let (pos, vel) = match local_quadratic(&self.t_s, |k| self.position(k), t_s, h) {
            Some(f) => (f.value, f.rate),
            None => (self.smoothed(t_s, h), Vector3::zeros()),
        };
        // d/dt log(q_c^-1 q(t)) at the centre is the body rate.
        let relative = |k: usize| self.valid[k].then(|| (centre.inverse() * self.att[k]).scaled_axis());
        let omega = local_quadratic(&self.t_s, relative, t_s, h).map_or_else(Vector3::zeros, |f| f.rate);
        LoadFit { pos, vel, omega }
    }

    /// Position noise (one axis, metres) of the track.
    pub fn position_noise_m(&self) -> Option<f64> {
        white_noise_sigma(&self.pos, &self.valid)
    }

    /// The noise on each of the track's measurements (zero where it has none or too few samples).
    pub fn noise(&self) -> TrackNoise {
        TrackNoise {
            position_m: self.position_noise_m().unwrap_or(0.0),
            velocity_m_s: white_noise_sigma(&self.vel, &self.valid).unwrap_or(0.0),
        }
    }
}

/// One axis's standard deviation of the measurement noise on a track.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackNoise {
    pub position_m: f64,
    pub velocity_m_s: f64,
}

/// `values` (at `times`, `valid` per sample) at `t_s` smoothed over `half_width_s` each side;
/// interpolated where too few samples are in reach.
fn smoothed(times: &[f64], values: &[Vector3<f64>], valid: &[bool], t_s: f64, half_width_s: f64) -> Vector3<f64> {
    if let Some(fit) = local_quadratic(times, |k| valid[k].then(|| values[k]), t_s, half_width_s) {
        return fit.value;
    }
    if values.is_empty() {
        // A log this short is refused by its caller; nothing here may fail first.
        return Vector3::zeros();
    }
    interpolate(times, values, t_s, lerp)
}

/// White measurement noise (one axis) on `values` from their fourth differences: for white noise
/// they have variance 70 sigma^2, and smooth motion contributes little between samples this close.
/// None with fewer than five samples in a row.
fn white_noise_sigma(values: &[Vector3<f64>], valid: &[bool]) -> Option<f64> {
    let mut sum = 0.0;
    let mut n = 0usize;
    for k in 2..values.len().saturating_sub(2) {
        if !(k - 2..=k + 2).all(|j| valid[j]) {
            continue;
        }
        let p = values;
        let d4 = p[k - 2] - p[k - 1] * 4.0 + p[k] * 6.0 - p[k + 1] * 4.0 + p[k + 2];
        sum += d4.norm_squared() / 3.0;
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64 / 70.0).sqrt())
}

/// The load's state fitted to its track around one sample: the model's state at a restart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadFit {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    /// Body frame (FRD).
    pub omega: Vector3<f64>,
}

/// One drone's spline between two samples, as a cubic in s = (t - t0) / h.
#[derive(Debug, Clone, Copy)]
struct DroneSegment {
    t0: f64,
    t1: f64,
    h: f64,
    c: [Vector3<f64>; 4],
    q0: Quaternion<f64>,
    q1: Quaternion<f64>,
    axis0: Vector3<f64>,
    axis1: Vector3<f64>,
}

impl DroneSegment {
    fn at(&self, t: f64) -> DroneState {
        let (pos, vel) = self.motion(t);
        let s = ((t - self.t0) / self.h).clamp(0.0, 1.0);
        // Normalised linear blending: between samples 0.1 s apart the rotation is small enough
        // that it matches slerp to well under a milliradian, without slerp's acos and sines.
        let att = UnitQuaternion::new_normalize(self.q0.lerp(&self.q1, s));
        DroneState { pos, vel, att }
    }

    /// Position and velocity at `t`, without the attitude.
    fn motion(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let s = ((t - self.t0) / self.h).clamp(0.0, 1.0);
        let [c0, c1, c2, c3] = &self.c;
        let pos = c0 + (c1 + (c2 + c3 * s) * s) * s;
        let vel = (c1 + (c2 * 2.0 + c3 * (3.0 * s)) * s) / self.h;
        (pos, vel)
    }

    /// The smoothed thrust axis at `t` ([`Flight::drone_thrust_axis`]); only the force balance
    /// needs it, so the model's steps do not pay for it.
    fn thrust_axis(&self, t: f64) -> Vector3<f64> {
        let s = ((t - self.t0) / self.h).clamp(0.0, 1.0);
        self.axis0.lerp(&self.axis1, s).normalize()
    }
}

/// The drones' splines where a model run last looked, so each step costs a polynomial rather than
/// a search and a spline's set-up.
pub struct DroneCursor<'a> {
    flight: &'a Flight,
    segments: Vec<Option<DroneSegment>>,
}

impl DroneCursor<'_> {
    /// Drone i at time t, as [`Flight::drone_at`] gives it.
    pub fn at(&mut self, i: usize, t: f64) -> DroneState {
        self.segment(i, t).at(t)
    }

    /// Drone i's position and velocity at time t (what a model step needs when the cables hang
    /// from the drones' centres).
    pub fn motion(&mut self, i: usize, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        self.segment(i, t).motion(t)
    }

    /// Drone i's smoothed thrust axis at time t.
    pub fn thrust_axis(&mut self, i: usize, t: f64) -> Vector3<f64> {
        self.segment(i, t).thrust_axis(t)
    }

    /// Drone i's mean logged thrust over [t0, t1], where it is logged.
    pub fn mean_thrust_n(&self, i: usize, t0: f64, t1: f64) -> Option<f64> {
        self.flight.drone_thrust.get(i)?.mean_n(t0, t1)
    }

    fn segment(&mut self, i: usize, t: f64) -> &DroneSegment {
        let f = self.flight;
        let last = f.t_s.len().saturating_sub(2);
        // Inside the segment, or past either end of the flight where the ends are held.
        let holds =
            |seg: &DroneSegment| (seg.t0 <= t || seg.t0 <= f.t_s[0]) && (t < seg.t1 || seg.t1 >= f.t_s[last + 1]);
        if !self.segments[i].as_ref().is_some_and(holds) {
            self.segments[i] = None;
        }
        self.segments[i].get_or_insert_with(|| f.drone_segment(i, f.segment(t)))
    }
}

/// One flight's measured motion.
#[derive(Debug, Clone)]
pub struct Flight {
    pub name: String,
    pub t_s: Vec<f64>,
    /// The phase (mission stage) in force at each sample.
    pub phase: Vec<&'static str>,
    pub load_pos: Vec<Vector3<f64>>,
    pub load_att: Vec<UnitQuaternion<f64>>,
    /// False where the load's measurement is a repeat of the previous one (a mocap dropout).
    pub load_valid: Vec<bool>,
    /// The load's state fitted to its track around each sample.
    pub load_fit: Vec<LoadFit>,
    /// `[drone][sample]`, smoothed.
    pub drone_pos: Vec<Vec<Vector3<f64>>>,
    /// `[drone][sample]`, the measured velocities smoothed; empty for a drone whose velocity is not
    /// logged (its spline's tangents then come from its positions).
    pub drone_vel: Vec<Vec<Vector3<f64>>>,
    /// `[drone][sample]`, the thrust axis (body z in NED) smoothed as the velocities are: the
    /// attitude that goes with the drones' smoothed acceleration in their force balance. The
    /// controller's jitter would otherwise tilt it against an acceleration that cannot follow.
    pub drone_thrust_axis: Vec<Vec<Vector3<f64>>>,
    pub drone_att: Vec<Vec<UnitQuaternion<f64>>>,
    /// `[drone]`, the thrust the autopilot asked for, in newtons; empty where it is not logged.
    pub drone_thrust: Vec<ThrustTrack>,
    /// Down coordinate of the load's centre when it rests on the ground.
    pub ground_z_m: f64,
    /// The rig the log says the drones were configured with (a `fly` log's), if it says.
    pub nominal: Option<Params>,
    /// The tracks as logged, which `load_fit` and `drone_pos` are derived from.
    pub load_track: Track,
    pub drone_tracks: Vec<Track>,
}

/// Position, velocity and attitude of one drone at a time between samples.
#[derive(Debug, Clone, Copy)]
pub struct DroneState {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    pub att: UnitQuaternion<f64>,
}

pub fn stage_label(name: StageName) -> &'static str {
    match name {
        StageName::Circle => "CIRCLE",
        StageName::LinearShm => "LINEAR_SHM",
        StageName::TensionEngage => "TENSION_ENGAGE",
        StageName::YawEngage => "YAW_ENGAGE",
        StageName::Linear => "LINEAR",
        StageName::Hold => "HOLD",
        StageName::Other => "OTHER",
    }
}

impl Flight {
    /// A musls log: mocap truth of drones and load, its stages as phases.
    pub fn from_musls(log: &MuslsLog) -> Self {
        let n = log.samples.first().map_or(0, |s| s.drone_truth.len());
        let mut flight = Flight {
            name: log
                .path
                .file_name()
                .map_or_else(|| log.path.display().to_string(), |f| f.to_string_lossy().into_owned()),
            t_s: Vec::with_capacity(log.samples.len()),
            phase: Vec::with_capacity(log.samples.len()),
            load_pos: Vec::with_capacity(log.samples.len()),
            load_att: Vec::with_capacity(log.samples.len()),
            load_valid: Vec::with_capacity(log.samples.len()),
            load_fit: Vec::new(),
            drone_pos: vec![Vec::with_capacity(log.samples.len()); n],
            // Motion capture measures positions only.
            drone_vel: vec![Vec::new(); n],
            drone_thrust_axis: vec![Vec::new(); n],
            drone_att: vec![Vec::with_capacity(log.samples.len()); n],
            drone_thrust: Vec::new(),
            // The musls mocap frame has its origin on the floor: the resting load reads z = 0.
            ground_z_m: 0.0,
            nominal: None,
            load_track: Track::default(),
            drone_tracks: Vec::new(),
        };
        for s in &log.samples {
            // The simulation logs several lines per 10 ms before its mission: keep strictly increasing time.
            if flight.t_s.last().is_some_and(|&t| s.t_s <= t) {
                continue;
            }
            flight.t_s.push(s.t_s);
            flight.phase.push(s.stage.map_or("NONE", |st| stage_label(st.name)));
            flight.load_pos.push(s.load_truth.pos_ned_m);
            flight.load_att.push(s.load_truth.att);
            flight.load_valid.push(!s.truth_repeated);
            for i in 0..n {
                flight.drone_pos[i].push(s.drone_truth[i].pos_ned_m);
                flight.drone_att[i].push(s.drone_truth[i].att);
            }
        }
        flight.with_tracks_from_samples()
    }

    /// A flight log in ULog (what `slung-hil fly` writes): the load from `vehicle_mocap_odometry`,
    /// each drone from its `vehicle_odometry` instance, or else its `vehicle_local_position` and
    /// `vehicle_attitude` ones (the drones share one local origin, as fly's do), phases from
    /// drone 1's `flight_phase`, on a 10 Hz time base like the musls logs. Nothing else is read: a
    /// log written `--with-truth` also holds the world's states, which the diagnosis must not see.
    pub fn from_ulog(log: &UlogFile, name: String) -> anyhow::Result<Self> {
        let mocap = log
            .dataset(MOCAP_TOPIC, 0)
            .filter(|d| !d.is_empty())
            .with_context(|| format!("{name}: no {MOCAP_TOPIC} (the load's motion capture)"))?;
        let load_pos = positions(mocap, ["position[0]", "position[1]", "position[2]"])
            .with_context(|| format!("{name}: {MOCAP_TOPIC}"))?;
        let load_att = attitudes(mocap).with_context(|| format!("{name}: {MOCAP_TOPIC}"))?;
        let mut drones = Vec::new();
        for i in 0u8.. {
            let context = || format!("{name}: drone {}", i + 1);
            // The EKF's whole state from one sample where it is logged (what slungd streams), else
            // position and attitude from their own topics (a PX4 log, an older slungd's).
            let (pos, att, vel) = match (
                log.dataset("vehicle_odometry", i).filter(|o| o.len() >= 2),
                log.dataset("vehicle_local_position", i),
                log.dataset("vehicle_attitude", i),
            ) {
                (Some(o), _, _) => (
                    positions(o, ["position[0]", "position[1]", "position[2]"]),
                    attitudes(o),
                    odometry_velocities(o),
                ),
                (None, Some(p), Some(a)) => (
                    positions(p, ["x", "y", "z"]),
                    attitudes(a),
                    positions(p, ["vx", "vy", "vz"]).ok(),
                ),
                _ => break,
            };
            drones.push((pos.with_context(context)?, att.with_context(context)?, vel));
        }
        if drones.is_empty() {
            anyhow::bail!(
                "{name}: neither vehicle_odometry nor vehicle_local_position with vehicle_attitude (the drones' motion)"
            );
        }
        let phases: Vec<(u64, &'static str)> = match log.dataset("flight_phase", 0) {
            Some(d) => {
                let codes = d.column("phase").map(|c| c.to_f64_vec()).unwrap_or_default();
                let times = d.timestamps_us().unwrap_or(&[]);
                times
                    .iter()
                    .zip(codes)
                    .map(|(&t, c)| (t, Phase::from_code(c as u8).map_or("NONE", Phase::name)))
                    .collect()
            }
            None => Vec::new(),
        };
        let firsts = drones.iter().flat_map(|(p, a, _)| [p.t_us[0], a.t_us[0]]);
        let lasts = drones
            .iter()
            .flat_map(|(p, a, _)| [p.t_us[p.t_us.len() - 1], a.t_us[a.t_us.len() - 1]]);
        let start_us = firsts.chain([load_pos.t_us[0]]).max().unwrap_or(0);
        let end_us = lasts.chain([load_pos.t_us[load_pos.t_us.len() - 1]]).min().unwrap_or(0);
        let nominal = nominal_rig(log).with_context(|| format!("{name}: info {DRONE_CONFIG_INFO_KEY}"))?;
        let mut flight = Flight {
            name,
            t_s: Vec::new(),
            phase: Vec::new(),
            load_pos: Vec::new(),
            load_att: Vec::new(),
            load_valid: Vec::new(),
            load_fit: Vec::new(),
            drone_pos: vec![Vec::new(); drones.len()],
            drone_vel: vec![Vec::new(); drones.len()],
            drone_thrust_axis: vec![Vec::new(); drones.len()],
            drone_att: vec![Vec::new(); drones.len()],
            drone_thrust: (0..drones.len())
                .map(|i| {
                    u8::try_from(i)
                        .ok()
                        .and_then(|i| ThrustTrack::from_ulog(log, i))
                        .unwrap_or_default()
                })
                .collect(),
            // The load rests on the ground when the log starts.
            ground_z_m: load_pos.values[0].z,
            nominal,
            load_track: Track {
                t_s: load_pos.t_s.clone(),
                pos: load_pos.values.clone(),
                // The attitude series may have its own samples; the track takes the positions'.
                att: load_pos.t_us.iter().map(|&t| load_att.at(t, slerp)).collect(),
                valid: vec![true; load_pos.values.len()],
                vel: Vec::new(),
            },
            drone_tracks: drones
                .iter()
                .map(|(p, a, v)| {
                    // Velocities and attitudes at the positions' times (mostly the same samples).
                    let vel = v
                        .as_ref()
                        .map_or_else(Vec::new, |v| p.t_us.iter().map(|&t| v.at(t, lerp)).collect());
                    let att = p.t_us.iter().map(|&t| a.at(t, slerp)).collect();
                    Track::drone(p.t_s.clone(), p.values.clone(), att, vel)
                })
                .collect(),
        };
        let mut t_us = start_us;
        while t_us <= end_us {
            flight.t_s.push(t_us as f64 * 1e-6);
            let k = phases.partition_point(|(t, _)| *t <= t_us);
            flight.phase.push(if k == 0 { "NONE" } else { phases[k - 1].1 });
            flight.load_pos.push(load_pos.at(t_us, lerp));
            flight.load_att.push(load_att.at(t_us, slerp));
            flight.load_valid.push(true);
            for (i, (_, a, _)) in drones.iter().enumerate() {
                flight.drone_att[i].push(a.at(t_us, slerp));
            }
            t_us += ULOG_SAMPLE_US;
        }
        flight.derive();
        Ok(flight)
    }

    pub fn drones(&self) -> usize {
        self.drone_pos.len()
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Index k with t[k] <= t < t[k+1], clamped to the ends.
    fn segment(&self, t: f64) -> usize {
        let k = self.t_s.partition_point(|&x| x <= t);
        k.saturating_sub(1).min(self.t_s.len().saturating_sub(2))
    }

    /// Drone i at time t: a cubic Hermite spline through the samples (tangents the measured
    /// velocities, else finite differences), so the cable ends move smoothly between 10 Hz samples.
    pub fn drone_at(&self, i: usize, t: f64) -> DroneState {
        self.drone_segment(i, self.segment(t)).at(t)
    }

    /// Drone i's spline between samples k and k + 1.
    fn drone_segment(&self, i: usize, k: usize) -> DroneSegment {
        let p = &self.drone_pos[i];
        let v = &self.drone_vel[i];
        let ts = &self.t_s;
        let tangent = |j: usize| {
            // A measured velocity is far less noisy than a difference of positions: the drones'
            // acceleration (their force balance) comes from it.
            if !v.is_empty() {
                return v[j];
            }
            let a = j.saturating_sub(1);
            let b = (j + 1).min(ts.len() - 1);
            if b > a {
                (p[b] - p[a]) / (ts[b] - ts[a])
            } else {
                Vector3::zeros()
            }
        };
        let h = ts[k + 1] - ts[k];
        let (m0, m1) = (tangent(k) * h, tangent(k + 1) * h);
        let (p0, p1) = (p[k], p[k + 1]);
        let q0 = self.drone_att[i][k].into_inner();
        let q1 = self.drone_att[i][k + 1].into_inner();
        DroneSegment {
            t0: ts[k],
            t1: ts[k + 1],
            h,
            c: [
                p0,
                m0,
                p1 * 3.0 - p0 * 3.0 - m0 * 2.0 - m1,
                p0 * 2.0 - p1 * 2.0 + m0 + m1,
            ],
            q0,
            // The shorter way round.
            q1: if q0.coords.dot(&q1.coords) < 0.0 { -q1 } else { q1 },
            axis0: self.drone_thrust_axis[i][k],
            axis1: self.drone_thrust_axis[i][k + 1],
        }
    }

    /// A cursor over the drones' splines for times that mostly move forward (a model run).
    pub fn drone_cursor(&self) -> DroneCursor<'_> {
        DroneCursor {
            flight: self,
            segments: vec![None; self.drones()],
        }
    }

    /// A flight whose samples are its tracks (a log with nothing finer than its time base), what
    /// the model takes derived from them.
    pub(crate) fn with_tracks_from_samples(mut self) -> Self {
        self.load_track = Track {
            t_s: self.t_s.clone(),
            pos: self.load_pos.clone(),
            att: self.load_att.clone(),
            valid: self.load_valid.clone(),
            vel: Vec::new(),
        };
        self.drone_tracks = self
            .drone_pos
            .iter()
            .zip(&self.drone_att)
            .map(|(pos, att)| Track::drone(self.t_s.clone(), pos.clone(), att.clone(), Vec::new()))
            .collect();
        self.derive();
        self
    }

    /// Derives what the model takes from the logged tracks: the drones' positions on the time
    /// base, smoothed, and the load's fitted state at each sample.
    pub(crate) fn derive(&mut self) {
        for (i, track) in self.drone_tracks.iter().enumerate() {
            let h = DRONE_SMOOTHING_HALF_WIDTH_S;
            self.drone_thrust_axis[i] = self.t_s.iter().map(|&t| track.smoothed_thrust_axis(t, h)).collect();
            if track.vel.is_empty() {
                self.drone_pos[i] = self.t_s.iter().map(|&t| track.smoothed(t, h)).collect();
                self.drone_vel[i] = Vec::new();
            } else {
                let noise = track.noise();
                (self.drone_pos[i], self.drone_vel[i]) = self
                    .t_s
                    .iter()
                    .map(|&t| track.smoothed_with_velocity(noise, t, h))
                    .unzip();
            }
        }
        self.load_fit = (0..self.len())
            .map(|k| self.load_track.fit(self.t_s[k], self.load_att[k]))
            .collect();
    }

    /// The load's measurement noise (one axis, metres), from its track.
    pub fn position_noise_m(&self) -> Option<f64> {
        self.load_track.position_noise_m()
    }

    /// The same flight with Gaussian noise of `load_sigma_m` added to the load's logged positions
    /// and of `drone_noise[i]` to drone i's positions and velocities, everything the model takes
    /// derived again: how the replay responds to measurement noise like the log's own.
    pub fn with_noise(&self, load_sigma_m: f64, drone_noise: &[TrackNoise], seed: u64) -> Flight {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut noisy = self.clone();
        let mut shake = |values: &mut [Vector3<f64>], sigma: f64| {
            for p in values {
                let n: [f64; 3] = core::array::from_fn(|_| StandardNormal.sample(&mut rng));
                *p += Vector3::from(n) * sigma;
            }
        };
        shake(&mut noisy.load_track.pos, load_sigma_m);
        for (track, noise) in noisy.drone_tracks.iter_mut().zip(drone_noise) {
            shake(&mut track.pos, noise.position_m);
            shake(&mut track.vel, noise.velocity_m_s);
        }
        noisy.derive();
        noisy
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnose::model::{Params, tests::hovering_flight};

    #[test]
    fn the_thrust_axis_is_smoothed_and_the_spline_takes_measured_velocities() {
        let p = Params::musls_rig();
        let mut f = hovering_flight(1, 0.0, 10.0, &p);
        // A steady 0.1 rad roll with 0.02 rad of jitter, alternating sample to sample.
        let steady = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0);
        for (k, q) in f.drone_att[0].iter_mut().enumerate() {
            let jitter = if k % 2 == 0 { 0.02 } else { -0.02 };
            *q = UnitQuaternion::from_euler_angles(0.1 + jitter, 0.0, 0.0);
        }
        let mut f = f.with_tracks_from_samples();
        let axis = f.drone_cursor().thrust_axis(0, 5.0);
        assert!(axis.angle(&(steady * Vector3::z())) < 2e-3, "{axis:?}");
        // Measured velocities, exact, become the spline's tangents at the samples; the positions'
        // noise (which their differences would pass on) does not.
        let v = Vector3::new(0.3, -0.2, 0.1);
        let track = &mut f.drone_tracks[0];
        for (k, p) in track.pos.iter_mut().enumerate() {
            let noise = ((k * 7919) % 13) as f64 / 13.0 - 0.5;
            *p += v * track.t_s[k] + Vector3::x() * (2e-3 * noise);
        }
        track.vel = vec![v; track.pos.len()];
        f.derive();
        assert!(
            (f.drone_at(0, 5.0).vel - v).norm() < 1e-6,
            "{:?}",
            f.drone_at(0, 5.0).vel
        );
        assert!((f.drone_at(0, 0.0).vel - v).norm() < 1e-6, "and at the flight's start");
    }

    #[test]
    fn the_cursor_gives_what_drone_at_gives_in_any_order_and_past_the_ends() {
        let mut f = hovering_flight(2, 1.0, 3.0, &Params::musls_rig());
        for (k, p) in f.drone_pos[1].iter_mut().enumerate() {
            *p += Vector3::new((k as f64 * 0.7).sin(), 0.1 * k as f64, (k as f64).cos()) * 0.2;
        }
        for (k, q) in f.drone_att[1].iter_mut().enumerate() {
            *q = UnitQuaternion::from_euler_angles(0.1 * k as f64, 0.0, 4.0 * k as f64);
        }
        let mut cursor = f.drone_cursor();
        for t in [-1.0, 0.0, 0.05, 0.1, 0.123, 1.55, 0.7, 2.99, 3.0, 7.0, 0.31] {
            for i in 0..2 {
                let (a, b) = (cursor.at(i, t), f.drone_at(i, t));
                assert!((a.pos - b.pos).norm() < 1e-12 && (a.vel - b.vel).norm() < 1e-12, "{t}");
                assert!(a.att.angle_to(&b.att) < 1e-12, "{t}");
            }
        }
        // Halfway between samples 4 rad of yaw apart the blend turns the shorter way, by -2.28 rad.
        let mid = f.drone_at(1, 0.05);
        let expected = UnitQuaternion::from_euler_angles(0.05, 0.0, (4.0 - 2.0 * std::f64::consts::PI) / 2.0);
        assert!(mid.att.angle_to(&expected) < 0.05, "{:?}", mid.att.euler_angles());
    }
}
