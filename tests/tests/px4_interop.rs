//! The emulated PX4 against clients no one here wrote: pymavlink over a pseudo-terminal, and
//! MAVSDK-Python (with its mavsdk_server) over UDP as it would fly PX4 SITL. Both run in real time.

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde_json::Value;
use slung_host_sim::px4::{Fleet, Link, PtyLink, UdpLink};
use slung_host_sim::serve::run_realtime_until;
use slung_host_sim::world::{Scenario, World, WorldConfig};
use slung_tests::{run_python, workspace_root};

/// One drone with a light load, so a single X500 can lift it.
fn world() -> World {
    let scenario = Scenario::from_toml_str("[mission]\ndrones = 1\n[world]\nload_mass_kg = 0.2\n", "px4_interop.rs")
        .expect("inline scenario is valid");
    World::new(WorldConfig::from_scenario(&scenario)).expect("inline world builds")
}

/// Serves `link` in real time on a thread while `client` runs.
fn serve_while<T>(link: Box<dyn Link>, client: impl FnOnce() -> T) -> T {
    let mut fleet = Fleet::new(world(), vec![link]).expect("one link for one drone");
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let server = std::thread::spawn(move || run_realtime_until(&mut fleet, &flag));
    let result = client();
    stop.store(true, Ordering::Relaxed);
    server.join().expect("server thread ends");
    result
}

fn script(name: &str) -> String {
    std::fs::read_to_string(workspace_root().join("tests/py").join(name)).expect("script exists")
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

#[test]
fn pymavlink_reads_every_onboard_stream_at_its_rate_over_a_pty() {
    let link = PtyLink::open().expect("pty");
    let path = link.slave_path().display().to_string();
    let out = serve_while(Box::new(link), || {
        run_python(&script("px4_pymavlink_streams.py"), &[&path, "4"])
    });
    let v: Value = serde_json::from_str(out.trim()).expect("script prints JSON");
    assert_eq!(v["sysid"], 1);
    assert_eq!(v["autopilot"], 12, "MAV_AUTOPILOT_PX4");
    assert_eq!(v["custom_mode"], 4 << 16 | 3 << 24, "PX4 boots in Hold (AUTO.LOITER)");
    assert!(v["span_s"].as_f64().unwrap() > 2.5, "{v}");
    for (name, hz) in [
        ("HEARTBEAT", 1.0),
        ("SYS_STATUS", 5.0),
        ("SYSTEM_TIME", 1.0),
        ("ATTITUDE_QUATERNION", 50.0),
        ("LOCAL_POSITION_NED", 30.0),
        ("ODOMETRY", 30.0),
        ("HIGHRES_IMU", 50.0),
        ("TIMESYNC", 10.0),
        ("EXTENDED_SYS_STATE", 5.0),
    ] {
        let got = v["rates"][name].as_f64().unwrap_or(0.0);
        assert!(
            (got - hz).abs() <= 0.15 * hz + 0.5,
            "{name}: {got:.1} Hz, PX4 streams {hz} Hz ({v})"
        );
    }
}

#[test]
fn mavsdk_flies_a_4_m_square_at_3_m_over_udp_and_lands() {
    let port = free_port();
    let grpc = free_port();
    let link = UdpLink::open(SocketAddr::from((Ipv4Addr::LOCALHOST, port))).expect("udp");
    let out = serve_while(Box::new(link), || {
        run_python(&script("px4_mavsdk_square.py"), &[&port.to_string(), &grpc.to_string()])
    });
    let v: Value = serde_json::from_str(out.lines().last().expect("a summary line")).expect("JSON summary");
    let xyz = |p: &Value| [0, 1, 2].map(|i| p[i].as_f64().unwrap());
    let start = xyz(&v["start"]);
    let reached: Vec<[f64; 3]> = v["reached"].as_array().unwrap().iter().map(xyz).collect();
    assert_eq!(reached.len(), 5);
    for (p, (dx, dy)) in reached
        .iter()
        .zip([(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0), (0.0, 0.0)])
    {
        let want = [start[0] + dx, start[1] + dy, start[2] - 3.0];
        assert!(
            p.iter().zip(want).all(|(a, b)| (a - b).abs() < 0.35),
            "reached {p:?}, wanted {want:?}"
        );
    }
    assert_eq!(v["mode_in_square"], "OFFBOARD");
    let end = xyz(&v["end"]);
    assert!(
        (end[2] - start[2]).abs() < 0.15,
        "landed at {end:?}, took off from {start:?}"
    );
}
