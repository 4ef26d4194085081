//! Load trajectories for the Mission phase: hover, circle, figure eight, line with simple
//! harmonic motion, and waypoints, with velocity and acceleration feed-forward and limits.
//!
//! Each path is a closed form p(s) in a path time s, and s advances by `rate * dt` with `rate`
//! ramped between 0 and 1 within the acceleration limit. The circle's angle is therefore
//! omega * s, advanced by omega * dt per tick; the thesis code advanced it by omega * dt^2 and
//! flew five times too slowly at its 0.2 s step.

use nalgebra::Vector3;

use crate::config::{MAX_WAYPOINTS, TrajectoryConfig, TrajectoryKind};
use crate::formation::LoadReference;

/// A path sample in path time: position (relative to the start), its first and second
/// derivatives, and yaw (relative to the start yaw) with its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Shape {
    p: Vector3<f32>,
    dp: Vector3<f32>,
    ddp: Vector3<f32>,
    yaw: f32,
    dyaw: f32,
    ddyaw: f32,
}

impl Shape {
    fn still(p: Vector3<f32>) -> Self {
        Self {
            p,
            dp: Vector3::zeros(),
            ddp: Vector3::zeros(),
            yaw: 0.0,
            dyaw: 0.0,
            ddyaw: 0.0,
        }
    }
}

/// One straight waypoint leg with a trapezoidal speed profile.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    from: Vector3<f32>,
    unit: Vector3<f32>,
    length_m: f32,
    peak_m_s: f32,
    accel_s: f32,
    duration_s: f32,
}

impl Leg {
    fn new(from: Vector3<f32>, to: Vector3<f32>, speed_m_s: f32, accel_m_s2: f32) -> Self {
        let d = to - from;
        let length_m = d.norm();
        if length_m < 1e-6 {
            return Self {
                from,
                unit: Vector3::zeros(),
                length_m: 0.0,
                peak_m_s: 0.0,
                accel_s: 0.0,
                duration_s: 0.0,
            };
        }
        // Triangular profile when the leg is too short to reach cruise speed.
        let peak_m_s = speed_m_s.min(libm::sqrtf(length_m * accel_m_s2));
        let accel_s = peak_m_s / accel_m_s2;
        let cruise_s = (length_m - peak_m_s * accel_s) / peak_m_s;
        Self {
            from,
            unit: d / length_m,
            length_m,
            peak_m_s,
            accel_s,
            duration_s: 2.0 * accel_s + cruise_s.max(0.0),
        }
    }

    fn sample(&self, t: f32) -> Shape {
        let a = if self.accel_s > 0.0 {
            self.peak_m_s / self.accel_s
        } else {
            0.0
        };
        let t = t.clamp(0.0, self.duration_s);
        let (s, v, acc) = if t < self.accel_s {
            (0.5 * a * t * t, a * t, a)
        } else if t <= self.duration_s - self.accel_s {
            (self.peak_m_s * (t - 0.5 * self.accel_s), self.peak_m_s, 0.0)
        } else {
            let r = self.duration_s - t;
            (self.length_m - 0.5 * a * r * r, a * r, -a)
        };
        Shape {
            p: self.from + self.unit * s,
            dp: self.unit * v,
            ddp: self.unit * acc,
            yaw: 0.0,
            dyaw: 0.0,
            ddyaw: 0.0,
        }
    }
}

/// The Mission trajectory and how far along it the load reference is.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    kind: TrajectoryKind,
    radius_m: f32,
    /// Speed after the limits.
    speed_m_s: f32,
    duration_s: f32,
    direction: Vector3<f32>,
    legs: heapless::Vec<Leg, MAX_WAYPOINTS>,
    /// d(rate)/dt when ramping: keeps the tangential acceleration within the limit.
    ramp_per_s: f32,
    origin_ned: Vector3<f32>,
    yaw0_rad: f32,
    path_s: f32,
    rate: f32,
    rate_dot: f32,
}

