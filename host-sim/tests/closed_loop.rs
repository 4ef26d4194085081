//! Scripted closed loop, no firmware: three drones lift the load off the ground, carry it round the
//! thesis circle (2 m radius, 1.5 m/s, 1 m cables) and set it down again, with PX4's cascade
//! tracking formation setpoints (Eq. 3.5) that carry velocity and acceleration feed-forward.

use slung_host_sim::world::{CableModel, Scenario, Start, TrajectorySetpoint, V3, World, WorldConfig};

/// Load reference: position, velocity, acceleration (NED) and yaw, yaw rate, yaw acceleration.
struct Reference {
    p: V3,
    v: V3,
    a: V3,
    yaw: f64,
    yaw_rate: f64,
    yaw_acc: f64,
}

/// The mission as a function of time, with its phase boundaries.
struct Script {
    radius_m: f64,
    omega: f64,
    ramp_s: f64,
    z_ground: f64,
    z_slack: f64,
    z_fly: f64,
    climb_m_s: f64,
    t_arm: f64,
    t_lift: f64,
    t_circle: f64,
    t_lower: f64,
    t_end: f64,
}

impl Script {
    fn new() -> Self {
        let radius_m = 2.0;
        let omega = 1.5 / radius_m;
        let ramp_s = 2.0;
        let z_ground = -0.1;
        // Formation 0.3 m low so the cables stay slack before tensioning (DESIGN.md §2).
        let z_slack = z_ground + 0.3;
        let z_fly = -1.2;
        let climb_m_s = 0.4;
        let t_arm = 1.0;
        // Take off and climb to the slack formation, then start tensioning.
        let t_lift = t_arm + 2.5;
        let t_circle = t_lift + (z_slack - z_fly) / climb_m_s + 1.5;
        let cruise = (std::f64::consts::TAU - omega * ramp_s) / omega;
        let t_circle_end = t_circle + 2.0 * ramp_s + cruise;
        let t_lower = t_circle_end + 1.5;
        let t_end = t_lower + (z_slack - z_fly) / climb_m_s + 3.0;
        Self {
            radius_m,
            omega,
            ramp_s,
            z_ground,
            z_slack,
            z_fly,
            climb_m_s,
            t_arm,
            t_lift,
            t_circle,
            t_lower,
            t_end,
        }
    }

    /// Circle angle, rate and acceleration: rate ramps up, cruises, ramps down; one full turn.
    fn theta(&self, t: f64) -> (f64, f64, f64) {
        full_turn(t - self.t_circle, self.omega, self.ramp_s)
    }

    fn reference(&self, t: f64) -> Reference {
        let (mut z, mut vz) = (self.z_ground, 0.0);
        if t >= self.t_arm {
            z = self.z_slack;
        }
        if t >= self.t_lift {
            let lifted = self.z_slack - self.climb_m_s * (t - self.t_lift);
            if lifted > self.z_fly {
                z = lifted;
                vz = -self.climb_m_s;
            } else {
                z = self.z_fly;
            }
        }
        if t >= self.t_lower {
            let lowered = self.z_fly + self.climb_m_s * (t - self.t_lower);
            if lowered < self.z_slack {
                z = lowered;
                vz = self.climb_m_s;
            } else {
                z = self.z_slack;
                vz = 0.0;
            }
        }
        let (th, thd, thdd) = self.theta(t);
        let r = self.radius_m;
        Reference {
            p: V3::new(r * (th.cos() - 1.0), r * th.sin(), z),
            v: V3::new(-r * th.sin() * thd, r * th.cos() * thd, vz),
            a: V3::new(
                -r * (th.cos() * thd * thd + th.sin() * thdd),
                r * (-th.sin() * thd * thd + th.cos() * thdd),
                0.0,
            ),
            yaw: th,
            yaw_rate: thd,
            yaw_acc: thdd,
        }
    }
}

