//! The slungd binary against a fake autopilot on UDP loopback: its HEARTBEATs and stream
//! requests arrive with the right ids, Zenoh runs on one thread, and SIGTERM on the ground stops
//! it with exit 0.

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag,
    MavResult, MavState, MavType,
};
use mavlink::{AsyncMavlinkReader, MAVLinkV2MessageRaw, MavHeader, Message as _};
use tokio::net::UdpSocket;
use tokio::time::{Instant, timeout};

const DRONE: u8 = 2;

/// Kills the daemon if the test fails before it stops.
struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn start_daemon(port: u16, name: &str) -> (Daemon, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("slungd-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let config = dir.join("slungd.toml");
    let text = format!(
        r#"
[core]
drone_id = {DRONE}
drones = 3

[autopilot]
connection = "udpin:127.0.0.1:{port}"

[bus]
listen = ["tcp/127.0.0.1:{bus}"]
multicast_scouting = false
key_prefix = "slungtest{port}"

[log]
dir = "{logs}"
"#,
        bus = free_tcp_port(),
        logs = dir.join("logs").display(),
    );
    std::fs::write(&config, text).expect("write config");
    let child = Command::new(env!("CARGO_BIN_EXE_slungd"))
        .arg("--config")
        .arg(&config)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .spawn()
        .expect("slungd starts");
    (Daemon(child), dir)
}

/// The names of a process's threads.
fn thread_names(pid: u32) -> Vec<String> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).expect("the daemon's /proc entry");
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
        .map(|name| name.trim_end().to_string())
        .collect()
}

fn frame(message: &MavMessage, sequence: u8) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    let header = MavHeader {
        system_id: u32::from(DRONE),
        component_id: 1,
        sequence,
    };
    raw.serialize_message(header, message);
    raw.raw_bytes().to_vec()
}

fn px4_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        // PX4 main mode POSCTL (3), no sub mode.
        custom_mode: 3 << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

/// What came back from the daemon: (system id, component id, message).
async fn read_frames(socket: &UdpSocket) -> Vec<(u32, u8, MavMessage)> {
    let mut buf = [0u8; 512];
    let mut out = Vec::new();
    while let Ok(Ok(n)) = timeout(Duration::from_millis(20), socket.recv(&mut buf)).await {
        let mut reader = AsyncMavlinkReader::new(&buf[..n]);
        while let Ok(raw) = reader.read_any_raw_message::<MavMessage>().await {
            if let Ok(m) = MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                out.push((raw.system_id(), raw.component_id(), m));
            }
        }
    }
    out
}

#[tokio::test]
async fn daemon_heartbeats_and_stream_requests_carry_our_ids() {
    let port = free_udp_port();
    let (mut daemon, dir) = start_daemon(port, "autopilot");
    let socket = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    socket.connect(("127.0.0.1", port)).await.expect("connect");

    let mut heartbeats = 0;
    let mut interval_requests = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut seq = 0u8;
    let mut t_ms = 1_000u32;
    while Instant::now() < deadline && !(heartbeats >= 2 && interval_requests.contains(&32)) {
        // The daemon's socket may not be bound yet: a refused send is retried.
        let _ = socket.send(&frame(&px4_heartbeat(), seq)).await;
        let position = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t_ms,
            z: -0.05,
            ..LOCAL_POSITION_NED_DATA::default()
        });
        let _ = socket.send(&frame(&position, seq.wrapping_add(1))).await;
        seq = seq.wrapping_add(2);
        t_ms += 100;
        for (system, component, m) in read_frames(&socket).await {
            assert_eq!(system, u32::from(DRONE), "{m:?}");
            assert_eq!(component, 191, "{m:?}");
            match m {
                MavMessage::HEARTBEAT(h) => {
                    assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
                    heartbeats += 1;
                }
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                    assert_eq!(c.target_system, DRONE);
                    assert_eq!(c.target_component, 1);
                    interval_requests.push(c.param1 as u32);
                    // Accept it, as PX4 does, so the next request follows.
                    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                        target_system: DRONE,
                        target_component: 191,
                        ..COMMAND_ACK_DATA::default()
                    });
                    seq = seq.wrapping_add(1);
                    let _ = socket.send(&frame(&ack, seq)).await;
                }
                _ => {}
            }
        }
        tokio::time::sleep(Duration::from_millis(80)).await;
    }
    assert!(heartbeats >= 2, "heartbeats: {heartbeats}");
    // The core's default streams include LOCAL_POSITION_NED (32).
    assert!(
        interval_requests.contains(&32),
        "stream requests: {interval_requests:?}"
    );

    // Zenoh's runtimes all run on its `app` thread (ZENOH_RUNTIME_ONE_THREAD), and the daemon's
    // loop with them: none of the rx-/tx-/acc-/net- threads Zenoh starts by default, no runtime
    // of the daemon's own.
    let threads = thread_names(daemon.0.id());
    assert!(threads.iter().any(|t| t.starts_with("app-")), "threads: {threads:?}");
    assert!(
        !threads.iter().any(|t| ["rx-", "tx-", "acc-", "net-", "tokio-"]
            .iter()
            .any(|p| t.starts_with(p))),
        "threads: {threads:?}"
    );
    // The main thread, which only waits for the loop, is the one named after the binary.
    let named_slungd = threads.iter().filter(|t| *t == "slungd").count();
    assert_eq!(named_slungd, 1, "threads: {threads:?}");

    // On the ground a SIGTERM stops the daemon at once, exit 0.
    let status = Command::new("kill")
        .args(["-TERM", &daemon.0.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
    let started = std::time::Instant::now();
    let code = loop {
        if let Some(s) = daemon.0.try_wait().expect("wait") {
            break s.code();
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "slungd did not stop on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(code, Some(0));
    let _ = std::fs::remove_dir_all(dir);
}