impl Trajectory {
    /// The trajectory of a validated config, not yet started.
    pub fn new(config: &TrajectoryConfig) -> Self {
        let a_max = config.max_accel_m_s2;
        let mut speed = config.speed_m_s.min(config.max_speed_m_s);
        let r = config.radius_m;
        // Centripetal (circle) or peak (figure eight, line) acceleration is v^2 / r.
        if matches!(
            config.kind,
            TrajectoryKind::Circle | TrajectoryKind::FigureEight | TrajectoryKind::Line
        ) {
            speed = speed.min(libm::sqrtf(a_max * r));
        }
        let d = Vector3::from(config.line_direction_ned);
        let direction = if d.norm() > 0.0 { d / d.norm() } else { Vector3::x() };
        let mut legs = heapless::Vec::new();
        if config.kind == TrajectoryKind::Waypoints {
            let mut from = Vector3::zeros();
            for w in &config.waypoints_ned_m {
                let to = Vector3::from(*w);
                // The config holds at most MAX_WAYPOINTS waypoints, one leg each.
                let _ = legs.push(Leg::new(from, to, speed, a_max));
                from = to;
            }
        }
        Self {
            kind: config.kind,
            radius_m: r,
            speed_m_s: speed,
            duration_s: match config.kind {
                TrajectoryKind::Waypoints => legs.iter().map(|l| l.duration_s).sum(),
                _ => config.duration_s,
            },
            direction,
            legs,
            ramp_per_s: a_max / speed.max(1e-3),
            origin_ned: Vector3::zeros(),
            yaw0_rad: 0.0,
            path_s: 0.0,
            rate: 0.0,
            rate_dot: 0.0,
        }
    }

    /// Starts (again) from the load at `origin_ned` with `yaw0_rad`, at rest.
    pub fn start(&mut self, origin_ned: Vector3<f32>, yaw0_rad: f32) {
        self.origin_ned = origin_ned;
        self.yaw0_rad = yaw0_rad;
        self.path_s = 0.0;
        self.rate = 0.0;
        self.rate_dot = 0.0;
    }

    /// Speed along the path once ramped up, after the limits.
    pub fn speed_m_s(&self) -> f32 {
        self.speed_m_s
    }

    /// Path time, seconds of motion at full rate.
    pub fn path_time_s(&self) -> f32 {
        self.path_s
    }

    fn ramps(&self) -> bool {
        self.kind != TrajectoryKind::Waypoints
    }

    /// Moves the reference on by `dt_s`. `stop` halts it at once (distance bounds, Hold);
    /// it ramps up again when released.
    pub fn advance(&mut self, dt_s: f32, stop: bool) {
        let dt_s = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        if stop {
            self.rate = 0.0;
            self.rate_dot = 0.0;
            return;
        }
        if !self.ramps() {
            // Waypoint legs start and end at rest by themselves.
            self.rate = if self.path_s >= self.duration_s { 0.0 } else { 1.0 };
            self.rate_dot = 0.0;
            self.path_s = (self.path_s + dt_s).min(self.duration_s);
            return;
        }
        let (target, slope) = if self.path_s >= self.duration_s {
            (0.0, -self.ramp_per_s)
        } else {
            (1.0, self.ramp_per_s)
        };
        let old = self.rate;
        // The ramp may reach its end inside this tick: integrate both pieces exactly.
        let ramp_s = ((target - old) / slope).clamp(0.0, dt_s);
        self.rate = if ramp_s < dt_s { target } else { old + slope * dt_s };
        self.rate_dot = if ramp_s < dt_s || self.rate == target {
            0.0
        } else {
            slope
        };
        self.path_s += 0.5 * (old + self.rate) * ramp_s + target * (dt_s - ramp_s);
    }

    /// Done once the path time is used up and the reference has come to rest.
    pub fn is_done(&self) -> bool {
        self.path_s >= self.duration_s && (self.rate == 0.0 || !self.ramps())
    }