/// Angle, rate and acceleration `s` seconds into one full turn at `omega`, the rate ramped linearly
/// up and down over `ramp_s`.
fn full_turn(s: f64, omega: f64, ramp_s: f64) -> (f64, f64, f64) {
    let acc = omega / ramp_s;
    let total = std::f64::consts::TAU / omega + ramp_s;
    if s <= 0.0 {
        (0.0, 0.0, 0.0)
    } else if s < ramp_s {
        (0.5 * acc * s * s, acc * s, acc)
    } else if s < total - ramp_s {
        (0.5 * omega * ramp_s + omega * (s - ramp_s), omega, 0.0)
    } else if s < total {
        let q = total - s;
        (std::f64::consts::TAU - 0.5 * acc * q * q, acc * q, -acc)
    } else {
        (std::f64::consts::TAU, 0.0, 0.0)
    }
}

/// Drone i's setpoint: the load reference composed with its formation pose (Eq. 3.5), with the
/// rotating formation's velocity and acceleration.
fn drone_setpoint(world: &World, i: usize, r: &Reference) -> TrajectorySetpoint {
    let (off, yaw_off) = world.formation_offset(i);
    let (s, c) = r.yaw.sin_cos();
    let o = V3::new(c * off.x - s * off.y, s * off.x + c * off.y, off.z);
    let zhat = V3::z();
    let p = r.p + o;
    let v = r.v + zhat.cross(&o) * r.yaw_rate;
    let a = r.a + zhat.cross(&o) * r.yaw_acc - V3::new(o.x, o.y, 0.0) * r.yaw_rate.powi(2);
    TrajectorySetpoint {
        position: [p.x as f32, p.y as f32, p.z as f32],
        velocity: [v.x as f32, v.y as f32, v.z as f32],
        acceleration: [a.x as f32, a.y as f32, a.z as f32],
        yaw: (r.yaw + yaw_off) as f32,
        yawspeed: r.yaw_rate as f32,
        ..TrajectorySetpoint::default()
    }
}

fn fly(model: CableModel) -> (f64, f64, World) {
    let mut s = Scenario::default();
    s.world.cable = model;
    s.world.start = Start::Ground;
    s.world.cable_length_m = 1.0;
    s.world.formation_radius_m = 0.6;
    let mut world = World::new(WorldConfig::from_scenario(&s)).unwrap();
    let script = Script::new();
    let mut worst: f64 = 0.0;
    let mut max_lift: f64 = 0.0;
    let mut t = 0.0;
    while t < script.t_end {
        t += 0.01;
        let r = script.reference(t);
        for i in 0..3 {
            if t >= script.t_arm && !world.armed(i) {
                world.set_armed(i, true);
            }
            let sp = drone_setpoint(&world, i, &r);
            world.set_setpoint(i, sp);
        }
        world.run_until(t);
        let err = (world.load().pos_ned_m - world.quasi_static_load_position()).norm();
        worst = worst.max(err);
        max_lift = max_lift.max(-world.load().pos_ned_m.z);
    }
    land(&mut world);
    (worst, max_lift, world)
}

/// Each drone descends at 0.5 m/s onto the ground beside the load, then disarms.
fn land(world: &mut World) {
    let start: Vec<_> = (0..3)
        .map(|i| (world.drone(i).pos_ned_m, world.drone_yaw_rad(i)))
        .collect();
    let t0 = world.time_s();
    while world.time_s() < t0 + 4.0 {
        let t = world.time_s() - t0 + 0.01;
        for (i, (p, yaw)) in start.iter().enumerate() {
            // Aim a little below the ground so the drone settles on its feet.
            let z = (p.z + 0.5 * t).min(0.05);
            let vz = if z < 0.05 { 0.5 } else { 0.0 };
            let mut sp = TrajectorySetpoint::position_yaw([p.x, p.y, z], *yaw);
            sp.velocity = [0.0, 0.0, vz];
            world.set_setpoint(i, sp);
            if world.landed(i) && z >= 0.05 {
                world.set_armed(i, false);
            }
        }
        world.run_until(world.time_s() + 0.01);
    }
}

