//! The world against analytic results: static tensions, pendulum period, catenary, energy, and the
//! chain's limit as its mass vanishes.

use nalgebra::{Matrix3, UnitQuaternion};
use slung_host_sim::world::{CableModel, Scenario, Start, V3, World, WorldConfig};

fn config(model: CableModel, drones: u8, start: Start) -> WorldConfig {
    let mut s = Scenario::default();
    s.mission.drones = drones;
    s.world.cable = model;
    s.world.start = start;
    WorldConfig::from_scenario(&s)
}

/// Cable tensions that hold the load still given the cable directions (force balance on the load).
fn geometric_tensions(world: &World) -> Vec<f64> {
    let n = world.drone_count();
    assert_eq!(n, 3);
    let mut a = Matrix3::zeros();
    for c in 0..n {
        let k = world.cables().segments_per_cable();
        let d = (world.cable_node(c, k) - world.cable_node(c, 0)).normalize();
        a.set_column(c, &d);
    }
    let weight = V3::new(0.0, 0.0, world.load().mass_kg * world.config().gravity_m_s2);
    let t = a.lu().solve(&weight).expect("three non-coplanar cables");
    t.iter().copied().collect()
}

#[test]
fn hover_tensions_match_the_geometry_within_one_percent() {
    hover_tensions_match_the_geometry(&mut World::new(config(CableModel::Taut, 3, Start::Hover)).unwrap());
}

#[test]
fn hover_tensions_match_the_geometry_with_cables_hooked_below_the_drones() {
    // The cable then pulls with a lever on each drone, which its rate loop holds.
    let mut s = Scenario::default();
    s.world.cable = CableModel::Taut;
    s.world.start = Start::Hover;
    s.effects.attachment_offset_m = 0.1;
    let mut world = World::new(WorldConfig::from_scenario(&s)).unwrap();
    assert_eq!(world.config().drone_attach_frd_m, [0.0, 0.0, 0.1]);
    hover_tensions_match_the_geometry(&mut world);
    // In steady hover the rotors' torque balances the cable's about each drone's centre of mass.
    let cfg = world.config().clone();
    let attach = V3::from(cfg.drone_attach_frd_m);
    for i in 0..3 {
        let body = world.drone(i);
        let rot = body.att.to_rotation_matrix();
        let pull = V3::from(world.cable_tension(i).force_on_drone_ned_n);
        let cable = rot.inverse() * (rot * attach).cross(&pull);
        let mut rotors = V3::zeros();
        for (w, [x, y]) in world.motor_speeds_rad_s(i).iter().zip(cfg.drone.rotor_xy_m) {
            let thrust = cfg.thrust_scale * cfg.drone.thrust_coeff * w * w;
            rotors += V3::new(-y * thrust, x * thrust, 0.0);
        }
        let (cable_xy, sum_xy) = (cable.xy().norm(), (cable + rotors).xy().norm());
        assert!(cable_xy > 0.05, "drone {i}: the cable's lever torque is {cable_xy} N m");
        assert!(
            sum_xy < 0.01 * cable_xy,
            "drone {i}: rotors {rotors:?} against cable {cable:?} N m"
        );
    }
}

fn hover_tensions_match_the_geometry(world: &mut World) {
    world.run_until(6.0);
    let mut mean = [0.0; 3];
    let mut geo = [0.0; 3];
    let samples = 500;
    for _ in 0..samples {
        world.step();
        let g = geometric_tensions(world);
        for c in 0..3 {
            mean[c] += world.cable_tension(c).load_end_n / samples as f64;
            geo[c] += g[c] / samples as f64;
        }
    }
    for c in 0..3 {
        let rel = (mean[c] - geo[c]).abs() / geo[c];
        assert!(rel < 0.01, "cable {c}: {} N vs geometry {} N", mean[c], geo[c]);
    }
}