    fn shape(&self, s: f32) -> Shape {
        let r = self.radius_m;
        match self.kind {
            TrajectoryKind::Hover => Shape::still(Vector3::zeros()),
            TrajectoryKind::Circle => {
                let w = self.speed_m_s / r;
                let (sn, cs) = libm::sincosf(w * s);
                Shape {
                    p: Vector3::new(r * (cs - 1.0), r * sn, 0.0),
                    dp: Vector3::new(-r * w * sn, r * w * cs, 0.0),
                    ddp: Vector3::new(-r * w * w * cs, -r * w * w * sn, 0.0),
                    yaw: w * s,
                    dyaw: w,
                    ddyaw: 0.0,
                }
            }
            TrajectoryKind::FigureEight => {
                // Lemniscate of Gerono; fastest (sqrt 2 r w) through the start point.
                let w = self.speed_m_s / (core::f32::consts::SQRT_2 * r);
                let (s1, c1) = libm::sincosf(w * s);
                let (s2, c2) = libm::sincosf(2.0 * w * s);
                Shape {
                    p: Vector3::new(r * s1, 0.5 * r * s2, 0.0),
                    dp: Vector3::new(r * w * c1, r * w * c2, 0.0),
                    ddp: Vector3::new(-r * w * w * s1, -2.0 * r * w * w * s2, 0.0),
                    yaw: 0.0,
                    dyaw: 0.0,
                    ddyaw: 0.0,
                }
            }
            TrajectoryKind::Line => {
                let w = self.speed_m_s / r;
                let (sn, cs) = libm::sincosf(w * s);
                let u = self.direction;
                Shape {
                    p: u * (r * (1.0 - cs)),
                    dp: u * (r * w * sn),
                    ddp: u * (r * w * w * cs),
                    yaw: 0.0,
                    dyaw: 0.0,
                    ddyaw: 0.0,
                }
            }
            TrajectoryKind::Waypoints => {
                let mut t = s;
                for leg in &self.legs {
                    if t <= leg.duration_s {
                        return leg.sample(t);
                    }
                    t -= leg.duration_s;
                }
                Shape::still(
                    self.legs
                        .last()
                        .map(|l| l.from + l.unit * l.length_m)
                        .unwrap_or_else(Vector3::zeros),
                )
            }
        }
    }

