//! Real PX4 v1.15.4 SITL (from `../shared/px4`) flying our world: the whole demo mission with
//! three PX4 processes in lockstep at twice real time, judged from its `summary.json`.

use std::io::Read;
use std::process::Command;
use std::time::Instant;

use serde_json::Value;

/// The phases in the order some drone first reached them.
const MISSION: [&str; 8] = [
    "Setup",
    "Arming",
    "TakeoffPreTension",
    "Tensioning",
    "Hover",
    "Mission",
    "Lowering",
    "Landing",
];

#[test]
fn the_mission_flies_on_three_px4_sitl_processes_at_twice_real_time() {
    let out = tempfile::tempdir().unwrap();
    let started = Instant::now();
    let status = Command::new(env!("CARGO_BIN_EXE_slung-hil"))
        .args([
            "demo",
            "--autopilot",
            "px4-sitl",
            "--speed-factor",
            "2",
            "--timeout",
            "200",
            "--out",
        ])
        .arg(out.path())
        .status()
        .expect("slung-hil runs");
    let wall_s = started.elapsed().as_secs_f64();
    let text = std::fs::read_to_string(out.path().join("summary.json")).expect("the demo writes summary.json");
    let s: Value = serde_json::from_str(&text).unwrap();
    assert!(status.success(), "{}", s["failures"]);
    assert_eq!(s["completed"], true);
    assert_eq!(s["autopilot"], "px4-sitl");
    let phases: Vec<&str> = s["phases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    assert_eq!(phases, MISSION);
    for d in s["drone_summaries"].as_array().unwrap() {
        assert_eq!(d["all_phases_in_order"], true, "{d}");
    }
    let formation = s["formation_rms_m"].as_f64().unwrap();
    let estimate = s["load_estimate_rms_m"].as_f64().unwrap();
    assert!(formation <= 0.15, "formation RMS {formation} m");
    assert!(estimate <= 0.05, "load estimate RMS {estimate} m");
    let px4 = &s["px4"];
    assert!(px4["speedup"].as_f64().unwrap() > 1.5, "{px4}");
    assert!(
        wall_s < 0.8 * s["duration_s"].as_f64().unwrap(),
        "{wall_s} s wall for {}",
        s["duration_s"]
    );
    for i in px4["instances"].as_array().unwrap() {
        assert_eq!(i["exit_code"], 0, "PX4 shut down cleanly: {i}");
        let ulog = out.path().join(i["ulog"].as_str().expect("PX4 wrote a flight log"));
        let mut magic = [0u8; 7];
        std::fs::File::open(&ulog).unwrap().read_exact(&mut magic).unwrap();
        assert_eq!(&magic, b"ULog\x01\x12\x35", "{}", ulog.display());
    }
}
