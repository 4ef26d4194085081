//! A flight prepared for the gap diagnosis: the drones' measured motion (the model's input) and the
//! load's measured pose (what the model must predict), on one time base, in NED.

use nalgebra::{UnitQuaternion, Vector3};

use crate::logs::musls::{MuslsLog, StageName};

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
    /// `[drone][sample]`.
    pub drone_pos: Vec<Vec<Vector3<f64>>>,
    pub drone_att: Vec<Vec<UnitQuaternion<f64>>>,
    /// Down coordinate of the load's centre when it rests on the ground.
    pub ground_z_m: f64,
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
            drone_pos: vec![Vec::with_capacity(log.samples.len()); n],
            drone_att: vec![Vec::with_capacity(log.samples.len()); n],
            // The musls mocap frame has its origin on the floor: the resting load reads z = 0.
            ground_z_m: 0.0,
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
        flight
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

    /// Drone i at time t: a cubic Hermite spline through the samples (finite-difference tangents),
    /// so the cable ends move smoothly between 10 Hz mocap samples.
    pub fn drone_at(&self, i: usize, t: f64) -> DroneState {
        let p = &self.drone_pos[i];
        let ts = &self.t_s;
        let k = self.segment(t);
        let tangent = |j: usize| {
            let a = j.saturating_sub(1);
            let b = (j + 1).min(ts.len() - 1);
            if b > a {
                (p[b] - p[a]) / (ts[b] - ts[a])
            } else {
                Vector3::zeros()
            }
        };
        let h = ts[k + 1] - ts[k];
        let s = ((t - ts[k]) / h).clamp(0.0, 1.0);
        let (m0, m1) = (tangent(k) * h, tangent(k + 1) * h);
        let (s2, s3) = (s * s, s * s * s);
        let pos = p[k] * (2.0 * s3 - 3.0 * s2 + 1.0)
            + m0 * (s3 - 2.0 * s2 + s)
            + p[k + 1] * (-2.0 * s3 + 3.0 * s2)
            + m1 * (s3 - s2);
        let vel = (p[k] * (6.0 * s2 - 6.0 * s)
            + m0 * (3.0 * s2 - 4.0 * s + 1.0)
            + p[k + 1] * (-6.0 * s2 + 6.0 * s)
            + m1 * (3.0 * s2 - 2.0 * s))
            / h;
        let att = self.drone_att[i][k].slerp(&self.drone_att[i][k + 1], s);
        DroneState { pos, vel, att }
    }

    /// The load's velocity and body angular velocity at sample k, by central differences over the
    /// nearest valid neighbours (the model's initial state at a restart).
    pub fn load_rates_at(&self, k: usize) -> (Vector3<f64>, Vector3<f64>) {
        let prev = (0..k).rev().find(|&j| self.load_valid[j]);
        let next = (k + 1..self.len()).find(|&j| self.load_valid[j]);
        let (a, b) = match (prev, next) {
            (Some(a), Some(b)) => (a, b),
            (None, Some(b)) => (k, b),
            (Some(a), None) => (a, k),
            (None, None) => return (Vector3::zeros(), Vector3::zeros()),
        };
        let dt = self.t_s[b] - self.t_s[a];
        if dt <= 0.0 {
            return (Vector3::zeros(), Vector3::zeros());
        }
        let vel = (self.load_pos[b] - self.load_pos[a]) / dt;
        // q_b = q_a exp(w dt) with w in the body frame.
        let dq = self.load_att[a].inverse() * self.load_att[b];
        let omega = dq.scaled_axis() / dt;
        (vel, omega)
    }

    /// Mocap position noise (one axis, metres) from the fourth differences of the load's track:
    /// for white noise they have variance 70 sigma^2, and smooth motion contributes little at 10 Hz.
    pub fn position_noise_m(&self) -> Option<f64> {
        let mut sum = 0.0;
        let mut n = 0usize;
        for k in 2..self.len().saturating_sub(2) {
            if !(k - 2..=k + 2).all(|j| self.load_valid[j]) {
                continue;
            }
            let p = &self.load_pos;
            let d4 = p[k - 2] - p[k - 1] * 4.0 + p[k] * 6.0 - p[k + 1] * 4.0 + p[k + 2];
            sum += d4.norm_squared() / 3.0;
            n += 1;
        }
        (n > 0).then(|| (sum / n as f64 / 70.0).sqrt())
    }
}