#[test]
fn static_tensions_under_the_nominal_formation_match_the_formula() {
    let mut world = undamped_world();
    world.run_until(1.0);
    // Each cable carries a third of the weight along its slant: t = m g L / (3 h).
    let cfg = world.config();
    let l = cfg.cable.length_m;
    let h = (l * l - (cfg.formation_radius_m - cfg.load.attach_radius_m).powi(2)).sqrt();
    let nominal = world.load().mass_kg * cfg.gravity_m_s2 / 3.0 * l / h;
    for c in 0..3 {
        let t = world.cable_tension(c).load_end_n;
        assert!((t - nominal).abs() < 0.01 * nominal, "cable {c}: {t} N vs {nominal} N");
    }
    assert!(world.load().vel_ned_m_s.norm() < 1e-6);
}

/// One pinned drone, the cable on the load's centre of mass: a simple pendulum.
fn pendulum(model: CableModel) -> World {
    let mut cfg = config(model, 1, Start::Hover);
    cfg.load.attach_radius_m = 0.0;
    cfg.load.attach_z_m = 0.0;
    cfg.ground.enabled = false;
    let mut world = World::new(cfg).unwrap();
    world.set_armed(0, false);
    let d = world.drone_mut(0);
    d.held = true;
    d.pos_ned_m = V3::new(0.0, 0.0, -5.0);
    let th = 2f64.to_radians();
    let l = world.config().cable.length_m;
    world.load_mut().pos_ned_m = V3::new(l * th.sin(), 0.0, -5.0 + l * th.cos());
    world.relayout_cables();
    world
}

#[test]
fn small_swing_period_is_two_pi_root_l_over_g() {
    let mut world = pendulum(CableModel::Taut);
    let l = world.config().cable.length_m;
    let expected = std::f64::consts::TAU * (l / world.config().gravity_m_s2).sqrt();
    let mut crossings = Vec::new();
    let mut prev = world.load().pos_ned_m.x;
    while crossings.len() < 11 && world.time_s() < 30.0 {
        world.step();
        let x = world.load().pos_ned_m.x;
        if prev > 0.0 && x <= 0.0 {
            // Interpolate the crossing time within the step.
            let f = prev / (prev - x);
            crossings.push(world.time_s() - world.config().dt_s * (1.0 - f));
        }
        prev = x;
    }
    assert_eq!(crossings.len(), 11);
    let period = (crossings[10] - crossings[0]) / 10.0;
    let rel = (period - expected).abs() / expected;
    assert!(rel < 0.02, "period {period} s vs {expected} s");
}

/// Catenary through (0, 0) and (d, -dh) (x horizontal, y up) of length l: (a, x0, c) with
/// y = a cosh((x - x0) / a) + c.
fn catenary(d: f64, dh: f64, l: f64) -> (f64, f64, f64) {
    let target = (l * l - dh * dh).sqrt();
    let (mut lo, mut hi) = (1e-3, 1e3);
    for _ in 0..200 {
        let a = 0.5 * (lo + hi);
        if 2.0 * a * (d / (2.0 * a)).sinh() > target {
            lo = a
        } else {
            hi = a
        }
    }
    let a = 0.5 * (lo + hi);
    let x0 = d / 2.0 - a * (-dh / l).atanh();
    let c = -a * (x0 / a).cosh();
    (a, x0, c)
}

