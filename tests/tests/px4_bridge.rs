//! `slung-hil bridge` (HITL) against real PX4 v1.15.4 SITL through the code path a Pixhawk's USB
//! takes: PX4's simulator socket relayed to a pseudo-terminal, the bridge on the serial side, and
//! a companion computer (pymavlink) arming and climbing on PX4's offboard link.

use std::io::{Read, Write};
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde_json::Value;
use slung_hil::bridge::{BridgeOptions, Status};
use slung_hil::sitl::{Px4Runtime, instances};
use slung_host_sim::px4::frame::FrameDecoder;
use slung_host_sim::px4::{Link, PtyLink};
use slung_host_sim::sitl::{Transport, airframe, listen_for_instances};
use slung_host_sim::world::drone::DroneParams;
use slung_tests::{run_python, workspace_root};

/// Out of the way of the demo's instances 0-2 and the conformance suite's.
const INSTANCE: u16 = 3;

/// Copies bytes both ways between PX4's simulator socket and a pty until told to stop.
fn relay(mut tcp: std::net::TcpStream, mut pty: PtyLink, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut buf = [0u8; 8192];
        while !stop.load(Ordering::Relaxed) {
            let mut idle = true;
            if let Ok(n @ 1..) = tcp.read(&mut buf) {
                pty.send(&buf[..n]);
                idle = false;
            }
            let n = pty.recv(&mut buf);
            if n > 0 {
                if tcp.write_all(&buf[..n]).is_err() {
                    break;
                }
                idle = false;
            }
            if idle {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    })
}

#[test]
fn the_bridge_flies_px4_through_a_serial_link() {
    let work = tempfile::tempdir().unwrap();
    let runtime = Px4Runtime::resolve(None).unwrap();
    let params = airframe::px4_params(&DroneParams::x500(), 9.81);
    let listener = listen_for_instances(INSTANCE, 1).unwrap().remove(0).1;
    let mut px4 = instances::start(&runtime, INSTANCE, 1, &params, work.path()).unwrap();
    let Transport::Tcp(tcp) = Transport::accept(&listener, Duration::from_secs(60)).unwrap() else {
        unreachable!("PX4 SITL connects over TCP")
    };
    tcp.set_nonblocking(true).unwrap();
    let pty = PtyLink::open().unwrap();
    let serial = pty.slave_path().to_path_buf();
    let stop = Arc::new(AtomicBool::new(false));
    let relay = relay(tcp, pty, Arc::clone(&stop));

    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    gcs.set_nonblocking(true).unwrap();
    let opts = BridgeOptions {
        serial,
        baud: 921_600,
        drone: 1,
        scenario: None,
        forward: Some(gcs.local_addr().unwrap()),
        duration_s: Some(120.0),
    };
    let bridge_stop = Arc::clone(&stop);
    let bridge = std::thread::spawn(move || {
        let mut statuses: Vec<Status> = Vec::new();
        let done = move || bridge_stop.load(Ordering::Relaxed);
        let result = slung_hil::bridge::run(&opts, &done, |s| statuses.push(s.clone()));
        (result.map_err(|e| format!("{e:#}")), statuses)
    });

    let script = std::fs::read_to_string(workspace_root().join("tests/py/px4_offboard_climb.py")).unwrap();
    let port = (14540 + INSTANCE).to_string();
    let out = run_python(&script, &[&port, "-2.0", "90"]);
    stop.store(true, Ordering::Relaxed);
    let (result, statuses) = bridge.join().unwrap();
    relay.join().unwrap();
    let mut forwarded = Vec::new();
    let mut buf = [0u8; 4096];
    let mut dec = FrameDecoder::new();
    while let Ok((n, _)) = gcs.recv_from(&mut buf) {
        dec.push(&buf[..n], None, &mut forwarded);
    }
    instances::stop_all(&mut px4, Duration::from_secs(1));

    result.expect("the bridge ran until stopped");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(
        (v["armed"].as_bool(), v["offboard"].as_bool()),
        (Some(true), Some(true)),
        "{v}"
    );
    assert!(v["highest_m"].as_f64().unwrap() > 1.8, "PX4 saw itself climb: {v}");
    // The world's drone climbed under PX4's motor outputs, which is what PX4's EKF reported.
    let highest = statuses.iter().map(|s| -s.position_ned_m[2]).fold(0.0, f64::max);
    assert!(highest > 1.8, "the world's drone reached {highest:.2} m");
    assert!(statuses.iter().any(|s| s.armed));
    assert!(
        forwarded.iter().any(|r| r.system_id == (INSTANCE + 1) as u8),
        "PX4's frames reach the ground station whole ({} frames)",
        forwarded.len()
    );
}
