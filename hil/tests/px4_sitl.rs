//! Real PX4 v1.15.4 SITL (from `../shared/px4`) flying our world: the whole demo mission with
//! three PX4 processes in lockstep at twice real time, judged from its `summary.json`, and an
//! interrupted one, which must leave no PX4 behind.

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;

/// Both tests start PX4 instances 0-2, whose ports are fixed: one at a time.
static PX4_PORTS: Mutex<()> = Mutex::new(());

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
    let _ports = PX4_PORTS.lock().unwrap_or_else(|p| p.into_inner());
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

#[test]
fn ctrl_c_stops_every_px4_it_started() {
    let _ports = PX4_PORTS.lock().unwrap_or_else(|p| p.into_inner());
    let out = tempfile::tempdir().unwrap();
    let mut demo = Command::new(env!("CARGO_BIN_EXE_slung-hil"))
        .args(["demo", "--autopilot", "px4-sitl", "--speed-factor", "2", "--out"])
        .arg(out.path())
        .stderr(Stdio::piped())
        .spawn()
        .expect("slung-hil runs");
    let mut pids = Vec::new();
    let mut lines = BufReader::new(demo.stderr.take().unwrap()).lines();
    while pids.len() < 3 {
        let line = lines.next().expect("the demo names its PX4 processes").unwrap();
        if let Some(rest) = line.split(": pid ").nth(1) {
            pids.push(rest.split(',').next().unwrap().parse::<i32>().unwrap());
        }
    }
    // Mid-flight (the drones are arming or climbing by now).
    std::thread::sleep(Duration::from_secs(8));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(demo.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let drain = std::thread::spawn(move || lines.count());
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = demo.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "the demo did not stop on SIGINT");
        std::thread::sleep(Duration::from_millis(100));
    };
    drain.join().unwrap();
    assert!(!status.success(), "an interrupted mission is not completed");
    for pid in pids {
        // The runtime's folder is gone by now: a survivor's exe reads `.../bin/px4 (deleted)`.
        let exe = std::fs::read_link(format!("/proc/{pid}/exe"));
        assert!(
            exe.as_ref().is_err_and(|e| e.kind() == std::io::ErrorKind::NotFound)
                || exe.as_ref().is_ok_and(|p| !p.to_string_lossy().contains("bin/px4")),
            "PX4 pid {pid} still runs: {exe:?}"
        );
    }
}
