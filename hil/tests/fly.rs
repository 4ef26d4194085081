//! `slung-hil fly`: the lockstep closed loop of cores, emulated autopilots and world flies the
//! whole mission, logs what a field flight logs (and the truth only when asked), and gives the
//! same log for the same seed.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use slung_proto::ulog::file::UlogFile;

/// A short mission with chain cables, noisy sensors, a load IMU, wind and latency.
const SCENARIO: &str = r#"
[mission]
drones = 3
trajectory = "circle"
radius_m = 1.0
speed_m_s = 1.0
duration_s = 8.0

[world]
cable = "chain"
cable_length_m = 2.19
cable_links = 15
load_mass_kg = 1.62
formation_radius_m = 1.0

[effects]
cable_linear_density_kg_m = 0.01
wind_ned_m_s = [0.5, 0.0, 0.0]
gust_std_m_s = 0.2

[sensors]
position_noise_m = 0.01
pixel_noise_px = 0.5
measurement_latency_s = 0.03
load_imu = true
mocap_noise_m = 0.002
"#;

fn scenario(dir: &Path) -> PathBuf {
    let path = dir.join("scenario.toml");
    std::fs::write(&path, SCENARIO).unwrap();
    path
}

/// Flies; returns the printed summary and whether it exited 0.
fn fly(scenario: &Path, out: &Path, extra: &[&str]) -> (Value, bool) {
    let output = Command::new(env!("CARGO_BIN_EXE_slung-hil"))
        .arg("fly")
        .arg("--scenario")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("slung-hil runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let summary = serde_json::from_str(&stdout).unwrap_or_else(|e| {
        panic!(
            "fly printed no JSON summary ({e}):\n{stdout}\n{}",
            String::from_utf8_lossy(&output.stderr)
        )
    });
    (summary, output.status.success())
}

fn instances(log: &UlogFile, topic: &str) -> Vec<u8> {
    log.datasets
        .iter()
        .filter(|d| d.name == topic && !d.is_empty())
        .map(|d| d.multi_id)
        .collect()
}

#[test]
fn a_lockstep_flight_flies_the_mission_and_logs_what_a_field_flight_logs() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let out = dir.path().join("flight.ulg");
    let (summary, ok) = fly(&scenario, &out, &["--seed", "7"]);
    assert!(ok, "{summary:#}");
    assert_eq!(summary["completed"], true, "{summary:#}");
    let phases: Vec<&str> = summary["phases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    for p in ["Tensioning", "Hover", "Mission", "Lowering", "Landing"] {
        assert!(phases.contains(&p), "{p} never reached: {phases:?}");
    }
    assert!(summary["max_load_lift_m"].as_f64().unwrap() > 1.0, "{summary:#}");
    assert!(summary["formation_rms_m"].as_f64().unwrap() < 0.3, "{summary:#}");
    assert!(summary["load_estimate_rms_m"].as_f64().unwrap() < 0.2, "{summary:#}");
    assert!(summary["realtime_factor"].as_f64().unwrap() > 1.0, "{summary:#}");
    assert_eq!(summary["seed"], 7);

    let log = UlogFile::open(&out).unwrap_or_else(|e| panic!("{e}"));
    for topic in [
        "vehicle_odometry",
        "trajectory_setpoint",
        "vehicle_command",
        "flight_phase",
        "peer_status",
        "marker_observation",
        "load_pose_estimate",
        "core_step",
    ] {
        assert_eq!(instances(&log, topic), [0, 1, 2], "{topic}: one instance per drone");
    }
    for topic in ["vehicle_mocap_odometry", "sensor_combined"] {
        assert_eq!(instances(&log, topic), [0], "{topic}");
    }
    // Each drone tells its peers its whole attitude (their estimators place its markers with it),
    // the autopilot's.
    for drone in 0..3u8 {
        let last = |topic: &str| -> [f64; 4] {
            let d = log.dataset(topic, drone).unwrap();
            let q = |k: usize| d.column(&format!("q[{k}]")).unwrap().to_f64_vec();
            let (w, x, y, z) = (q(0), q(1), q(2), q(3));
            let n = w.len() - 1;
            [w[n], x[n], y[n], z[n]]
        };
        let (sent, own) = (last("peer_status"), last("vehicle_odometry"));
        let dot: f64 = sent.iter().zip(&own).map(|(a, b)| a * b).sum();
        assert!(
            dot.abs() > 0.999,
            "drone {}: PeerStatus q {sent:?}, attitude {own:?}",
            drone + 1
        );
    }
    // The load's sensors at their rates, over the whole flight.
    let duration_s = summary["duration_s"].as_f64().unwrap();
    let imu = log.dataset("sensor_combined", 0).unwrap().len() as f64;
    assert!(imu / duration_s > 100.0, "load IMU at {} Hz", imu / duration_s);
    // Without --with-truth: neither the world's states nor the scenario (it names the effects).
    for topic in [
        "load_groundtruth_odometry",
        "vehicle_local_position_groundtruth",
        "vehicle_attitude_groundtruth",
        "cable_state",
    ] {
        assert!(instances(&log, topic).is_empty(), "{topic} logged without --with-truth");
    }
    assert!(!log.info.contains_key("fly_scenario"));
    assert_eq!(
        summary["log_bytes"].as_u64(),
        Some(std::fs::metadata(&out).unwrap().len())
    );
}