#[test]
fn hanging_chain_matches_the_catenary() {
    let mut cfg = config(CableModel::Chain, 1, Start::Hover);
    cfg.cable.links = 20;
    cfg.cable.length_m = 2.0;
    cfg.cable.linear_density_kg_m = 0.05;
    cfg.cable.stiffness_n = None;
    // Heavy air drag on the nodes only settles the chain; the static shape does not depend on it.
    cfg.cable.diameter_m = 0.2;
    cfg.load.attach_radius_m = 0.0;
    cfg.load.attach_z_m = 0.0;
    cfg.ground.enabled = false;
    cfg.solver_iterations = 3;
    let (d, dh, l, w) = (1.5, 0.4, 2.0, 0.05 * 9.81);
    let mut world = World::new(cfg).unwrap();
    world.set_armed(0, false);
    world.drone_mut(0).held = true;
    world.drone_mut(0).pos_ned_m = V3::new(0.0, 0.0, -5.0);
    world.load_mut().held = true;
    world.load_mut().pos_ned_m = V3::new(d, 0.0, -5.0 + dh);
    world.relayout_cables();
    world.run_until(25.0);

    let (a, x0, c) = catenary(d, dh, l);
    let y = |x: f64| a * ((x - x0) / a).cosh() + c;
    let k = world.cables().segments_per_cable();
    let mut max_sag: f64 = 0.0;
    let mut max_err: f64 = 0.0;
    for j in 1..k {
        let p = world.cable_node(0, j);
        let (x, height) = (p.x, -(p.z + 5.0));
        let chord = -dh * x / d;
        max_sag = max_sag.max(chord - y(x));
        max_err = max_err.max((height - y(x)).abs());
    }
    assert!(
        max_err < 0.02 * max_sag,
        "shape error {max_err} m on a sag of {max_sag} m"
    );

    // Anchor forces: the end segment's pull plus the half segment lumped on each anchor.
    let t = world.cable_tension(0);
    let lump = V3::new(0.0, 0.0, w * l / k as f64 / 2.0);
    let top = (V3::from(t.force_on_drone_ned_n) + lump).norm();
    let bottom = (V3::from(t.force_on_load_ned_n) + lump).norm();
    let t_top = w * a * (x0 / a).cosh();
    let t_bottom = w * a * ((d - x0) / a).cosh();
    assert!((top - t_top).abs() < 0.02 * t_top, "top {top} N vs {t_top} N");
    assert!(
        (bottom - t_bottom).abs() < 0.02 * t_bottom,
        "bottom {bottom} N vs {t_bottom} N"
    );
    let diff = top - bottom;
    assert!(
        (diff - w * dh).abs() < 0.02 * t_top,
        "end difference {diff} N vs w dh {} N",
        w * dh
    );
}

/// Three pinned drones and a swinging, spinning load on taut cables, no air, no damping.
fn undamped_world() -> World {
    let mut cfg = config(CableModel::Taut, 3, Start::Hover);
    cfg.ground.enabled = false;
    let mut world = World::new(cfg).unwrap();
    for i in 0..3 {
        world.set_armed(i, false);
        world.drone_mut(i).held = true;
    }
    world
}

#[test]
fn undamped_energy_drifts_less_than_a_tenth_of_a_percent_in_a_minute() {
    let mut world = undamped_world();
    let rest = world.energy_j();
    // Spin the load and give it the velocity that keeps every cable length constant
    // (n_i . (v + w x r_i) = 0), small enough that no cable goes slack: re-tensioning an
    // inextensible cable is an inelastic impact and rightly loses energy.
    let omega_ned = V3::new(0.8, -0.5, 1.0);
    let mut rows = Matrix3::zeros();
    let mut rhs = V3::zeros();
    for c in 0..3 {
        let (top, bottom) = (world.cable_node(c, 0), world.cable_node(c, 1));
        let n = (bottom - top).normalize();
        let r = bottom - world.load().pos_ned_m;
        rows.set_row(c, &n.transpose());
        rhs[c] = -n.dot(&omega_ned.cross(&r));
    }
    let v = rows.lu().solve(&rhs).expect("three non-coplanar cables");
    let load = world.load_mut();
    load.vel_ned_m_s = v;
    load.omega_frd_rad_s = load.att.inverse() * omega_ned;
    // The first step projects away the part of the kick the cables do not allow.
    world.step();
    let e0 = world.energy_j();
    let swing = e0 - rest;
    assert!(swing > 0.01, "{swing}");
    let mut worst: f64 = 0.0;
    let mut min_tension = f64::INFINITY;
    while world.time_s() < 60.0 {
        world.step();
        worst = worst.max((world.energy_j() - e0).abs());
        for c in 0..3 {
            min_tension = min_tension.min(world.cable_tension(c).load_end_n);
        }
    }
    assert!(min_tension > 0.5, "a cable went slack ({min_tension} N)");
    // Relative to the swing energy (stricter than relative to the total, which includes m g h).
    assert!(worst < 1e-3 * swing, "energy drift {worst} J of {swing} J");
}

