//! `slungd --check-config` exit codes and messages.

use std::path::PathBuf;
use std::process::Command;

fn write(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("slungd-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write config");
    path
}

const GOOD: &str = r#"
[core]
drone_id = 1
drones = 3

[autopilot]
connection = "udpin:127.0.0.1:14540"

[log]
dir = "/tmp/slungd-check-logs"
"#;

fn check(path: &PathBuf) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_slungd"))
        .arg("--check-config")
        .arg(path)
        .output()
        .expect("slungd runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn good_config_prints_ok_and_exits_0() {
    let path = write("good.toml", GOOD);
    let (code, stdout, _) = check(&path);
    assert_eq!(code, 0);
    assert_eq!(stdout.trim(), format!("{}: ok", path.display()));
}

#[test]
fn bad_config_names_file_and_key_and_exits_1() {
    let path = write("bad.toml", &GOOD.replace("udpin:127.0.0.1:14540", "udpin:nowhere"));
    let (code, stdout, stderr) = check(&path);
    assert_eq!(code, 1);
    assert!(stdout.is_empty(), "{stdout}");
    assert!(stderr.contains(&path.display().to_string()), "{stderr}");
    assert!(stderr.contains("autopilot.connection"), "{stderr}");
}

#[test]
fn missing_file_exits_1() {
    let path = std::env::temp_dir().join("slungd-no-such-config.toml");
    let (code, _, stderr) = check(&path);
    assert_eq!(code, 1);
    assert!(stderr.contains("slungd-no-such-config.toml"), "{stderr}");
}
