//! Everything the demo sees during a flight, and the figures scored from it.
//!
//! Times are seconds since the demo started (`t_s`, wall clock), taken when a message arrives;
//! the simulated world follows the wall clock.

use slung_host_sim::px4::Truth;
use slung_proto::msg::LoadPoseEstimate;

use slung_firmware::Phase;

/// The phases of a whole mission, in the order they are flown.
pub const MISSION_ORDER: [Phase; 8] = [
    Phase::Setup,
    Phase::Arming,
    Phase::TakeoffPreTension,
    Phase::Tensioning,
    Phase::Hover,
    Phase::Mission,
    Phase::Lowering,
    Phase::Landing,
];

/// The phases the formation error is scored over: the load hangs and the formation is settled
/// (Tensioning, while the cables take the load, is not scored).
pub fn scored(phase: Phase) -> bool {
    matches!(phase, Phase::Hover | Phase::Mission | Phase::Lowering)
}

/// One phase change of one drone.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PhaseEntry {
    pub t_s: f64,
    pub phase: Phase,
}

/// A drone's published setpoint (world NED; the demo's local origin is the world origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointSample {
    pub t_s: f64,
    pub position_ned_m: [f64; 3],
}

/// One load estimate with the truth at its sample time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateSample {
    pub t_s: f64,
    pub drone: u8,
    pub source: u8,
    pub phase: Option<Phase>,
    pub estimate_ned_m: [f64; 3],
    pub truth_ned_m: [f64; 3],
    pub position_error_m: f64,
    pub attitude_error_deg: f64,
}

/// Formation error of one drone at one truth snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationSample {
    pub t_s: f64,
    pub drone: u8,
    pub phase: Phase,
    pub error_m: f64,
}

/// The load's height at one truth snapshot (NED down flipped: the ground is at 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadHeight {
    pub t_s: f64,
    pub height_m: f64,
    /// Above the first recorded height.
    pub lift_m: f64,
}

/// A setpoint older than this is not compared with the drone (the stream stopped).
const SETPOINT_FRESH_S: f64 = 0.2;

#[derive(Debug, Default)]
pub struct Recorder {
    drones: usize,
    /// (t_s, truth)
    pub truth: Vec<(f64, Truth)>,
    pub phases: Vec<Vec<PhaseEntry>>,
    pub setpoints: Vec<Vec<SetpointSample>>,
    pub estimates: Vec<EstimateSample>,
    pub formation: Vec<FormationSample>,
    /// Last PeerStatus arrival per drone.
    pub last_status_s: Vec<Option<f64>>,
    /// Where each drone's autopilot has its local origin in the shared frame: setpoints are
    /// published in the autopilot's frame.
    pub local_origins_ned_m: Vec<[f64; 3]>,
}