/// Load-end tensions of a hanging load under three pinned drones after it settles.
fn settled_tensions(model: CableModel, density: f64) -> [f64; 3] {
    let mut cfg = config(model, 3, Start::Hover);
    cfg.ground.enabled = false;
    cfg.cable.linear_density_kg_m = density;
    cfg.cable.diameter_m = 0.05;
    cfg.cable.stiffness_n = None;
    cfg.air.load_drag_cd_area_m2 = 0.5;
    cfg.load.drag_cd_area_m2 = 0.5;
    let mut world = World::new(cfg).unwrap();
    for i in 0..3 {
        world.set_armed(i, false);
        world.drone_mut(i).held = true;
    }
    world.run_until(4.0);
    let mut t = [0.0; 3];
    for _ in 0..200 {
        world.step();
        for (c, tc) in t.iter_mut().enumerate() {
            *tc += world.cable_tension(c).load_end_n / 200.0;
        }
    }
    t
}

#[test]
fn chain_tensions_approach_the_taut_model_as_link_mass_vanishes() {
    let taut = settled_tensions(CableModel::Taut, 0.0);
    let mut errors = Vec::new();
    for density in [3e-2, 1e-2, 3e-3] {
        let chain = settled_tensions(CableModel::Chain, density);
        let err = (0..3).map(|c| (chain[c] - taut[c]).abs() / taut[c]).fold(0.0, f64::max);
        errors.push(err);
    }
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    assert!(errors[2] < 0.001, "{errors:?}");
}

#[test]
fn elastic_cable_stretches_by_tension_times_length_over_ea() {
    let mut cfg = config(CableModel::Elastic, 1, Start::Hover);
    cfg.cable.stiffness_n = Some(2000.0);
    cfg.load.attach_radius_m = 0.0;
    cfg.load.attach_z_m = 0.0;
    cfg.ground.enabled = false;
    cfg.air.load_drag_cd_area_m2 = 0.5;
    let mut world = World::new(cfg).unwrap();
    world.set_armed(0, false);
    world.drone_mut(0).held = true;
    world.drone_mut(0).pos_ned_m = V3::new(0.0, 0.0, -5.0);
    world.load_mut().pos_ned_m = V3::new(0.0, 0.0, -4.0);
    world.run_until(6.0);
    let weight = world.load().mass_kg * world.config().gravity_m_s2;
    let t = world.cable_tension(0).load_end_n;
    assert!((t - weight).abs() < 1e-3 * weight, "{t} vs {weight}");
    let stretch = world.load().pos_ned_m.z - (-4.0);
    let expected = weight * 1.0 / 2000.0;
    assert!((stretch - expected).abs() < 0.01 * expected, "{stretch} vs {expected}");
}

#[test]
fn same_seed_gives_the_same_run() {
    let run = |seed: u64| {
        let mut s = Scenario::default();
        s.world.start = Start::Hover;
        s.effects.gust_std_m_s = 0.5;
        s.effects.load_drag_cd_area_m2 = 0.05;
        s.sensors.position_noise_m = 0.01;
        s.sim.seed = seed;
        let mut world = World::new(WorldConfig::from_scenario(&s)).unwrap();
        world.run_until(1.0);
        let odo: Vec<_> = world.outputs_mut().odometry.drain().collect();
        (world.load().pos_ned_m, odo)
    };
    let (a, oa) = run(5);
    let (b, ob) = run(5);
    let (c, _) = run(6);
    assert_eq!(a, b);
    assert_eq!(oa, ob);
    assert_ne!(a, c);
}

#[test]
fn load_rests_on_the_ground_with_slack_cables_before_takeoff() {
    let mut world = World::new(config(CableModel::Chain, 3, Start::Ground)).unwrap();
    let z0 = world.load().pos_ned_m.z;
    world.run_until(2.0);
    let load = world.load();
    assert!((load.pos_ned_m.z - z0).abs() < 0.005, "{}", load.pos_ned_m.z);
    assert!(load.vel_ned_m_s.norm() < 1e-3);
    for i in 0..3 {
        assert!(world.landed(i));
        // Only the weight of the chain's own suspended part.
        assert!(
            world.cable_tension(i).load_end_n < 0.1,
            "{}",
            world.cable_tension(i).load_end_n
        );
    }
}

