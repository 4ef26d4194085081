//! The conformance suite (`tests/conformance/run.py`) against real PX4 v1.15.4 SITL with its SIH
//! physics and against the emulator, side by side: every check must give PX4's result on both. A
//! check PX4 itself fails is a wrong check; one the emulator fails is a difference to fix.
//!
//! PX4 runs as instance 5 (onboard link 127.0.0.1:14545) at PX4_SIM_SPEED_FACTOR 2, the emulator
//! on UDP 14645; other tests use PX4 instances 0-3 and their ports meanwhile.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python with the pinned reference clients (pymavlink, MAVSDK): `.ci/run` makes `.venv/`
/// and exports `SLUNG_PYTHON`.
fn reference_python() -> PathBuf {
    let path = std::env::var_os("SLUNG_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        path.exists(),
        "reference Python not found at {}: run .ci/run once (it creates .venv/ with the pinned tools)",
        path.display()
    );
    path
}

/// Each runner stops its target by itself well before this; past it the runner is stopped.
const RUNNER_TIMEOUT: Duration = Duration::from_secs(200);

struct Runner {
    target: &'static str,
    child: Child,
    json: PathBuf,
}

fn start(target: &'static str, dir: &Path, extra: &[&str]) -> Runner {
    let json = dir.join(format!("{target}.json"));
    let child = Command::new(reference_python())
        .arg(workspace_root().join("tests/conformance/run.py"))
        .args(["--target", target, "--json"])
        .arg(&json)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the reference Python starts");
    Runner { target, child, json }
}

/// Waits for the runner; past the deadline asks it to stop (SIGTERM: it stops its target), then
/// kills it. Returns its result file, or panics with its output.
fn finish(mut r: Runner, deadline: Instant) -> Value {
    let status = loop {
        if let Some(status) = r.child.try_wait().expect("wait for the runner") {
            break Some(status);
        }
        if Instant::now() > deadline {
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    if status.is_none() {
        let _ = Command::new("kill").args(["-TERM", &r.child.id().to_string()]).status();
        let grace = Instant::now() + Duration::from_secs(15);
        while r.child.try_wait().ok().flatten().is_none() && Instant::now() < grace {
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = r.child.kill();
    }
    let out = r.child.wait_with_output().expect("runner output");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        status.is_some(),
        "{} runner overran {RUNNER_TIMEOUT:?}:\n{text}",
        r.target
    );
    let summary = std::fs::read_to_string(&r.json)
        .unwrap_or_else(|e| panic!("{} runner wrote no results ({e}):\n{text}", r.target));
    let v: Value = serde_json::from_str(&summary).expect("the runner writes JSON");
    // Exit 2: the suite could not run (e.g. no PX4 runtime in ../shared/px4).
    assert_ne!(out.status.code(), Some(2), "{} suite did not run:\n{text}", r.target);
    v
}

fn checks(v: &Value) -> Vec<(String, bool, String)> {
    v["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .map(|c| {
            let name = c["name"].as_str().unwrap_or("?").to_string();
            let pass = c["pass"].as_bool().unwrap_or(false);
            (
                name,
                pass,
                format!("measured {} expected {}", c["measured"], c["expected"]),
            )
        })
        .collect()
}

#[test]
fn emulator_gives_px4_sitl_results_on_every_conformance_check() {
    let dir = std::env::temp_dir().join(format!("slung-px4-conformance-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("result folder");
    let emulator = env!("CARGO_BIN_EXE_slung-sim");
    let deadline = Instant::now() + RUNNER_TIMEOUT;
    // Side by side: PX4 runs faster than real time, the emulator in real time.
    let px4 = start("px4-sih", &dir, &["--speed", "2"]);
    let emu = start("emulator", &dir, &["--slung-sim", emulator, "--port", "14645"]);
    let px4 = finish(px4, deadline);
    let emu = finish(emu, deadline);
    let _ = std::fs::remove_dir_all(&dir);

    let px4_checks = checks(&px4);
    let emu_checks = checks(&emu);
    assert!(
        px4_checks.len() >= 30,
        "PX4 ran only {} checks: {px4}",
        px4_checks.len()
    );
    let wrong: Vec<_> = px4_checks.iter().filter(|c| !c.1).collect();
    assert!(
        wrong.is_empty(),
        "checks PX4 SITL itself fails (the check is wrong): {wrong:#?}"
    );
    let names = |c: &[(String, bool, String)]| c.iter().map(|c| c.0.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&px4_checks),
        names(&emu_checks),
        "both targets run the same checks"
    );
    let differ: Vec<_> = emu_checks.iter().filter(|c| !c.1).collect();
    assert!(differ.is_empty(), "the emulator differs from PX4 SITL: {differ:#?}");
}