    /// The load reference now, with feed-forward.
    pub fn reference(&self) -> LoadReference {
        let sh = self.shape(self.path_s);
        let (r, rd) = (self.rate, self.rate_dot);
        LoadReference {
            position_ned: self.origin_ned + sh.p,
            yaw_rad: crate::formation::wrap_pi(self.yaw0_rad + sh.yaw),
            velocity_ned: sh.dp * r,
            acceleration_ned: sh.ddp * (r * r) + sh.dp * rd,
            yawspeed_rad_s: sh.dyaw * r,
            yaw_accel_rad_s2: sh.ddyaw * r * r + sh.dyaw * rd,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(kind: TrajectoryKind) -> TrajectoryConfig {
        TrajectoryConfig {
            kind,
            ..TrajectoryConfig::default()
        }
    }

    /// Runs `seconds` at `dt_s`, returning the path length flown and the final reference.
    fn fly(t: &mut Trajectory, seconds: f32, dt_s: f32) -> (f32, LoadReference) {
        let mut last = t.reference().position_ned;
        let mut length = 0.0;
        for _ in 0..(seconds / dt_s).round() as usize {
            t.advance(dt_s, false);
            let p = t.reference().position_ned;
            length += (p - last).norm();
            last = p;
        }
        (length, t.reference())
    }

    #[test]
    fn circle_is_flown_at_the_commanded_speed() {
        // Thesis estimator test: 2 m radius at 1.5 m/s.
        let mut c = config(TrajectoryKind::Circle);
        c.speed_m_s = 1.5;
        let mut t = Trajectory::new(&c);
        t.start(Vector3::zeros(), 0.0);
        // Ramp: 1.5 / 2.0 = 0.75 s, over which half its time counts.
        let (_, r) = fly(&mut t, 1.0, 0.02);
        assert!((r.velocity_ned.norm() - 1.5).abs() < 1e-3);
        let (length, r) = fly(&mut t, 4.0, 0.02);
        assert!((length - 6.0).abs() < 0.01, "flew {length} m in 4 s, expected 6 m");
        assert!((r.velocity_ned.norm() - 1.5).abs() < 1e-3);
        // Centripetal acceleration v^2 / R = 1.125 m/s^2 once at speed.
        assert!((r.acceleration_ned.norm() - 1.125).abs() < 1e-3);
        // The load yaws with the angle: omega = 0.75 rad/s.
        assert!((r.yawspeed_rad_s - 0.75).abs() < 1e-5);
    }

    #[test]
    fn circle_distance_does_not_depend_on_the_tick_length() {
        // The omega * dt^2 bug makes the distance scale with dt; here it must not.
        let mut c = config(TrajectoryKind::Circle);
        c.speed_m_s = 0.5;
        let mut lengths = heapless::Vec::<f32, 3>::new();
        for dt in [0.2, 0.05, 0.01] {
            let mut t = Trajectory::new(&c);
            t.start(Vector3::zeros(), 0.0);
            fly(&mut t, 1.0, dt);
            let _ = lengths.push(t.path_time_s());
        }
        // Ramp of 0.25 s: 1 s of flight is 0.875 s of path time at any step.
        for l in &lengths {
            assert!((l - 0.875).abs() < 1e-4, "{lengths:?}");
        }
    }

    #[test]
    fn circle_starts_at_the_origin_and_follows_the_design_formula() {
        let mut t = Trajectory::new(&config(TrajectoryKind::Circle));
        t.start(Vector3::new(1.0, 2.0, -3.0), 0.5);
        assert_eq!(t.reference().position_ned, Vector3::new(1.0, 2.0, -3.0));
        fly(&mut t, 3.0, 0.01);
        let th = t.path_time_s() * 0.5 / 2.0;
        let p = t.reference().position_ned;
        assert!((p.x - (1.0 + 2.0 * (th.cos() - 1.0))).abs() < 1e-4);
        assert!((p.y - (2.0 + 2.0 * th.sin())).abs() < 1e-4);
        assert!((t.reference().yaw_rad - crate::formation::wrap_pi(0.5 + th)).abs() < 1e-4);
    }

    #[test]
    fn speed_is_limited_by_max_speed_and_centripetal_acceleration() {
        let mut c = config(TrajectoryKind::Circle);
        c.speed_m_s = 5.0;
        c.max_speed_m_s = 3.0;
        c.max_accel_m_s2 = 2.0;
        // sqrt(2.0 * 2.0) = 2 m/s.
        assert!((Trajectory::new(&c).speed_m_s() - 2.0).abs() < 1e-6);
        c.max_accel_m_s2 = 10.0;
        assert!((Trajectory::new(&c).speed_m_s() - 3.0).abs() < 1e-6);
    }

    #[test]
    fn feed_forward_matches_finite_differences() {
        for kind in [
            TrajectoryKind::Circle,
            TrajectoryKind::FigureEight,
            TrajectoryKind::Line,
        ] {
            let mut t = Trajectory::new(&config(kind));
            t.start(Vector3::zeros(), 0.0);
            fly(&mut t, 2.0, 0.01);
            let dt = 1e-3;
            let a = t.reference();
            t.advance(dt, false);
            let b = t.reference();
            let v_fd = (b.position_ned - a.position_ned) / dt;
            let a_fd = (b.velocity_ned - a.velocity_ned) / dt;
            assert!((v_fd - a.velocity_ned).norm() < 5e-3, "{kind:?} v");
            assert!((a_fd - a.acceleration_ned).norm() < 2e-2, "{kind:?} a");
        }
    }

    #[test]
    fn figure_eight_and_line_peak_at_the_commanded_speed() {
        for kind in [TrajectoryKind::FigureEight, TrajectoryKind::Line] {
            let mut t = Trajectory::new(&config(kind));
            t.start(Vector3::zeros(), 0.0);
            let mut peak: f32 = 0.0;
            for _ in 0..6000 {
                t.advance(0.01, false);
                peak = peak.max(t.reference().velocity_ned.norm());
            }
            assert!((peak - 0.5).abs() < 2e-3, "{kind:?} peak {peak}");
        }
    }

    #[test]
    fn line_oscillates_along_its_direction() {
        let mut c = config(TrajectoryKind::Line);
        c.line_direction_ned = [0.0, 2.0, 0.0];
        c.radius_m = 1.0;
        let mut t = Trajectory::new(&c);
        t.start(Vector3::zeros(), 0.0);
        let mut max_y: f32 = 0.0;
        for _ in 0..4000 {
            t.advance(0.01, false);
            let p = t.reference().position_ned;
            assert!(p.x.abs() < 1e-6 && p.z.abs() < 1e-6);
            max_y = max_y.max(p.y);
        }
        assert!((max_y - 2.0).abs() < 1e-3);
    }

    #[test]
    fn waypoints_are_reached_and_respect_speed_and_acceleration_limits() {
        let mut c = config(TrajectoryKind::Waypoints);
        c.speed_m_s = 1.0;
        c.max_accel_m_s2 = 0.5;
        for w in [[2.0, 0.0, 0.0], [2.0, 0.4, 0.0], [0.0, 0.0, -1.0]] {
            c.waypoints_ned_m.push(w).unwrap();
        }
        let mut t = Trajectory::new(&c);
        t.start(Vector3::new(10.0, 0.0, -2.0), 0.0);
        let mut last_v = Vector3::zeros();
        for _ in 0..3000 {
            t.advance(0.01, false);
            let r = t.reference();
            assert!(r.velocity_ned.norm() <= 1.0 + 1e-4);
            assert!(r.acceleration_ned.norm() <= 0.5 + 1e-4);
            assert!((r.velocity_ned - last_v).norm() / 0.01 <= 0.5 + 1e-2);
            last_v = r.velocity_ned;
        }
        assert!(t.is_done());
        assert!((t.reference().position_ned - Vector3::new(10.0, 0.0, -3.0)).norm() < 1e-4);
        assert_eq!(t.reference().velocity_ned, Vector3::zeros());
    }

    #[test]
    fn periodic_trajectory_winds_down_after_its_duration() {
        let mut c = config(TrajectoryKind::Circle);
        c.duration_s = 3.0;
        let mut t = Trajectory::new(&c);
        t.start(Vector3::zeros(), 0.0);
        fly(&mut t, 3.0, 0.01);
        assert!(!t.is_done());
        fly(&mut t, 1.0, 0.01);
        assert!(t.is_done());
        assert!(t.reference().velocity_ned.norm() < 1e-6);
    }

    #[test]
    fn stop_halts_the_reference_and_it_ramps_up_again() {
        let mut t = Trajectory::new(&config(TrajectoryKind::Circle));
        t.start(Vector3::zeros(), 0.0);
        fly(&mut t, 2.0, 0.01);
        let before = t.reference().position_ned;
        t.advance(0.5, true);
        assert_eq!(t.reference().position_ned, before);
        assert_eq!(t.reference().velocity_ned, Vector3::zeros());
        t.advance(0.01, false);
        assert!(t.reference().velocity_ned.norm() < 0.5);
    }

    #[test]
    fn hover_holds_the_start_and_bad_dt_is_ignored() {
        let mut t = Trajectory::new(&config(TrajectoryKind::Hover));
        t.start(Vector3::new(1.0, 1.0, -1.0), 0.0);
        t.advance(f32::NAN, false);
        t.advance(-3.0, false);
        fly(&mut t, 1.0, 0.1);
        assert_eq!(t.reference().position_ned, Vector3::new(1.0, 1.0, -1.0));
    }
}