#[test]
fn a_seed_gives_the_same_log_and_truth_goes_in_only_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let path = |name: &str| dir.path().join(name);
    let (a, _) = fly(&scenario, &path("a.ulg"), &["--seed", "3"]);
    let (_, _) = fly(&scenario, &path("b.ulg"), &["--seed", "3"]);
    let (_, _) = fly(&scenario, &path("c.ulg"), &["--seed", "4"]);
    let read = |name: &str| std::fs::read(path(name)).unwrap();
    assert!(read("a.ulg") == read("b.ulg"), "the same seed flew differently");
    assert!(read("a.ulg") != read("c.ulg"), "another seed flew the same");

    let (t, ok) = fly(&scenario, &path("t.ulg"), &["--seed", "3", "--with-truth"]);
    assert!(ok, "{t:#}");
    assert_eq!(t["with_truth"], true);
    // The truth only adds to the log: the flight itself is the same.
    assert_eq!(t["core_steps"], a["core_steps"]);
    let log = UlogFile::open(path("t.ulg")).unwrap();
    assert_eq!(instances(&log, "load_groundtruth_odometry"), [0]);
    assert_eq!(instances(&log, "vehicle_local_position_groundtruth"), [0, 1, 2]);
    assert_eq!(instances(&log, "vehicle_attitude_groundtruth"), [0, 1, 2]);
    assert_eq!(instances(&log, "cable_state"), [0]);
    assert!(log.info.contains_key("fly_scenario"));
    let tension = log.dataset("cable_state", 0).unwrap().column("tension_n[0]").unwrap();
    let max = tension.to_f64_vec().into_iter().fold(0.0f64, f64::max);
    // Each of three cables carries about a third of the load's weight (and more when it swings).
    assert!(max > 1.62 * 9.81 / 3.0 * 0.9, "max tension {max} N");
}

#[test]
fn bad_scenarios_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let out = dir.path().join("x.ulg");
    // What fly says about a scenario it refuses.
    let refused = |text: &str| {
        std::fs::write(&bad, text).unwrap();
        let output = Command::new(env!("CARGO_BIN_EXE_slung-hil"))
            .args(["fly", "--scenario"])
            .arg(&bad)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!output.status.success(), "{text} was flown");
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    let stderr = refused("[world]\ncable = \"rope\"\n");
    assert!(stderr.contains("bad.toml") && stderr.contains("cable"), "{stderr}");
    let stderr = refused("[world]\nstart = \"hover\"\n");
    assert!(stderr.contains("world.start"), "{stderr}");
    let stderr = refused("[mission]\ntrajectory = \"hover\"\nradius_m = 0.0\n");
    assert!(stderr.contains("mission.radius_m"), "{stderr}");
    assert!(!out.exists(), "nothing written for a refused scenario");
}

#[test]
fn the_diagnosis_reads_a_fly_log_with_the_rig_the_drones_were_configured_with() {
    use slung_hil::diagnose::flight::Flight;
    let dir = tempfile::tempdir().unwrap();
    // Effects that change the rig: the drones must not be told them, nor the diagnosis.
    let with_errors = SCENARIO.replace(
        "[effects]\n",
        "[effects]\ncable_length_error_m = 0.1\nload_mass_error_kg = 0.2\nattachment_offset_m = 0.05\n",
    );
    let scenario = dir.path().join("errors.toml");
    std::fs::write(&scenario, with_errors).unwrap();
    let out = dir.path().join("errors.ulg");
    let (summary, ok) = fly(&scenario, &out, &["--with-truth"]);
    assert!(ok, "{summary:#}");
    let log = UlogFile::open(&out).unwrap();
    let flight = Flight::from_ulog(&log, "errors.ulg".into()).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(flight.drones(), 3);
    let duration_s = summary["duration_s"].as_f64().unwrap();
    assert!(
        (flight.len() as f64 - duration_s * 10.0).abs() < 20.0,
        "{} samples at 10 Hz",
        flight.len()
    );
    let rig = flight.nominal.expect("a fly log says its rig");
    assert_eq!(rig.cable_length_m, f64::from(2.19f32));
    assert_eq!(rig.load_mass_kg, f64::from(1.62f32));
    assert_eq!(rig.attachment_offset_m, 0.0);
    // The thesis box, recovered from the configured inertia.
    for (side, want) in rig.load_size_m.iter().zip([0.3, 0.3, 0.2]) {
        assert!((side - want).abs() < 1e-3, "{:?}", rig.load_size_m);
    }
    // Lifted: the load's track comes from its motion capture, the drones' from their telemetry.
    let lift = flight
        .load_pos
        .iter()
        .map(|p| flight.ground_z_m - p.z)
        .fold(0.0, f64::max);
    assert!(lift > 1.0, "lift {lift} m");
    assert!(flight.phase.contains(&"Mission") && flight.phase.contains(&"Lowering"));
}