#[test]
fn three_drones_carry_the_load_round_the_thesis_circle_and_set_it_down() {
    let (worst, max_lift, world) = fly(CableModel::Taut);
    // Lifted to about 1.2 m, carried, and back on the ground with slack cables at the start point.
    assert!(max_lift > 1.1, "load only reached {max_lift} m");
    let load = world.load();
    assert!(
        load.pos_ned_m.z > -0.12 && load.vel_ned_m_s.norm() < 0.05,
        "{:?}",
        load.pos_ned_m
    );
    assert!(load.pos_ned_m.xy().norm() < 0.3, "{:?}", load.pos_ned_m);
    for i in 0..3 {
        assert!(
            world.landed(i) && !world.armed(i),
            "drone {i} did not land: {:?}",
            world.drone(i).pos_ned_m
        );
        assert!(world.motor_speeds_rad_s(i).iter().all(|w| *w < 1.0));
        let t = world.cable_tension(i).load_end_n;
        assert!(
            t < 1.0,
            "cable {i} still carries {t} N; drone at {:?}",
            world.drone(i).pos_ned_m
        );
    }
    assert!(worst < 0.3, "load strayed {worst} m from its quasi-static position");
}

#[test]
fn chain_cables_fly_the_same_mission() {
    let (worst, max_lift, _) = fly(CableModel::Chain);
    assert!(max_lift > 1.05, "load only reached {max_lift} m");
    assert!(worst < 0.3, "load strayed {worst} m from its quasi-static position");
}

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// From a hover, the formation turns a full turn at the thesis circle's rate (1.5 m/s on 2 m,
/// 0.75 rad/s), in place or while carrying the load round the circle. Each drone feeds forward the
/// change of its cable's pull as the formation turns (`World::formation_cable_pull_n`): PX4's
/// integrators hold the pull in NED, and without it the formation shrinks and the load spins.
/// Returns the largest load yaw error once the rate ramp is over, and the error at the end.
fn turn_formation(model: CableModel, carry: bool) -> (f64, f64) {
    let mut s = Scenario::default();
    s.world.cable = model;
    s.world.start = Start::Hover;
    s.world.cable_length_m = 1.0;
    s.world.formation_radius_m = 0.6;
    let mut world = World::new(WorldConfig::from_scenario(&s)).unwrap();
    let (radius_m, omega, ramp_s, t_turn) = (2.0, 1.5 / 2.0, 2.0, 1.0);
    let t_end = t_turn + std::f64::consts::TAU / omega + ramp_s;
    let start = world.load().pos_ned_m;
    let (mut worst, mut t): (f64, f64) = (0.0, 0.0);
    while t < t_end + 3.0 {
        t += 0.01;
        let (th, thd, thdd) = full_turn(t - t_turn, omega, ramp_s);
        let mut r = Reference {
            p: start,
            v: V3::zeros(),
            a: V3::zeros(),
            yaw: th,
            yaw_rate: thd,
            yaw_acc: thdd,
        };
        if carry {
            r.p += V3::new(radius_m * (th.cos() - 1.0), radius_m * th.sin(), 0.0);
            r.v = V3::new(-th.sin(), th.cos(), 0.0) * (radius_m * thd);
            r.a = V3::new(
                -radius_m * (th.cos() * thd * thd + th.sin() * thdd),
                radius_m * (-th.sin() * thd * thd + th.cos() * thdd),
                0.0,
            );
        }
        for i in 0..3 {
            let mut sp = drone_setpoint(&world, i, &r);
            sp.add_acceleration(&world.formation_pull_feedforward_m_s2(i, th));
            world.set_setpoint(i, sp);
        }
        world.run_until(t);
        if t > t_turn + ramp_s + 1.0 {
            worst = worst.max(wrap_pi(world.load().att.euler_angles().2 - th).abs());
        }
    }
    let last = wrap_pi(world.load().att.euler_angles().2).abs();
    (worst, last)
}

#[test]
fn load_yaw_follows_a_formation_turning_in_place() {
    let (worst, last) = turn_formation(CableModel::Taut, false);
    assert!(worst < 4f64.to_radians(), "load yaw lagged {} deg", worst.to_degrees());
    assert!(last < 1f64.to_radians(), "load yaw ended {} deg off", last.to_degrees());
}

#[test]
fn load_yaw_follows_a_formation_turning_round_the_thesis_circle() {
    let (worst, last) = turn_formation(CableModel::Chain, true);
    assert!(worst < 4f64.to_radians(), "load yaw lagged {} deg", worst.to_degrees());
    assert!(last < 1f64.to_radians(), "load yaw ended {} deg off", last.to_degrees());
}