fn v3(a: [f32; 3]) -> [f64; 3] {
    a.map(f64::from)
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Angle between two attitudes (w, x, y, z), degrees.
pub fn attitude_error_deg(a: [f64; 4], b: [f64; 4]) -> f64 {
    let na = a.iter().map(|v| v * v).sum::<f64>().sqrt();
    let nb = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    if na < 1e-9 || nb < 1e-9 {
        return f64::NAN;
    }
    let dot = (a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>() / (na * nb)).abs();
    2.0 * dot.min(1.0).acos().to_degrees()
}

pub fn rms(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        sum += v * v;
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

impl Recorder {
    pub fn new(drones: u8) -> Self {
        let n = usize::from(drones);
        Self {
            drones: n,
            phases: vec![Vec::new(); n],
            setpoints: vec![Vec::new(); n],
            last_status_s: vec![None; n],
            local_origins_ned_m: vec![[0.0; 3]; n],
            ..Self::default()
        }
    }

    fn index(&self, drone: u8) -> Option<usize> {
        usize::from(drone).checked_sub(1).filter(|i| *i < self.drones)
    }

    /// The drone's phase now (the last reported).
    pub fn phase(&self, drone: u8) -> Option<Phase> {
        self.index(drone).and_then(|i| self.phases[i].last()).map(|e| e.phase)
    }

    /// A phase report (from FlightPhase or PeerStatus); only changes are kept.
    pub fn phase_report(&mut self, t_s: f64, drone: u8, code: u8) {
        let (Some(i), Some(phase)) = (self.index(drone), Phase::from_code(code)) else {
            return;
        };
        if self.phases[i].last().map(|e| e.phase) != Some(phase) {
            self.phases[i].push(PhaseEntry { t_s, phase });
        }
    }

    pub fn status(&mut self, t_s: f64, drone: u8, phase_code: u8) {
        if let Some(i) = self.index(drone) {
            self.last_status_s[i] = Some(t_s);
        }
        self.phase_report(t_s, drone, phase_code);
    }

    /// Whether the drone's PeerStatus arrived within `within_s`.
    pub fn alive(&self, t_s: f64, drone: u8, within_s: f64) -> bool {
        self.index(drone)
            .and_then(|i| self.last_status_s[i])
            .is_some_and(|last| t_s - last <= within_s)
    }

    pub fn setpoint(&mut self, t_s: f64, drone: u8, position: [f32; 3]) {
        if let Some(i) = self.index(drone)
            && position.iter().all(|v| v.is_finite())
        {
            let o = self.local_origins_ned_m[i];
            let p = v3(position);
            self.setpoints[i].push(SetpointSample {
                t_s,
                position_ned_m: [p[0] + o[0], p[1] + o[1], p[2] + o[2]],
            });
        }
    }

    pub fn truth(&mut self, t_s: f64, truth: Truth) {
        for d in &truth.drones {
            let Some(i) = self.index(d.vehicle) else { continue };
            let (Some(phase), Some(sp)) = (self.phase(d.vehicle), self.setpoints[i].last()) else {
                continue;
            };
            if scored(phase) && t_s - sp.t_s <= SETPOINT_FRESH_S {
                self.formation.push(FormationSample {
                    t_s,
                    drone: d.vehicle,
                    phase,
                    error_m: dist(&d.body.position_ned_m, &sp.position_ned_m),
                });
            }
        }
        self.truth.push((t_s, truth));
    }

    /// The load's true position and attitude at `t_s` (linear between snapshots).
    fn load_truth_at(&self, t_s: f64) -> Option<([f64; 3], [f64; 4])> {
        let k = self.truth.partition_point(|(t, _)| *t < t_s);
        let after = self.truth.get(k).or(self.truth.last())?;
        let before = if k > 0 { &self.truth[k - 1] } else { after };
        let (t0, t1) = (before.0, after.0);
        let a = if t1 > t0 {
            ((t_s - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (p0, p1) = (before.1.load.position_ned_m, after.1.load.position_ned_m);
        let p = [0, 1, 2].map(|j| p0[j] + a * (p1[j] - p0[j]));
        let q = if a < 0.5 {
            before.1.load.q_wxyz
        } else {
            after.1.load.q_wxyz
        };
        Some((p, q))
    }

    /// A load estimate arriving at `t_s`. Daemons' clocks are their own, so the sample time is
    /// placed by its age (`timestamp - timestamp_sample`) before the arrival.
    pub fn estimate(&mut self, t_s: f64, e: &LoadPoseEstimate) {
        if e.source == LoadPoseEstimate::SOURCE_NONE || !e.position.iter().all(|v| v.is_finite()) {
            return;
        }
        let age_s = e.timestamp.saturating_sub(e.timestamp_sample) as f64 * 1e-6;
        let Some((p, q)) = self.load_truth_at(t_s - age_s.min(1.0)) else {
            return;
        };
        let est = v3(e.position);
        self.estimates.push(EstimateSample {
            t_s,
            drone: e.drone_id,
            source: e.source,
            phase: self.phase(e.drone_id),
            estimate_ned_m: est,
            truth_ned_m: p,
            position_error_m: dist(&est, &p),
            attitude_error_deg: attitude_error_deg(e.q.map(f64::from), q),
        });
    }

    /// RMS formation error over the lifted phases (optionally one drone or one phase only).
    pub fn formation_rms_m(&self, drone: Option<u8>, phase: Option<Phase>) -> Option<f64> {
        rms(self
            .formation
            .iter()
            .filter(|s| drone.is_none_or(|d| d == s.drone) && phase.is_none_or(|p| p == s.phase))
            .map(|s| s.error_m))
    }

    /// RMS estimate errors (m, deg) over the lifted phases (optionally one drone's estimates
    /// only), and how many estimates were scored.
    pub fn estimate_rms(&self, drone: Option<u8>) -> (Option<f64>, Option<f64>, usize) {
        let lifted: Vec<&EstimateSample> = self
            .estimates
            .iter()
            .filter(|s| drone.is_none_or(|d| d == s.drone) && s.phase.is_some_and(scored))
            .collect();
        (
            rms(lifted.iter().map(|s| s.position_error_m)),
            rms(lifted.iter().map(|s| s.attitude_error_deg)),
            lifted.len(),
        )
    }

    /// Each phase in the order some drone first reached it.
    pub fn phases_in_order(&self) -> Vec<(Phase, f64)> {
        let mut all: Vec<(Phase, f64)> = Vec::new();
        for entries in &self.phases {
            for e in entries {
                match all.iter_mut().find(|(p, _)| *p == e.phase) {
                    Some(slot) => slot.1 = slot.1.min(e.t_s),
                    None => all.push((e.phase, e.t_s)),
                }
            }
        }
        all.sort_by(|a, b| a.1.total_cmp(&b.1));
        all
    }

    /// When some drone first reached `phase`.
    pub fn first_reached(&self, phase: Phase) -> Option<f64> {
        self.phases
            .iter()
            .flatten()
            .filter(|e| e.phase == phase)
            .map(|e| e.t_s)
            .min_by(f64::total_cmp)
    }

    /// Whether drone `drone` went through `expected` in that order (other phases may come between).
    pub fn reached_in_order(&self, drone: u8, expected: &[Phase]) -> bool {
        let Some(i) = self.index(drone) else { return false };
        let mut want = expected.iter().peekable();
        for e in &self.phases[i] {
            if want.peek() == Some(&&e.phase) {
                want.next();
            }
        }
        want.peek().is_none()
    }

    /// The load's height above the ground and its lift above its first recorded position, at
    /// every truth snapshot in order.
    pub fn load_heights(&self) -> impl DoubleEndedIterator<Item = LoadHeight> + '_ {
        let z0 = self.truth.first().map_or(0.0, |(_, t)| t.load.position_ned_m[2]);
        self.truth.iter().map(move |(t_s, t)| {
            let z = t.load.position_ned_m[2];
            LoadHeight {
                t_s: *t_s,
                height_m: -z,
                lift_m: z0 - z,
            }
        })
    }

    /// The load's largest lift above its first position, m.
    pub fn max_load_lift_m(&self) -> f64 {
        self.load_heights().map(|h| h.lift_m).fold(0.0, f64::max)
    }

    /// Laps the load flew around the circle's centre (radius `radius_m` towards -x of the load's
    /// position when the Mission began), counted while it was at least half the radius away.
    pub fn circle_laps(&self, radius_m: f64) -> f64 {
        let Some(t_mission) = self.first_reached(Phase::Mission) else {
            return 0.0;
        };
        let k = self.truth.partition_point(|(t, _)| *t < t_mission);
        let Some((_, start)) = self.truth.get(k) else {
            return 0.0;
        };
        let c = [start.load.position_ned_m[0] - radius_m, start.load.position_ned_m[1]];
        let mut swept = 0.0;
        let mut prev: Option<f64> = None;
        for (_, t) in &self.truth[k..] {
            let (dx, dy) = (t.load.position_ned_m[0] - c[0], t.load.position_ned_m[1] - c[1]);
            if dx.hypot(dy) < 0.5 * radius_m {
                prev = None;
                continue;
            }
            let a = dy.atan2(dx);
            if let Some(p) = prev {
                let mut d = a - p;
                while d > std::f64::consts::PI {
                    d -= std::f64::consts::TAU;
                }
                while d < -std::f64::consts::PI {
                    d += std::f64::consts::TAU;
                }
                swept += d;
            }
            prev = Some(a);
        }
        swept.abs() / std::f64::consts::TAU
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_host_sim::px4::{BodyTruth, DroneTruth};

    fn body(p: [f64; 3]) -> BodyTruth {
        BodyTruth {
            position_ned_m: p,
            velocity_ned_m_s: [0.0; 3],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }

    fn truth(time_us: u64, load: [f64; 3], drone: [f64; 3]) -> Truth {
        Truth {
            time_us,
            load: body(load),
            drones: vec![DroneTruth {
                vehicle: 1,
                body: body(drone),
                armed: true,
                landed: false,
                nav_state: 14,
                cable_tension_n: 5.0,
                link_cut: false,
            }],
        }
    }

    #[test]
    fn formation_error_counts_only_lifted_phases_with_a_fresh_setpoint() {
        let mut r = Recorder::new(1);
        r.phase_report(0.0, 1, 3); // Tensioning: not scored
        r.setpoint(0.0, 1, [0.0, 0.0, -2.0]);
        r.truth(0.01, truth(10_000, [0.0; 3], [0.3, 0.0, -2.0]));
        r.phase_report(0.02, 1, 4); // Hover
        r.setpoint(0.02, 1, [0.0, 0.0, -2.0]);
        r.truth(0.03, truth(30_000, [0.0; 3], [0.0, 0.4, -2.0]));
        // Stale setpoint: not scored.
        r.truth(1.0, truth(1_000_000, [0.0; 3], [9.0, 0.0, -2.0]));
        assert_eq!(r.formation.len(), 1);
        assert!((r.formation_rms_m(None, None).unwrap() - 0.4).abs() < 1e-12);
    }

    #[test]
    fn estimate_is_compared_with_truth_at_its_sample_time_by_age() {
        let mut r = Recorder::new(1);
        r.phase_report(0.0, 1, 5);
        r.truth(0.0, truth(1_000_000, [0.0, 0.0, -1.0], [0.0; 3]));
        r.truth(0.1, truth(1_100_000, [1.0, 0.0, -1.0], [0.0; 3]));
        // Sampled 0.15 s before it arrived at 0.2 s, on a clock of its own.
        let e = LoadPoseEstimate {
            timestamp: 7_150_000,
            timestamp_sample: 7_000_000,
            drone_id: 1,
            source: LoadPoseEstimate::SOURCE_FILTER,
            position: [0.5, 0.0, -1.0],
            q: [1.0, 0.0, 0.0, 0.0],
            ..LoadPoseEstimate::default()
        };
        r.estimate(0.2, &e);
        let (m, deg, n) = r.estimate_rms(None);
        assert_eq!(n, 1);
        assert!(m.unwrap() < 1e-9 && deg.unwrap() < 1e-6);
    }

    #[test]
    fn rms_figures_are_taken_per_drone_or_over_all() {
        let mut r = Recorder::new(2);
        for (drone, error_m) in [(1, 0.3), (2, 0.4)] {
            r.formation.push(FormationSample {
                t_s: 1.0,
                drone,
                phase: Phase::Hover,
                error_m,
            });
        }
        assert!((r.formation_rms_m(Some(1), None).unwrap() - 0.3).abs() < 1e-12);
        assert!((r.formation_rms_m(Some(2), Some(Phase::Hover)).unwrap() - 0.4).abs() < 1e-12);
        assert_eq!(r.formation_rms_m(Some(2), Some(Phase::Mission)), None);
        assert!((r.formation_rms_m(None, None).unwrap() - 0.125f64.sqrt()).abs() < 1e-12);
        for (drone, phase, err) in [
            (1, Phase::Hover, 0.1),
            (2, Phase::Tensioning, 5.0),
            (2, Phase::Mission, 0.2),
        ] {
            r.estimates.push(EstimateSample {
                t_s: 1.0,
                drone,
                source: LoadPoseEstimate::SOURCE_FILTER,
                phase: Some(phase),
                estimate_ned_m: [0.0; 3],
                truth_ned_m: [0.0; 3],
                position_error_m: err,
                attitude_error_deg: 1.0,
            });
        }
        // Tensioning is not scored.
        let (m, deg, n) = r.estimate_rms(Some(2));
        assert_eq!(n, 1);
        assert!((m.unwrap() - 0.2).abs() < 1e-12 && (deg.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(r.estimate_rms(None).2, 2);
        assert_eq!(r.estimate_rms(Some(3)), (None, None, 0));
    }

    #[test]
    fn load_height_is_up_from_the_ground_and_lift_up_from_the_start() {
        let mut r = Recorder::new(1);
        assert_eq!(r.max_load_lift_m(), 0.0);
        for (k, z) in [-0.1, -1.3, -0.12].into_iter().enumerate() {
            r.truth(k as f64, truth(k as u64 * 1_000_000, [0.0, 0.0, z], [0.0; 3]));
        }
        let h: Vec<LoadHeight> = r.load_heights().collect();
        assert_eq!(h.len(), 3);
        assert!((h[1].t_s - 1.0).abs() < 1e-12);
        assert!((h[1].height_m - 1.3).abs() < 1e-12 && (h[1].lift_m - 1.2).abs() < 1e-12);
        assert!(h[0].lift_m.abs() < 1e-12);
        let last = r.load_heights().next_back().unwrap();
        assert!((last.height_m - 0.12).abs() < 1e-12 && (last.lift_m - 0.02).abs() < 1e-12);
        assert!((r.max_load_lift_m() - 1.2).abs() < 1e-12);
    }

    #[test]
    fn attitude_error_is_the_rotation_angle() {
        let h = std::f64::consts::FRAC_PI_4; // 90 deg about z
        let e = attitude_error_deg([1.0, 0.0, 0.0, 0.0], [h.cos(), 0.0, 0.0, h.sin()]);
        assert!((e - 90.0).abs() < 1e-9);
        // q and -q are the same attitude.
        assert!(attitude_error_deg([1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]) < 1e-6);
    }

    #[test]
    fn phases_in_order_and_subsequence_check() {
        let mut r = Recorder::new(2);
        for (t, code) in [(0.0, 0), (1.0, 1), (2.0, 2), (3.0, 8), (4.0, 2)] {
            r.phase_report(t, 1, code);
        }
        r.phase_report(0.5, 2, 0);
        let order: Vec<Phase> = r.phases_in_order().into_iter().map(|(p, _)| p).collect();
        assert_eq!(
            order,
            [Phase::Setup, Phase::Arming, Phase::TakeoffPreTension, Phase::Hold]
        );
        assert!(r.reached_in_order(1, &[Phase::Setup, Phase::Hold, Phase::TakeoffPreTension]));
        assert!(!r.reached_in_order(1, &[Phase::Hold, Phase::Arming]));
        assert!(!r.reached_in_order(2, &[Phase::Setup, Phase::Arming]));
    }

    #[test]
    fn a_flown_circle_counts_one_lap_and_a_hover_none() {
        let mut r = Recorder::new(1);
        r.phase_report(0.0, 1, 5);
        for k in 0..=100 {
            let th = std::f64::consts::TAU * k as f64 / 100.0;
            let p = [2.0 * (th.cos() - 1.0), 2.0 * th.sin(), -1.0];
            r.truth(k as f64 * 0.1, truth(k * 100_000, p, [0.0; 3]));
        }
        assert!((r.circle_laps(2.0) - 1.0).abs() < 1e-9);
        let mut still = Recorder::new(1);
        still.phase_report(0.0, 1, 5);
        for k in 0..50 {
            still.truth(k as f64 * 0.1, truth(k * 100_000, [0.0, 0.0, -1.0], [0.0; 3]));
        }
        assert!(still.circle_laps(2.0) < 1e-9);
    }
}
