//! `slung-sim serve` as a process: the vehicle lines, the pty symlinks, the lockstep control
//! lines, SIGTERM, and clear errors for a bad `--world`; `slung-sim bench --case`.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_slung-sim"))
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("slung-px4-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn serve_prints_one_line_per_vehicle_links_ptys_and_steps_in_lockstep() {
    let dir = temp_dir("lockstep");
    let mut child = sim()
        .args(["serve", "--drones", "3", "--lockstep", "--pty-dir"])
        .arg(&dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    for i in 1..=3u64 {
        let v: serde_json::Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
        assert_eq!((v["vehicle"].as_u64(), v["sysid"].as_u64()), (Some(i), Some(i)));
        let link = v["link"].as_str().unwrap();
        assert!(link.starts_with("/dev/pts/"), "{link}");
        assert_eq!(
            std::fs::read_link(dir.join(format!("vehicle{i}"))).unwrap().to_str(),
            Some(link)
        );
    }
    writeln!(stdin, "step 0.5").unwrap();
    assert_eq!(lines.next().unwrap().unwrap(), "ok 500000");
    // Disarmed, PX4 takes any mode: OFFBOARD needs no setpoint stream until arming.
    writeln!(stdin, "rc 2 offboard").unwrap();
    assert_eq!(lines.next().unwrap().unwrap(), "ok changed");
    writeln!(stdin, "rc 2 offboard").unwrap();
    assert_eq!(lines.next().unwrap().unwrap(), "ok unchanged");
    writeln!(stdin, "rc 9 posctl").unwrap();
    assert!(lines.next().unwrap().unwrap().starts_with("error rc"));
    writeln!(stdin, "time").unwrap();
    assert_eq!(lines.next().unwrap().unwrap(), "time 500000");
    drop(stdin);
    assert!(child.wait().unwrap().success());
    assert!(!dir.join("vehicle1").exists(), "symlinks are removed on exit");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn serve_stops_on_sigterm() {
    let mut child = sim()
        .args(["serve", "--drones", "1", "--udp", "47100"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let v: serde_json::Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert!(v["link"].as_str().unwrap().ends_with("->127.0.0.1:47100"), "{v}");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    assert!(child.wait().unwrap().success());
}

#[test]
fn bad_world_file_is_a_clear_error() {
    let dir = temp_dir("badworld");
    let path = dir.join("world.toml");
    std::fs::write(&path, "[world]\ncable_length_m = \"long\"\n").unwrap();
    let out = sim()
        .args(["serve", "--drones", "1", "--udp", "47200", "--world"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("world.toml") && err.contains("cable_length_m"), "{err}");
    let out = sim().args(["serve", "--drones", "1"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--pty-dir DIR or --udp PORT"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bench_runs_the_chosen_case_and_names_the_cases_when_none_matches() {
    let out = sim()
        .args(["bench", "--json", "--case", "taut, 500 Hz (step limit)"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cases = v["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 1);
    assert_eq!(cases[0]["name"], "3 drones, taut, 500 Hz (step limit)");
    assert_eq!(
        (cases[0]["dt_s"].as_f64(), cases[0]["sim_s"].as_f64()),
        (Some(0.002), Some(60.0))
    );

    let out = sim().args(["bench", "--case", "no such case"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("\"no such case\" matches no case") && err.contains("3 drones, taut, 1 kHz"),
        "{err}"
    );
}

#[test]
fn bench_output_cut_short_by_its_reader_is_no_panic() {
    // As `slung-sim bench | head -1` does: read one line, then close the pipe.
    let mut child = sim()
        .args(["bench", "--case", "taut"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert!(lines.next().unwrap().unwrap().contains("taut"));
    drop(lines);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
}
