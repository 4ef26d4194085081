//! The flight log survives a SIGKILL: the ULog parses and reaches to within about a second of it.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use slung_proto::ulog::file::UlogFile;

/// Kills the daemon if the test fails before it does.
struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

#[test]
fn ulog_reads_up_to_the_last_sync_after_sigkill() {
    let dir = std::env::temp_dir().join(format!("slungd-kill-{}", std::process::id()));
    let logs = dir.join("logs");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let config = dir.join("slungd.toml");
    let udp = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free udp port");
    std::fs::write(
        &config,
        format!(
            r#"
[core]
drone_id = 1
drones = 3

[autopilot]
connection = "udpin:127.0.0.1:{udp}"

[bus]
listen = ["tcp/127.0.0.1:{bus}"]
multicast_scouting = false
key_prefix = "slungkill{udp}"

[log]
dir = "{logs}"
sync_interval_s = 0.25
"#,
            bus = free_port(),
            logs = logs.display()
        ),
    )
    .expect("write config");

    let started = Instant::now();
    let mut daemon = Daemon(
        Command::new(env!("CARGO_BIN_EXE_slungd"))
            .arg("--config")
            .arg(&config)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .spawn()
            .expect("slungd starts"),
    );
    std::thread::sleep(Duration::from_secs(4));
    assert!(daemon.0.try_wait().expect("wait").is_none(), "slungd exited early");
    daemon.0.kill().expect("SIGKILL");
    let alive = started.elapsed();
    daemon.0.wait().expect("reaped");

    let files: Vec<_> = std::fs::read_dir(&logs)
        .expect("log dir exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "ulg"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let bytes = std::fs::read(&files[0]).expect("read log");
    let file = UlogFile::parse(&bytes).expect("the killed daemon's log parses");
    let status = file
        .datasets
        .iter()
        .find(|d| d.name == "peer_status")
        .expect("peer_status logged");
    let last_us = *status
        .timestamps_us()
        .and_then(|t| t.last())
        .expect("at least one timestamped record");
    // The daemon's clock starts after the process does, so `alive` overstates its run time:
    // records reaching to within 1 s of it are within 1 s of the kill.
    let alive_us = alive.as_micros() as u64;
    assert!(
        last_us + 1_000_000 >= alive_us,
        "last record at {last_us} us, killed after {alive_us} us"
    );
    let _ = std::fs::remove_dir_all(dir);
}
