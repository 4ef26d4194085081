//! End-to-end: `slung-hil demo` with three emulated Pixhawks on pseudo-terminals and three daemon
//! processes, the whole mission and the failure cases, judged from its `summary.json`.
//!
//! The flights run in real time and use about a tenth of a core each (their own free ports, their
//! own output folders), so they fly side by side as the test harness schedules them.
//! The whole mission flies as the README's command does; the failure cases tension and lower at
//! 0.25 m/s instead of the design's 0.05 m/s to stay short.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

/// What the failure cases add: faster tensioning and lowering.
const QUICK: &str = "--tension-rate=0.25";

/// The mission's phases, in order, as the summary names them.
const MISSION: [&str; 9] = [
    "Setup",
    "Arming",
    "TakeoffPreTension",
    "Tensioning",
    "Hover",
    "Mission",
    "Hover",
    "Lowering",
    "Landing",
];

/// Flies the demo with `extra` arguments; returns its summary and whether it exited 0.
fn fly(out: &Path, extra: &[&str]) -> (Value, bool) {
    let status = Command::new(env!("CARGO_BIN_EXE_slung-hil"))
        .args(["demo", "--out"])
        .arg(out)
        .args(["--timeout", "150"])
        .args(extra)
        .status()
        .expect("slung-hil runs");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("the demo writes summary.json");
    (
        serde_json::from_str(&text).expect("summary.json is JSON"),
        status.success(),
    )
}

/// Determinism: the firmware core re-run on each daemon's flight log returns the outputs that
/// daemon logged, byte for byte, step for step (a killed daemon's log up to its last sync).
fn every_log_replays_identically(out: &Path, summary: &Value) {
    let ulogs = summary["ulogs"].as_array().expect("ulogs");
    assert_eq!(ulogs.len(), 3);
    for ulog in ulogs {
        let path = out.join(ulog.as_str().expect("path"));
        let d = slung_hil::replay::rerun::rerun_file(&path, &mut |_| {})
            .expect("the log re-runs")
            .differences;
        // About 75 steps a second (odometry and peers' status); the killed daemon flies ~13 s.
        assert!(
            d.core_steps.unwrap_or(0) > 500,
            "{}: {:?} steps",
            path.display(),
            d.core_steps
        );
        let setpoints = &d.channels["trajectory_setpoint"];
        assert!(setpoints.logged > 100, "{}: {setpoints:?}", path.display());
        for (topic, c) in &d.channels {
            assert!(
                c.all_identical() && c.identical == c.logged && c.replayed == c.logged,
                "{}: {topic} {c:?}",
                path.display()
            );
        }
    }
}

fn drone(summary: &Value, id: u64) -> &Value {
    summary["drone_summaries"]
        .as_array()
        .expect("drone_summaries")
        .iter()
        .find(|d| d["drone"] == id)
        .expect("every drone has a summary")
}

/// A drone's phases in the order entered.
fn phases(summary: &Value, id: u64) -> Vec<String> {
    drone(summary, id)["phases"]
        .as_array()
        .expect("phases")
        .iter()
        .map(|p| p["phase"].as_str().expect("phase name").to_string())
        .collect()
}

/// `want` appears in `seen` in order (other phases may come between).
fn in_order(seen: &[String], want: &[&str]) -> bool {
    let mut rest = seen.iter();
    want.iter().all(|w| rest.any(|s| s == w))
}

fn landed_and_disarmed(summary: &Value, id: u64) -> bool {
    let d = drone(summary, id);
    d["landed"] == true && d["disarmed"] == true
}

