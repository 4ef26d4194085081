//! The world benchmark behind `slung-sim bench` (DESIGN.md §6): each case flies a formation in
//! hover for a fixed simulated time on one thread and reports the real-time factor.

use std::time::Instant;

use super::config::{CableModel, Scenario, Start, WorldConfig};
use super::{TrajectorySetpoint, World};

/// One benchmark case and its result.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BenchCase {
    pub name: String,
    pub cable: String,
    pub links: usize,
    pub drones: usize,
    pub dt_s: f64,
    pub sim_s: f64,
    pub wall_s: f64,
    pub realtime_factor: f64,
}

/// The cases the issue asks for: 3 drones taut, 3 and 8 drones with 15-link chains, plus elastic.
pub fn default_cases() -> Vec<(&'static str, CableModel, usize, usize, f64)> {
    vec![
        ("3 drones, taut", CableModel::Taut, 1, 3, 60.0),
        ("3 drones, elastic", CableModel::Elastic, 1, 3, 60.0),
        ("3 drones, 15-link chains", CableModel::Chain, 15, 3, 20.0),
        ("8 drones, 15-link chains", CableModel::Chain, 15, 8, 10.0),
    ]
}

/// A hovering world for a case (circle formation, 1 m cables, 0.6 m radius; 8 drones widen it).
pub fn case_config(model: CableModel, links: usize, drones: usize) -> WorldConfig {
    let mut s = Scenario::default();
    s.mission.drones = drones as u8;
    s.world.cable = model;
    s.world.cable_links = links as u32;
    s.world.start = Start::Hover;
    if drones > 4 {
        s.world.formation_radius_m = 1.2;
        s.world.cable_length_m = 2.0;
    }
    if model == CableModel::Chain {
        s.effects.cable_linear_density_kg_m = 0.01;
    }
    WorldConfig::from_scenario(&s)
}

/// Runs one case for `sim_s` simulated seconds; the formation drifts slowly so the controllers work.
pub fn run_case(name: &str, model: CableModel, links: usize, drones: usize, sim_s: f64) -> anyhow::Result<BenchCase> {
    let cfg = case_config(model, links, drones);
    let dt_s = cfg.dt_s;
    let mut world = World::new(cfg)?;
    let start: Vec<_> = (0..drones).map(|i| (world.drone(i).pos_ned_m, world.drone_yaw_rad(i))).collect();
    let t0 = Instant::now();
    let mut t = 0.0;
    while t < sim_s {
        t += 0.01;
        // 0.2 m/s north, 10 ms setpoint period like an offboard stream.
        let dx = 0.2 * t;
        for (i, (p, yaw)) in start.iter().enumerate() {
            let mut sp = TrajectorySetpoint::position_yaw([p.x + dx, p.y, p.z], *yaw);
            sp.velocity = [0.2, 0.0, 0.0];
            world.set_setpoint(i, sp);
        }
        world.run_until(t);
        let out = world.outputs_mut();
        out.odometry.clear();
        out.load_truth.clear();
        out.load_imu.clear();
        out.marker.clear();
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let load = world.load().pos_ned_m;
    anyhow::ensure!(load.iter().all(|v| v.is_finite()), "case {name}: the simulation diverged");
    Ok(BenchCase {
        name: name.to_string(),
        cable: model.name().to_string(),
        links,
        drones,
        dt_s,
        sim_s: world.time_s(),
        wall_s,
        realtime_factor: world.time_s() / wall_s,
    })
}