/// Period of small twists of the load under three pinned drones (a trifilar pendulum), from the
/// load's yaw crossing zero, and the analytic one, 2 pi sqrt(I_z h / (m g r_a r_d)).
fn torsion_periods(model: CableModel) -> (f64, f64) {
    let mut cfg = config(model, 3, Start::Hover);
    cfg.ground.enabled = false;
    let mut world = World::new(cfg).unwrap();
    for i in 0..3 {
        world.set_armed(i, false);
        world.drone_mut(i).held = true;
    }
    let cfg = world.config().clone();
    let twist = UnitQuaternion::from_euler_angles(0.0, 0.0, 3f64.to_radians());
    let load = world.load_mut();
    load.att = twist * load.att;
    world.relayout_cables();
    let mut crossings = Vec::new();
    let mut prev = world.load().att.euler_angles().2;
    while crossings.len() < 6 && world.time_s() < 20.0 {
        world.step();
        let yaw = world.load().att.euler_angles().2;
        if prev > 0.0 && yaw <= 0.0 {
            let f = prev / (prev - yaw);
            crossings.push(world.time_s() - cfg.dt_s * (1.0 - f));
        }
        prev = yaw;
    }
    assert_eq!(crossings.len(), 6, "the load did not oscillate in yaw: {crossings:?}");
    let period = (crossings[5] - crossings[0]) / 5.0;
    let (r_a, r_d) = (cfg.load.attach_radius_m, cfg.formation_radius_m);
    let l = cfg.cable.length_m;
    let h = (l * l - (r_d - r_a).powi(2)).sqrt();
    let m = world.load().mass_kg;
    let i_z = cfg.load.inertia_kg_m2[2];
    let expected = std::f64::consts::TAU * (i_z * h / (m * cfg.gravity_m_s2 * r_a * r_d)).sqrt();
    (period, expected)
}

#[test]
fn taut_load_twists_with_the_trifilar_period() {
    let (period, expected) = torsion_periods(CableModel::Taut);
    let rel = (period - expected).abs() / expected;
    assert!(rel < 0.02, "period {period} s vs {expected} s");
}

#[test]
fn chain_load_twists_with_the_trifilar_period() {
    let (period, expected) = torsion_periods(CableModel::Chain);
    let rel = (period - expected).abs() / expected;
    assert!(rel < 0.03, "period {period} s vs {expected} s");
}

#[test]
fn load_follows_a_formation_turned_by_hand() {
    // Three pinned drones moved on the hover formation as it turns at the thesis circle's yaw rate
    // (0.75 rad/s), the rate eased in over 4 s: the suspension's torsional stiffness turns the load
    // with them, lagging by about the yaw acceleration over the squared torsional frequency.
    let mut cfg = config(CableModel::Taut, 3, Start::Hover);
    cfg.ground.enabled = false;
    let mut world = World::new(cfg).unwrap();
    let centre = world.load().pos_ned_m;
    let formation: Vec<_> = (0..3).map(|i| world.formation_offset(i)).collect();
    for i in 0..3 {
        world.set_armed(i, false);
        world.drone_mut(i).held = true;
    }
    let (omega, ramp_s) = (0.75, 4.0);
    let k = std::f64::consts::PI / ramp_s;
    let mut worst: f64 = 0.0;
    let mut yaw = 0.0;
    while world.time_s() < ramp_s + std::f64::consts::TAU / omega {
        let s = world.time_s();
        yaw = if s < ramp_s {
            0.5 * omega * (s - (k * s).sin() / k)
        } else {
            0.5 * omega * ramp_s + omega * (s - ramp_s)
        };
        let turn = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        for (i, (off, drone_yaw)) in formation.iter().enumerate() {
            let d = world.drone_mut(i);
            d.pos_ned_m = centre + turn * off;
            d.att = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw + drone_yaw);
        }
        world.relayout_cables();
        world.step();
        let err = world.load().att.euler_angles().2 - yaw;
        let err = (err + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        worst = worst.max(err.abs());
    }
    assert!(yaw > std::f64::consts::TAU, "turned {yaw} rad");
    assert!(
        worst < 0.5f64.to_radians(),
        "load yaw lagged {} deg",
        worst.to_degrees()
    );
    assert!((world.load().pos_ned_m - centre).norm() < 1e-3);
}
