//! Cross-crate tests of slung live in `tests/tests/`; this library holds their shared fixtures.

use std::path::PathBuf;
use std::process::Command;

/// The workspace root (the folder holding the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits one level below the workspace root")
        .to_path_buf()
}

/// The shared reference data folder (`../shared/data` beside the checkout).
pub fn shared_data_dir() -> PathBuf {
    workspace_root().join("../shared/data")
}

/// The Python interpreter that has the pinned reference tools (pymavlink, pyulog, rosbags, OpenCV).
///
/// `.ci/run` creates `.venv/` and exports `SLUNG_PYTHON`; a test that needs a reference tool
/// fails with this message rather than passing without it.
pub fn reference_python() -> PathBuf {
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

/// Runs a Python snippet with the reference interpreter and returns its standard output.
///
/// Panics with the script's standard error if it fails, so the test names the reference failure.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let output = Command::new(reference_python())
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("the reference Python interpreter starts");
    assert!(
        output.status.success(),
        "reference script failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).expect("reference scripts print UTF-8")
}
