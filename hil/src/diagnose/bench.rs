//! `slung-hil bench-diagnose`: the diagnosis's time on three 3-drone flights `fly` logs in the
//! full-order world (15-link chains, noisy sensors, a cable 0.1 m longer than configured), all ten
//! candidates fitted: two circles to fit on, a figure eight held out.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::{Inputs, diagnose};

/// A 3-drone scenario in the full-order world: `trajectory` for `mission_s`, `cable`, `effects`
/// (lines of `[effects]`), and the drones' and the load's position noise.
pub fn scenario(trajectory: &str, cable: &str, effects: &str, noise_m: f64, mission_s: f64) -> String {
    format!(
        r#"
[mission]
drones = 3
trajectory = "{trajectory}"
radius_m = 2.0
speed_m_s = 1.5
duration_s = {mission_s}

[world]
cable = "{cable}"
cable_length_m = 2.19
cable_links = 15
load_mass_kg = 1.62
formation_radius_m = 1.0

[effects]
{effects}

[sensors]
position_noise_m = {noise_m}
pixel_noise_px = 0.5
mocap_noise_m = {noise_m}
"#
    )
}

/// Take-off, tensioning, lowering and landing around the mission, seconds.
const FLIGHT_BESIDES_MISSION_S: f64 = 70.0;

#[derive(Debug, Clone, Serialize)]
pub struct BenchDiagnose {
    pub logs: usize,
    pub drones: usize,
    pub log_s: Vec<f64>,
    pub candidates: usize,
    pub threads: usize,
    pub fly_wall_s: f64,
    pub diagnose_wall_s: f64,
    /// Peak resident memory of the process (flights included), from /proc.
    pub peak_rss_mb: Option<f64>,
    pub selected: Vec<&'static str>,
    pub holdout_shrink: f64,
    /// Where the diagnosis's time went: each step it reported, and the seconds until the next.
    pub stages: Vec<Stage>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Stage {
    pub step: String,
    pub wall_s: f64,
}

/// Flies the three logs (of about `log_s` each) into `dir` and times their diagnosis.
pub fn run(dir: &Path, log_s: f64) -> anyhow::Result<BenchDiagnose> {
    let mission_s = (log_s - FLIGHT_BESIDES_MISSION_S).max(10.0);
    let effect = "cable_length_error_m = 0.1";
    let flights = [("circle", 1), ("circle", 2), ("figure8", 3)];
    let started = Instant::now();
    let mut logs = Vec::new();
    let mut durations = Vec::new();
    for (k, (trajectory, seed)) in flights.iter().enumerate() {
        let text = scenario(trajectory, "chain", effect, super::trial::NOISE_M, mission_s);
        let (out, summary) = super::trial::flown(dir, &format!("bench_{}_{trajectory}", k + 1), &text, *seed)?;
        durations.push(summary.duration_s);
        logs.push(out);
    }
    let fly_wall_s = started.elapsed().as_secs_f64();
    let inputs = Inputs {
        train: logs[..2].to_vec(),
        holdout: logs[2..].to_vec(),
        reference_sim: Vec::new(),
    };
    let started = Instant::now();
    let mut marks: Vec<(String, Instant)> = Vec::new();
    let d = diagnose(&inputs, |step| marks.push((step.to_string(), Instant::now())))?;
    let finished = Instant::now();
    let stages = marks
        .iter()
        .enumerate()
        .map(|(i, (step, at))| Stage {
            step: step.clone(),
            wall_s: marks
                .get(i + 1)
                .map_or(finished, |m| m.1)
                .duration_since(*at)
                .as_secs_f64(),
        })
        .collect();
    Ok(BenchDiagnose {
        logs: logs.len(),
        drones: 3,
        log_s: durations,
        candidates: d.effects.len(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        fly_wall_s,
        diagnose_wall_s: finished.duration_since(started).as_secs_f64(),
        peak_rss_mb: peak_rss_mb(),
        selected: d.selected,
        holdout_shrink: d.final_.shrink,
        stages,
    })
}

fn peak_rss_mb() -> Option<f64> {
    Some(crate::process::proc_status_kb("self", "VmHWM:")? as f64 / 1024.0)
}
