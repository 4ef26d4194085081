//! The world benchmark behind `slung-sim bench` (DESIGN.md §6): each case flies a formation in
//! hover for a fixed simulated time on one thread and reports the real-time factor, by the wall
//! clock and by the thread's CPU time (on a loaded machine the two differ several-fold).
//!
//! Stable per-step costs come from instruction counts: `valgrind --tool=callgrind
//! --dump-after='slung_host_sim::world::bench::run_case' slung-sim bench --json` writes one profile
//! per case, in the order of [`default_cases`]; its total over `sim_s / dt_s` is the count per step.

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
    /// CPU time of the benchmarking thread, s: on a shared, loaded machine the wall clock also
    /// counts the time other processes held the core.
    pub cpu_s: f64,
    /// Simulated over CPU seconds: the real-time factor one otherwise idle core would give.
    pub cpu_realtime_factor: f64,
}

/// CPU time used by the calling thread so far, s (NaN where the OS does not say). The thread's
/// CPU clock, not getrusage: that one counts in scheduler ticks (4 ms here), a tenth of a case.
fn thread_cpu_s() -> f64 {
    use nix::time::{ClockId, clock_gettime};
    match clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID) {
        Ok(t) => t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9,
        Err(_) => f64::NAN,
    }
}

/// One benchmark case to run.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseSpec {
    pub name: String,
    pub model: CableModel,
    pub links: usize,
    pub drones: usize,
    pub dt_s: f64,
    pub sim_s: f64,
}

/// The cases the issue asks for (3 drones taut, 3 and 8 drones with 15-link chains) plus elastic,
/// each at the default 1 kHz step and at the world's step limit ([`WorldConfig::step_limit_s`]:
/// the rate loop's period, 2 ms, which is shorter than ground contact's stability limit; the
/// cables' constraints are solved implicitly and set none).
pub fn default_cases() -> Vec<CaseSpec> {
    let mut cases = Vec::new();
    for at_limit in [false, true] {
        for (what, model, links, drones, sim_s) in [
            ("taut", CableModel::Taut, 1, 3, 60.0),
            ("elastic", CableModel::Elastic, 1, 3, 60.0),
            ("15-link chains", CableModel::Chain, 15, 3, 20.0),
            ("15-link chains", CableModel::Chain, 15, 8, 10.0),
        ] {
            let (dt_s, rate) = if at_limit {
                let dt_s = case_config(model, links, drones).step_limit_s();
                (dt_s, format!("{:.0} Hz (step limit)", 1.0 / dt_s))
            } else {
                (0.001, "1 kHz".to_string())
            };
            cases.push(CaseSpec {
                name: format!("{drones} drones, {what}, {rate}"),
                model,
                links,
                drones,
                dt_s,
                sim_s,
            });
        }
    }
    cases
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
pub fn run_case(spec: &CaseSpec) -> anyhow::Result<BenchCase> {
    let CaseSpec {
        name,
        model,
        links,
        drones,
        dt_s,
        sim_s,
    } = spec.clone();
    let mut cfg = case_config(model, links, drones);
    cfg.dt_s = dt_s;
    let mut world = World::new(cfg)?;
    let start: Vec<_> = (0..drones)
        .map(|i| (world.drone(i).pos_ned_m, world.drone_yaw_rad(i)))
        .collect();
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s();
    let ticks = (sim_s / 0.01).round() as u64;
    for tick in 1..=ticks {
        let t = tick as f64 * 0.01;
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
    let cpu_s = thread_cpu_s() - cpu0;
    let load = world.load().pos_ned_m;
    anyhow::ensure!(
        load.iter().all(|v| v.is_finite()),
        "case {name}: the simulation diverged"
    );
    Ok(BenchCase {
        name,
        cable: model.name().to_string(),
        links,
        drones,
        dt_s,
        sim_s: world.time_s(),
        wall_s,
        realtime_factor: world.time_s() / wall_s,
        cpu_s,
        cpu_realtime_factor: world.time_s() / cpu_s,
    })
}
