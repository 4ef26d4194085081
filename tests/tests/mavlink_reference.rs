//! slung's MAVLink mapping against pymavlink: frames we send decode in pymavlink to the values
//! PX4 would send, and frames pymavlink packs map to the proto messages they mean.

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use serde_json::Value;
use slung_proto::mavlink_map as map;
use slung_proto::msg;
use slung_tests::{run_python, workspace_root};

fn script() -> String {
    std::fs::read_to_string(workspace_root().join("tests/py/mavlink_reference.py")).expect("script exists")
}

fn frame(message: &MavMessage) -> String {
    let mut bytes = Vec::new();
    let header = MavHeader {
        system_id: 2,
        component_id: 1,
        sequence: 7,
    };
    mavlink::write_v2_msg(&mut bytes, header, message).expect("writing to a Vec cannot fail");
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn pymavlink_decode(messages: &[MavMessage]) -> Vec<Value> {
    let hexes: Vec<String> = messages.iter().map(frame).collect();
    let mut args = vec!["decode"];
    args.extend(hexes.iter().map(String::as_str));
    run_python(&script(), &args)
        .lines()
        .map(|l| serde_json::from_str(l).expect("the script prints JSON"))
        .collect()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn frames_we_send_decode_in_pymavlink_as_px4_sends_them() {
    let status = msg::VehicleStatus {
        nav_state: msg::VehicleStatus::NAVIGATION_STATE_OFFBOARD,
        arming_state: msg::VehicleStatus::ARMING_STATE_ARMED,
        system_type: 2,
        ..Default::default()
    };
    let setpoint = msg::TrajectorySetpoint {
        timestamp: 5_000_000,
        position: [4.0, 0.0, -3.0],
        velocity: [f32::NAN; 3],
        acceleration: [f32::NAN; 3],
        yaw: 1.25,
        yawspeed: f32::NAN,
        ..Default::default()
    };
    let offboard = msg::OffboardControlMode {
        position: true,
        ..Default::default()
    };
    let command = msg::VehicleCommand {
        command: u32::from(msg::VehicleCommand::VEHICLE_CMD_COMPONENT_ARM_DISARM),
        param1: 1.0,
        param2: 21196.0,
        target_system: 2,
        target_component: 1,
        ..Default::default()
    };
    let odometry = msg::VehicleOdometry {
        timestamp_sample: 7_000_000,
        pose_frame: msg::VehicleOdometry::POSE_FRAME_NED,
        position: [1.0, 2.0, -3.0],
        q: [1.0, 0.0, 0.0, 0.0],
        velocity_frame: msg::VehicleOdometry::VELOCITY_FRAME_NED,
        velocity: [0.1, 0.2, -0.3],
        position_variance: [0.5, 0.6, 0.7],
        quality: 95,
        ..Default::default()
    };
    let mut battery = msg::BatteryStatus {
        current_a: 12.34,
        remaining: 0.76,
        cell_count: 4,
        id: 1,
        ..Default::default()
    };
    battery.voltage_cell_v[..4].copy_from_slice(&[4.01, 4.02, 4.03, 4.04]);
    let land = msg::VehicleLandDetected {
        landed: false,
        ..Default::default()
    };

    let sent = [
        MavMessage::HEARTBEAT(map::heartbeat_from_status(&status)),
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(map::setpoint_to_mavlink(&setpoint, &offboard, 2, 1)),
        MavMessage::COMMAND_LONG(map::command_to_mavlink(&command).expect("ARM is in the common dialect")),
        MavMessage::ODOMETRY(map::odometry_to_mavlink(&odometry)),
        MavMessage::BATTERY_STATUS(map::battery_status_to_mavlink(&battery)),
        MavMessage::EXTENDED_SYS_STATE(map::extended_sys_state_from_land_detected(
            &land,
            msg::VehicleStatus::NAVIGATION_STATE_AUTO_TAKEOFF,
        )),
    ];
    let got = pymavlink_decode(&sent);
    assert_eq!(got.len(), sent.len(), "pymavlink accepted every frame (CRC, length)");
    let by_type = |name: &str| {
        got.iter()
            .find(|v| v["mavpackettype"] == name)
            .unwrap_or_else(|| panic!("{name}"))
    };

    let hb = by_type("HEARTBEAT");
    assert_eq!((num(hb, "custom_mode"), num(hb, "base_mode")), (393_216.0, 157.0));
    assert_eq!(
        (num(hb, "autopilot"), num(hb, "system_status"), num(hb, "_sysid")),
        (12.0, 4.0, 2.0)
    );

    let sp = by_type("SET_POSITION_TARGET_LOCAL_NED");
    assert_eq!((num(sp, "type_mask"), num(sp, "coordinate_frame")), (2552.0, 1.0));
    assert_eq!(
        (num(sp, "x"), num(sp, "z"), num(sp, "yaw"), num(sp, "time_boot_ms")),
        (4.0, -3.0, 1.25, 5000.0)
    );

    let cmd = by_type("COMMAND_LONG");
    assert_eq!(
        (num(cmd, "command"), num(cmd, "param1"), num(cmd, "param2")),
        (400.0, 1.0, 21196.0)
    );

    let odo = by_type("ODOMETRY");
    assert_eq!(
        (num(odo, "frame_id"), num(odo, "child_frame_id"), num(odo, "quality")),
        (1.0, 1.0, 95.0)
    );
    assert!((num(odo, "vz") + 0.3).abs() < 1e-6);
    let covariance = odo["pose_covariance"].as_array().expect("array");
    assert!(
        (covariance[6].as_f64().expect("number") - 0.6).abs() < 1e-6,
        "y variance on the diagonal"
    );

    let bat = by_type("BATTERY_STATUS");
    let cells: Vec<f64> = bat["voltages"].as_array().expect("array")[..5]
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(cells, [4010.0, 4020.0, 4030.0, 4040.0, 65535.0]);
    assert_eq!(
        (num(bat, "current_battery"), num(bat, "battery_remaining")),
        (1234.0, 76.0)
    );

    assert_eq!(num(by_type("EXTENDED_SYS_STATE"), "landed_state"), 3.0, "TAKEOFF");
}

#[test]
fn frames_pymavlink_packs_map_to_what_they_mean() {
    let out = run_python(&script(), &["encode"]);
    let mut bytes = Vec::new();
    for line in out.lines() {
        let hex = line.split_whitespace().nth(1).expect("NAME HEX");
        bytes.extend(
            (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).expect("hex")),
        );
    }
    let mut reader = MavlinkReader::new(&bytes[..]);
    let mut seen = 0;
    while let Ok((header, message)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
        assert_eq!((header.system_id, header.component_id), (2, 1));
        match message {
            MavMessage::HEARTBEAT(hb) => {
                let status = map::status_from_heartbeat(&hb, 2, 1, 0).expect("PX4 heartbeat");
                assert_eq!(status.nav_state, msg::VehicleStatus::NAVIGATION_STATE_OFFBOARD);
                assert_eq!(status.arming_state, msg::VehicleStatus::ARMING_STATE_ARMED);
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                let p = map::local_position_from_mavlink(&m);
                assert_eq!(
                    (p.timestamp, p.x, p.y, p.z, p.vz),
                    (123_456_000, 1.5, -2.5, -3.0, 0.125)
                );
            }
            MavMessage::ATTITUDE_QUATERNION(m) => {
                let (attitude, rates) = map::attitude_from_mavlink(&m);
                assert_eq!(attitude.q, [0.5, 0.5, -0.5, 0.5]);
                assert_eq!(rates, [0.01, -0.02, 0.03]);
            }
            MavMessage::ODOMETRY(m) => {
                let o = map::odometry_from_mavlink(&m, 1);
                assert_eq!(
                    (o.pose_frame, o.velocity_frame),
                    (1, 3),
                    "LOCAL_NED pose, BODY_FRD velocity"
                );
                assert_eq!(
                    (o.position_variance, o.orientation_variance),
                    ([0.5, 0.6, 0.7], [0.01, 0.02, 0.03])
                );
                assert_eq!((o.velocity_variance[0], o.quality, o.reset_counter), (0.2, 95, 4));
            }
            MavMessage::COMMAND_LONG(m) => {
                let c = map::command_from_mavlink(&m, 2, 1, 0);
                assert_eq!(c.command, u32::from(msg::VehicleCommand::VEHICLE_CMD_DO_SET_MODE));
                assert_eq!((c.param1, c.param2, c.target_system, c.confirmation), (1.0, 6.0, 3, 2));
            }
            MavMessage::COMMAND_ACK(m) => {
                let a = map::command_ack_from_mavlink(&m, 0);
                assert_eq!(
                    (a.command, a.result),
                    (400, msg::VehicleCommandAck::VEHICLE_CMD_RESULT_FAILED)
                );
                assert_eq!((a.target_system, a.target_component), (245, 191));
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                let (sp, mode) = map::setpoint_from_mavlink(&m, 0.0, 0).expect("frame 1");
                assert_eq!((sp.position, sp.yaw), ([4.0, 0.0, -3.0], 1.25));
                assert!(sp.velocity[0].is_nan() && sp.yawspeed.is_nan());
                assert!(mode.position && !mode.velocity);
            }
            MavMessage::EXTENDED_SYS_STATE(m) => {
                assert!(!map::land_detected_from_extended_sys_state(&m, 0).landed, "IN_AIR");
            }
            MavMessage::BATTERY_STATUS(m) => {
                let b = map::battery_status_from_mavlink(&m, 0);
                assert_eq!((b.cell_count, b.id), (4, 1));
                assert!((b.voltage_v - 16.1).abs() < 1e-4 && (b.current_a - 12.34).abs() < 1e-4);
                assert_eq!((b.remaining, b.time_remaining_s, b.temperature), (0.76, 600.0, 29.0));
            }
            other => panic!("unexpected {other:?}"),
        }
        seen += 1;
    }
    assert_eq!(seen, out.lines().count(), "every frame pymavlink packed was read");
}