#[test]
fn three_drones_fly_the_whole_mission() {
    let dir = tempfile::tempdir().unwrap();
    let (s, ok) = fly(dir.path(), &[]);
    assert!(ok && s["completed"] == true, "failures: {}", s["failures"]);
    for id in 1..=3 {
        let seen = phases(&s, id);
        assert!(seen.starts_with(&MISSION.map(String::from)), "drone {id}: {seen:?}");
        assert!(landed_and_disarmed(&s, id), "drone {id}");
    }
    assert!(
        s["max_load_lift_m"].as_f64().unwrap() >= 1.0,
        "lift {}",
        s["max_load_lift_m"]
    );
    assert!(s["circle_laps"].as_f64().unwrap() >= 0.95, "laps {}", s["circle_laps"]);
    assert!(s["load_set_down"] == true);
    let rms = s["formation_rms_m"].as_f64().unwrap();
    assert!(rms <= 0.15, "formation RMS {rms} m");
    for plot in ["tracks_top.png", "heights.png", "phases.png", "estimate.png"] {
        assert!(dir.path().join(plot).is_file(), "{plot}");
    }
    // Each daemon's flight log holds the telemetry its core took: ODOMETRY, and LOCAL_POSITION_NED
    // and ATTITUDE_QUATERNION, which the daemon stops on connection, at most for that first moment.
    let ulogs = s["ulogs"].as_array().expect("ulogs");
    assert_eq!(ulogs.len(), 3);
    for ulog in ulogs {
        let path = dir.path().join(ulog.as_str().expect("path"));
        let file = slung_proto::ulog::file::UlogFile::open(&path).expect("the daemon's ULog reads");
        let count = |topic: &str| {
            file.datasets
                .iter()
                .filter(|d| d.name == topic)
                .map(|d| d.len())
                .sum::<usize>()
        };
        for topic in ["vehicle_odometry", "trajectory_setpoint"] {
            assert!(count(topic) > 1000, "{}: {topic} {}", path.display(), count(topic));
        }
        assert!(count("vehicle_status") > 30, "{}: vehicle_status", path.display());
        for topic in ["vehicle_local_position", "vehicle_attitude"] {
            assert!(count(topic) < 10, "{}: {topic} {}", path.display(), count(topic));
        }
        // What the daemon only logs, taken at its next step: the ground station's 10 Hz motion
        // capture of the load, and every drone's phases (its own and both peers').
        let mocap = count("vehicle_mocap_odometry");
        assert!(mocap > 300, "{}: vehicle_mocap_odometry {mocap}", path.display());
        let phase_instances: Vec<u8> = file
            .datasets
            .iter()
            .filter(|d| d.name == "flight_phase" && !d.is_empty())
            .map(|d| d.multi_id)
            .collect();
        assert_eq!(
            phase_instances.len(),
            3,
            "{}: flight_phase {phase_instances:?}",
            path.display()
        );
    }
    every_log_replays_identically(dir.path(), &s);
    // The same through the command line, as the contract's JSON.
    let ulog = dir.path().join(ulogs[0].as_str().expect("path"));
    let out = Command::new(env!("CARGO_BIN_EXE_slung-hil"))
        .arg("replay")
        .arg(&ulog)
        .arg("--json")
        .output()
        .expect("slung-hil replay runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&out.stdout).expect("replay --json prints JSON");
    assert_eq!(json["format"], "ulog");
    let setpoints = &json["differences"]["channels"]["trajectory_setpoint"];
    assert!(setpoints["logged"].as_u64().unwrap_or(0) > 1000, "{json}");
    assert_eq!(setpoints["identical"], setpoints["logged"], "{json}");
    assert!(setpoints["first_mismatch_us"].is_null(), "{json}");
    // The ground station streams the load's motion capture, so the log holds truth: the re-run
    // estimation is scored against it, and agrees with the demo's own scoring from the world.
    let estimator = &json["estimator"];
    let (ours, demo) = (
        estimator["pos_rms_m"].as_f64().expect("estimator.pos_rms_m"),
        s["load_estimate_rms_m"].as_f64().expect("load_estimate_rms_m"),
    );
    assert!(estimator["samples"].as_u64().unwrap_or(0) > 200, "{estimator}");
    assert!(
        ours < 0.15 && (ours - demo).abs() < 0.05,
        "replay {ours} m, demo {demo} m"
    );
    assert!(
        estimator["att_rms_deg"].as_f64().is_some_and(|d| d < 10.0),
        "{estimator}"
    );
}

#[test]
fn a_killed_daemon_holds_the_others_then_they_lower_and_land() {
    let dir = tempfile::tempdir().unwrap();
    let (s, ok) = fly(dir.path(), &[QUICK, "--fault", "kill-daemon:2@mission+3s"]);
    // Drone 2 is left hovering under its autopilot's failsafe: the mission is not complete.
    assert!(!ok && s["completed"] == false);
    for id in [1, 3] {
        let seen = phases(&s, id);
        assert!(
            in_order(&seen, &["Mission", "Hold", "Lowering", "Landing"]),
            "drone {id}: {seen:?}"
        );
        assert!(landed_and_disarmed(&s, id), "drone {id}");
    }
    every_log_replays_identically(dir.path(), &s);
}

/// Flies with `fault` struck mid-mission: every drone holds, then the mission resumes, the load is
/// set down and every drone lands. (How much of the lap the load itself flew is not judged: while
/// one drone is out of the formation the others drag the load off the circle.)
fn holds_then_resumes(fault: &str) {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = fly(dir.path(), &[QUICK, "--fault", fault]);
    assert!(
        s["load_set_down"] == true && s["timed_out"] == false,
        "failures: {}",
        s["failures"]
    );
    for id in 1..=3 {
        let seen = phases(&s, id);
        assert!(
            in_order(&seen, &["Mission", "Hold", "Mission", "Hover", "Lowering", "Landing"]),
            "drone {id}: {seen:?}"
        );
        assert!(landed_and_disarmed(&s, id), "drone {id}");
    }
    every_log_replays_identically(dir.path(), &s);
}

#[test]
fn a_two_second_autopilot_link_cut_holds_then_the_mission_resumes() {
    holds_then_resumes("cut-link:1@mission+3s:2s");
}

#[test]
fn an_rc_override_holds_then_the_mission_resumes() {
    holds_then_resumes("rc:3@mission+3s:2s");
}
