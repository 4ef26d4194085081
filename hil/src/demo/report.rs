//! `summary.json` (DESIGN.md §6 keys first, then extras) and `report.md`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::daemons::Usage;
use super::record::{self, PhaseEntry};
use super::{FaultRecord, Flight};
use slung_firmware::Phase;

/// The load counts as set down within this of its starting height.
const SET_DOWN_TOLERANCE_M: f64 = 0.05;
/// The mission needs the load lifted at least this much (issue 7).
pub const MIN_LIFT_M: f64 = 1.0;

#[derive(Debug, Clone, Serialize)]
pub struct DaemonSummary {
    pub drone: u8,
    #[serde(flatten)]
    pub usage: Usage,
    /// Exit code; null if killed by a signal.
    pub exit_code: Option<i32>,
    pub killed_by_demo: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct DroneSummary {
    pub drone: u8,
    pub phases: Vec<PhaseEntry>,
    /// Every mission phase reached, in order.
    pub all_phases_in_order: bool,
    pub landed: bool,
    pub disarmed: bool,
    pub formation_rms_m: Option<f64>,
    pub load_estimate_rms_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub completed: bool,
    pub phases: Vec<Phase>,
    pub duration_s: f64,
    pub formation_rms_m: Option<f64>,
    pub load_estimate_rms_m: Option<f64>,
    pub load_estimate_rms_deg: Option<f64>,
    // Extras.
    /// Why the mission did not complete, empty if it did.
    pub failures: Vec<String>,
    pub drones: u8,
    pub phase_first_reached_s: BTreeMap<Phase, f64>,
    pub formation_rms_by_phase_m: BTreeMap<Phase, f64>,
    pub max_load_lift_m: f64,
    pub max_load_height_m: f64,
    pub circle_laps: f64,
    pub load_set_down: bool,
    /// Load estimates scored (lifted phases) and received in all.
    pub load_estimate_samples: usize,
    pub load_estimates_received: usize,
    pub timed_out: bool,
    pub faults: Vec<FaultRecord>,
    pub drone_summaries: Vec<DroneSummary>,
    pub daemons: Vec<DaemonSummary>,
    pub ulogs: Vec<String>,
    pub trajectory: TrajectorySummary,
    /// `emulated` or `px4-sitl`.
    pub autopilot: &'static str,
    /// The autopilot link (`mavlink`) and the ground operator (`scripted`).
    pub link: &'static str,
    pub operator: &'static str,
    /// Simulated seconds per wall second (1 against the emulator, which flies in real time).
    pub speedup: f64,
    /// With PX4 SITL: its processes, their CPU and logs, and the world's CPU.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub px4: Option<super::px4::Px4Summary>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrajectorySummary {
    pub kind: &'static str,
    pub radius_m: f64,
    pub speed_m_s: f64,
    pub laps: f64,
    pub takeoff_height_m: f64,
    pub tension_rate_m_s: f64,
}

/// `v` to `digits` decimals, as the summary shows figures.
pub fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

pub fn summary(f: &Flight, out: &Path) -> Summary {
    let rec = &f.recorder;
    let last = rec.truth.last().map(|(_, t)| t);
    let mut failures = Vec::new();
    let killed: Vec<u8> = f
        .faults
        .iter()
        .filter(|r| r.fault.kind == super::fault::FaultKind::KillDaemon && r.struck_at_s.is_some())
        .map(|r| r.fault.drone)
        .collect();
    let drone_summaries: Vec<DroneSummary> = (1..=f.plan.drones)
        .map(|d| {
            let t = last.and_then(|t| t.drones.iter().find(|x| x.vehicle == d));
            DroneSummary {
                drone: d,
                phases: rec.phases[usize::from(d - 1)].clone(),
                all_phases_in_order: rec.reached_in_order(d, &record::MISSION_ORDER),
                landed: t.is_some_and(|t| t.landed),
                disarmed: t.is_some_and(|t| !t.armed),
                formation_rms_m: rec.formation_rms_m(Some(d), None),
                load_estimate_rms_m: rec.estimate_rms(Some(d)).0,
            }
        })
        .collect();
    for d in &drone_summaries {
        if !d.all_phases_in_order {
            failures.push(format!("drone {} did not reach every mission phase in order", d.drone));
        }
        if !(d.landed && d.disarmed) {
            failures.push(format!("drone {} is not landed and disarmed", d.drone));
        }
    }
    for d in &killed {
        failures.push(format!("drone {d}'s daemon was killed"));
    }
    let lift = rec.max_load_lift_m();
    if lift < MIN_LIFT_M {
        failures.push(format!("load lifted {lift:.2} m, less than {MIN_LIFT_M} m"));
    }
    let laps = rec.circle_laps(f.plan.circle_radius_m);
    if laps < 0.9 * f.plan.laps {
        failures.push(format!("load flew {laps:.2} laps of {}", f.plan.laps));
    }
    let load_set_down = rec
        .load_heights()
        .next_back()
        .is_some_and(|h| h.lift_m.abs() < SET_DOWN_TOLERANCE_M);
    if !load_set_down {
        failures.push("the load is not back on the ground".into());
    }
    if f.timed_out {
        failures.push("timed out".into());
    }
    let max_height = rec.load_heights().map(|h| h.height_m).fold(f64::NEG_INFINITY, f64::max);
    let (est_m, est_deg, est_n) = rec.estimate_rms(None);
    let mut by_phase = BTreeMap::new();
    for p in Phase::ALL.into_iter().filter(|p| record::scored(*p)) {
        if let Some(v) = rec.formation_rms_m(None, Some(p)) {
            by_phase.insert(p, round(v, 4));
        }
    }
    let daemons = f
        .usage
        .iter()
        .enumerate()
        .map(|(k, u)| DaemonSummary {
            drone: (k + 1) as u8,
            usage: *u,
            exit_code: f.daemon_exits.get(k).copied().flatten(),
            killed_by_demo: killed.contains(&((k + 1) as u8)),
        })
        .collect();
    let ulogs = f
        .logs
        .iter()
        .map(|p| p.strip_prefix(out).unwrap_or(p).display().to_string())
        .collect();
    let phases_in_order = rec.phases_in_order();
    Summary {
        completed: failures.is_empty(),
        phases: phases_in_order.iter().map(|(p, _)| *p).collect(),
        duration_s: round(f.duration_s, 2),
        formation_rms_m: rec.formation_rms_m(None, None).map(|v| round(v, 4)),
        load_estimate_rms_m: est_m.map(|v| round(v, 4)),
        load_estimate_rms_deg: est_deg.map(|v| round(v, 3)),
        failures,
        drones: f.plan.drones,
        phase_first_reached_s: phases_in_order.iter().map(|(p, t)| (*p, round(*t, 2))).collect(),
        formation_rms_by_phase_m: by_phase,
        max_load_lift_m: round(lift, 3),
        max_load_height_m: round(max_height, 3),
        circle_laps: round(laps, 3),
        load_set_down,
        load_estimate_samples: est_n,
        load_estimates_received: rec.estimates.len(),
        timed_out: f.timed_out,
        faults: f.faults.clone(),
        drone_summaries,
        daemons,
        ulogs,
        trajectory: TrajectorySummary {
            kind: "circle",
            radius_m: f.plan.circle_radius_m,
            speed_m_s: f.plan.circle_speed_m_s,
            laps: f.plan.laps,
            takeoff_height_m: f.plan.takeoff_height_m,
            tension_rate_m_s: f.plan.tension_rate_m_s,
        },
        autopilot: f.autopilot,
        link: "mavlink",
        operator: "scripted",
        speedup: f.px4.as_ref().map_or(1.0, |p| p.speedup),
        px4: f.px4.clone(),
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".to_string(), |v| format!("{v:.digits$}"))
}

pub fn markdown(f: &Flight, s: &Summary, plots: &[String]) -> String {
    let mut md = String::new();
    // `writeln!` into a String cannot fail.
    let _ = writeln!(md, "# slung-hil demo\n");
    let _ = writeln!(
        md,
        "**{}** in {:.1} s: {} drones, circle of {} m at {} m/s ({} lap), load lifted {:.2} m.\n",
        if s.completed {
            "Mission completed"
        } else {
            "Mission NOT completed"
        },
        s.duration_s,
        s.drones,
        f.plan.circle_radius_m,
        f.plan.circle_speed_m_s,
        f.plan.laps,
        s.max_load_lift_m
    );
    for why in &s.failures {
        let _ = writeln!(md, "- {why}");
    }
    if !s.failures.is_empty() {
        md.push('\n');
    }
    let _ = writeln!(md, "| figure | value |\n|---|---|");
    let _ = writeln!(
        md,
        "| formation RMS (Hover, Mission, Lowering) | {} m |",
        opt(s.formation_rms_m, 3)
    );
    for (p, v) in &s.formation_rms_by_phase_m {
        let _ = writeln!(md, "| formation RMS in {p} | {v:.3} m |");
    }
    let _ = writeln!(
        md,
        "| load estimate RMS | {} m, {} deg |",
        opt(s.load_estimate_rms_m, 3),
        opt(s.load_estimate_rms_deg, 2)
    );
    let _ = writeln!(md, "| max load height | {:.2} m |", s.max_load_height_m);
    let _ = writeln!(md, "| circle laps flown by the load | {:.2} |", s.circle_laps);
    let _ = writeln!(md, "| load set down | {} |", s.load_set_down);
    let _ = writeln!(md, "\n## Phases\n\n| phase | first reached |\n|---|---|");
    for (p, t) in &s.phase_first_reached_s {
        let _ = writeln!(md, "| {p} | {t:.1} s |");
    }
    if !s.faults.is_empty() {
        let _ = writeln!(
            md,
            "\n## Faults\n\n| fault | drone | struck | ended |\n|---|---|---|---|"
        );
        for r in &s.faults {
            let _ = writeln!(
                md,
                "| {:?} after {} + {} s | {} | {} | {} |",
                r.fault.kind,
                r.fault.after_phase,
                r.fault.delay_s,
                r.fault.drone,
                opt(r.struck_at_s, 1),
                opt(r.ended_at_s, 1)
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Daemons\n\n| drone | CPU % of a core | max RSS MB | of it, its own (anonymous) MB | exit |\n|---|---|---|---|---|"
    );
    for d in &s.daemons {
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.1} | {:.1} | {} |",
            d.drone,
            d.usage.cpu_percent,
            d.usage.max_rss_mb,
            d.usage.max_rss_anon_mb,
            if d.killed_by_demo {
                "killed (fault)".to_string()
            } else {
                d.exit_code.map_or("signal".to_string(), |c| c.to_string())
            }
        );
    }
    if let Some(p) = &s.px4 {
        let _ = writeln!(
            md,
            "\n## PX4 SITL\n\nPX4 v1.15.4 ({}) flew the world through its simulator interface in lockstep: \
             {:.1} simulated s in {:.1} s ({:.2}x real time); the world took {:.1} % of a core.\n",
            p.runtime, p.sim_s, p.wall_s, p.speedup, p.world_cpu_percent
        );
        let _ = writeln!(
            md,
            "| instance | CPU % of a core | flight log | console |\n|---|---|---|---|"
        );
        for i in &p.instances {
            let _ = writeln!(
                md,
                "| {} | {:.1} | {} | `{}` |",
                i.instance,
                i.cpu_percent,
                i.ulog.as_deref().map_or("none".to_string(), |l| format!("`{l}`")),
                i.console
            );
        }
    }
    if !plots.is_empty() {
        let _ = writeln!(md, "\n## Plots\n");
        for p in plots {
            let _ = writeln!(md, "![{p}]({p})\n");
        }
    }
    if !s.ulogs.is_empty() {
        let _ = writeln!(md, "## Flight logs\n");
        for l in &s.ulogs {
            let _ = writeln!(md, "- `{l}`");
        }
    }
    md
}
