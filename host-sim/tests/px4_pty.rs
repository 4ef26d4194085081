//! The emulated PX4 over a real pseudo-terminal, driven with the `mavlink` crate as a client.
//! The fleet runs in lockstep in this thread, so simulated minutes take a few wall seconds.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::OpenOptionsExt;

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, MavModeFlag, MavParamType,
    MavResult, PARAM_SET_DATA, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MavHeader, MavlinkReader, SigningConfig, SigningData};
use slung_host_sim::px4::{Fleet, Link, PtyLink, RcSwitch};
use slung_host_sim::world::{Scenario, World, WorldConfig};

const POSCTL: u32 = 3 << 16;
const OFFBOARD: u32 = 6 << 16;
const AUTO_LOITER: u32 = 4 << 16 | 3 << 24;
const AUTO_LAND: u32 = 4 << 16 | 6 << 24;

struct Client {
    reader: MavlinkReader<File>,
    writer: File,
    sequence: u8,
    signing: Option<SigningData>,
    /// (simulated time us, message) of everything received.
    log: Vec<(u64, MavMessage)>,
    /// Position setpoint streamed every 50 ms while set.
    stream: Option<[f32; 3]>,
    next_setpoint_us: u64,
}

impl Client {
    fn open(path: &std::path::Path) -> Self {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(nix::fcntl::OFlag::O_NONBLOCK.bits() | nix::fcntl::OFlag::O_NOCTTY.bits())
            .open(path)
            .unwrap();
        Self {
            reader: MavlinkReader::new(file.try_clone().unwrap()),
            writer: file,
            sequence: 0,
            signing: None,
            log: Vec::new(),
            stream: None,
            next_setpoint_us: 0,
        }
    }

    fn send(&mut self, message: &MavMessage) {
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        mavlink::write_v2_msg_signed(&mut self.writer, header, message, self.signing.as_ref()).unwrap();
    }

    fn command(&mut self, command: MavCmd, params: [f32; 7]) {
        let [param1, param2, param3, param4, param5, param6, param7] = params;
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            param2,
            param3,
            param4,
            param5,
            param6,
            param7,
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }));
    }

    fn receive(&mut self, now_us: u64) {
        loop {
            match self.reader.read_any_message_signed::<MavMessage>(self.signing.as_ref()) {
                Ok((header, message)) => {
                    assert_eq!((header.system_id, header.component_id), (1, 1));
                    self.log.push((now_us, message));
                }
                Err(mavlink::error::MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(mavlink::error::MessageReadError::Io(e)) => panic!("pty read: {e}"),
                Err(_) => {}
            }
        }
    }

    fn pump(&mut self, now_us: u64) {
        if let Some([x, y, z]) = self.stream
            && now_us >= self.next_setpoint_us
        {
            self.next_setpoint_us = now_us + 50_000;
            self.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                SET_POSITION_TARGET_LOCAL_NED_DATA {
                    x,
                    y,
                    z,
                    type_mask: PositionTargetTypemask::from_bits_truncate(2552),
                    target_system: 1,
                    target_component: 1,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
                },
            ));
        }
        self.receive(now_us);
    }

    fn acks(&self, command: MavCmd) -> Vec<MavResult> {
        self.log
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c, result, .. }) if *c == command => Some(*result),
                _ => None,
            })
            .collect()
    }

    fn last_heartbeat(&self) -> Option<(u32, bool)> {
        self.log.iter().rev().find_map(|(_, m)| match m {
            MavMessage::HEARTBEAT(h) => Some((
                h.custom_mode,
                h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            )),
            _ => None,
        })
    }

    fn last_position(&self) -> Option<[f32; 3]> {
        self.log.iter().rev().find_map(|(_, m)| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some([p.x, p.y, p.z]),
            _ => None,
        })
    }
}

struct Rig {
    fleet: Fleet,
    client: Client,
}

impl Rig {
    fn new() -> Self {
        let scenario =
            Scenario::from_toml_str("[mission]\ndrones = 1\n[world]\nload_mass_kg = 0.2\n", "px4_pty.rs").unwrap();
        let world = World::new(WorldConfig::from_scenario(&scenario)).unwrap();
        let link = PtyLink::open().unwrap();
        let client = Client::open(link.slave_path());
        let links: Vec<Box<dyn Link>> = vec![Box::new(link)];
        let mut rig = Self {
            fleet: Fleet::new(world, links).unwrap(),
            client,
        };
        rig.run(0.2);
        rig
    }

    fn now(&self) -> u64 {
        self.fleet.time_us()
    }

    /// Lockstep: one tick, then a moment for the pty to pass the bytes on.
    fn tick(&mut self) {
        self.client.pump(self.now());
        self.fleet.tick();
        std::thread::sleep(std::time::Duration::from_micros(100));
        self.client.receive(self.now());
    }

    fn run(&mut self, seconds: f64) {
        let end = self.now() + (seconds * 1e6) as u64;
        while self.now() < end {
            self.tick();
        }
    }

    /// Ticks until `done` or `timeout_s` of simulated time; returns whether `done` held.
    fn run_until(&mut self, timeout_s: f64, mut done: impl FnMut(&Client) -> bool) -> bool {
        let end = self.now() + (timeout_s * 1e6) as u64;
        while self.now() < end {
            if done(&self.client) {
                return true;
            }
            self.tick();
        }
        done(&self.client)
    }

    /// Sends a command and returns its first COMMAND_ACK result.
    fn command(&mut self, command: MavCmd, params: [f32; 7]) -> Option<MavResult> {
        let before = self.client.acks(command).len();
        self.client.command(command, params);
        self.run_until(1.0, |c| c.acks(command).len() > before);
        self.client.acks(command).get(before).copied()
    }

    fn set_mode(&mut self, main: f32, sub: f32) -> Option<MavResult> {
        self.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, main, sub, 0.0, 0.0, 0.0, 0.0])
    }

    fn arm(&mut self, arm: bool) -> Option<MavResult> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [f32::from(u8::from(arm)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }
}

fn near(a: [f32; 3], b: [f32; 3], tol_m: f32) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol_m)
}

#[test]
fn arm_takeoff_offboard_land_over_a_pty() {
    let mut rig = Rig::new();
    // PX4 boots in Hold.
    assert!(rig.run_until(1.5, |c| c.last_heartbeat() == Some((AUTO_LOITER, false))));
    let start = rig.client.last_position().unwrap();
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(
        rig.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN]
        ),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    // MIS_TAKEOFF_ALT 2.5 m, then PX4 holds (AUTO.LOITER).
    assert!(rig.run_until(15.0, |c| c.last_heartbeat() == Some((AUTO_LOITER, true))));
    let p = rig.client.last_position().unwrap();
    assert!((p[2] - (start[2] - 2.5)).abs() < 0.8, "after takeoff at {p:?}");

    let target = [start[0] + 1.0, start[1] - 0.5, start[2] - 3.0];
    rig.client.stream = Some(target);
    rig.run(1.2);
    assert_eq!(rig.set_mode(6.0, 0.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(rig.run_until(1.5, |c| c.last_heartbeat() == Some((OFFBOARD, true))));
    assert!(rig.run_until(10.0, |c| c.last_position().is_some_and(|p| near(p, target, 0.15))));

    assert_eq!(
        rig.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    rig.client.stream = None;
    assert!(rig.run_until(2.0, |c| c.last_heartbeat() == Some((AUTO_LAND, true))));
    // Landed, then auto-disarmed after COM_DISARM_LAND, back in the last mode that allows arming.
    assert!(rig.run_until(20.0, |c| c.last_heartbeat() == Some((OFFBOARD, false))));
    let p = rig.client.last_position().unwrap();
    assert!(
        (p[2] - start[2]).abs() < 0.1 && near(p, [target[0], target[1], p[2]], 0.3),
        "landed at {p:?}"
    );
}

#[test]
fn every_refusal_has_px4s_result() {
    let mut rig = Rig::new();
    // OFFBOARD without a setpoint stream: taken while disarmed, but arming there is refused,
    // forced (param2 21196) or not: PX4 checks every arm command from MAVLink.
    assert_eq!(rig.set_mode(6.0, 0.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    assert_eq!(
        rig.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
    );
    // Position mode needs stick input to arm.
    assert_eq!(rig.set_mode(3.0, 0.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    // Arming twice in Hold: PX4 answers the second with ACCEPTED (nothing to change).
    assert_eq!(rig.set_mode(4.0, 3.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    // A command PX4 does not handle, as COMMAND_LONG and as COMMAND_INT.
    assert_eq!(
        rig.command(MavCmd::MAV_CMD_DO_SET_SERVO, [1.0, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        Some(MavResult::MAV_RESULT_UNSUPPORTED)
    );
    rig.client.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_DO_SET_SERVO,
        target_system: 1,
        target_component: 1,
        ..COMMAND_INT_DATA::default()
    }));
    assert!(rig.run_until(1.0, |c| c.acks(MavCmd::MAV_CMD_DO_SET_SERVO).len() == 2));
    assert_eq!(
        rig.client.acks(MavCmd::MAV_CMD_DO_SET_SERVO)[1],
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    // A message it cannot send.
    assert_eq!(
        rig.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [9999.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        Some(MavResult::MAV_RESULT_DENIED)
    );
    // Disarm on the ground works; arming in AUTO.LAND does not (pre-arm: mode not armable).
    assert_eq!(rig.arm(false), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.set_mode(4.0, 6.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
}

fn set_param(rig: &mut Rig, name: &str, value: f32, param_type: MavParamType) {
    let encoded = match param_type {
        MavParamType::MAV_PARAM_TYPE_INT32 => f32::from_bits(value as i32 as u32),
        _ => value,
    };
    rig.client.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: encoded,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type,
    }));
    assert!(rig.run_until(1.0, |c| {
        c.log.iter().any(|(_, m)| {
            matches!(m,
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().unwrap() == name && p.param_value == encoded)
        })
    }));
}

#[test]
fn offboard_loss_triggers_com_obl_rc_act_after_com_of_loss_t() {
    let mut rig = Rig::new();
    set_param(&mut rig, "COM_OF_LOSS_T", 0.5, MavParamType::MAV_PARAM_TYPE_REAL32);
    set_param(&mut rig, "COM_OBL_RC_ACT", 4.0, MavParamType::MAV_PARAM_TYPE_INT32);
    // Heartbeat at 100 Hz to see the moment of the switch.
    assert_eq!(
        rig.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [0.0, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let start = rig.client.last_position().unwrap();
    rig.client.stream = Some([start[0], start[1], start[2] - 2.0]);
    rig.run(1.2);
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.set_mode(6.0, 0.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    rig.run(4.0);
    rig.client.stream = None;
    let last_setpoint_us = rig.client.next_setpoint_us - 50_000;
    assert!(rig.run_until(2.0, |c| c.last_heartbeat() == Some((AUTO_LAND, true))));
    let switched_us = rig
        .client
        .log
        .iter()
        .find_map(|(t, m)| matches!(m, MavMessage::HEARTBEAT(h) if h.custom_mode == AUTO_LAND).then_some(*t))
        .unwrap();
    let after_s = (switched_us - last_setpoint_us) as f64 * 1e-6;
    // COM_OF_LOSS_T plus at most a tick, the heartbeat interval and the pty hop.
    assert!(
        (0.5..0.55).contains(&after_s),
        "failsafe {after_s} s after the last setpoint"
    );
}

#[test]
fn rc_switch_leaves_offboard_for_position_and_returns() {
    let mut rig = Rig::new();
    let start = rig.client.last_position().unwrap();
    let hover = [start[0], start[1], start[2] - 2.0];
    // Disarmed, the switch takes OFFBOARD with no stream; arming there needs one.
    assert!(rig.fleet.rc_switch(1, RcSwitch::Offboard));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    rig.client.stream = Some(hover);
    rig.run(1.2);
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rig.set_mode(6.0, 0.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(rig.run_until(8.0, |c| c.last_position().is_some_and(|p| near(p, hover, 0.2))));
    assert!(rig.fleet.rc_switch(1, RcSwitch::Position));
    assert!(rig.run_until(1.5, |c| c.last_heartbeat() == Some((POSCTL, true))));
    // The companion keeps streaming; POSCTL holds where it was, and OFFBOARD comes back on the switch.
    rig.run(2.0);
    assert_eq!(rig.client.last_heartbeat(), Some((POSCTL, true)));
    assert!(near(rig.client.last_position().unwrap(), hover, 0.3));
    assert!(rig.fleet.rc_switch(1, RcSwitch::Offboard));
    assert!(rig.run_until(1.5, |c| c.last_heartbeat() == Some((OFFBOARD, true))));
}

#[test]
fn with_a_signing_key_only_signed_commands_are_answered() {
    let key = [0x5Au8; 32];
    let mut rig = Rig::new();
    rig.fleet.vehicle_mut(1).unwrap().set_signing_key(Some(key));
    // Unsigned: dropped unanswered, nothing changes.
    assert_eq!(rig.arm(true), None);
    assert!(!rig.fleet.vehicle(1).unwrap().commander.armed());
    // Signed with another key: dropped too.
    rig.client.signing = Some(SigningData::from_config(SigningConfig::new([1u8; 32], 0, true, false)));
    assert_eq!(rig.arm(true), None);
    // Signed with the key: answered, and the answer verifies under the key.
    rig.client.signing = Some(SigningData::from_config(SigningConfig::new(key, 0, true, false)));
    assert_eq!(rig.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(rig.fleet.vehicle(1).unwrap().commander.armed());
    assert!(rig.fleet.vehicle(1).unwrap().decoder.drops.unsigned >= 1);
    assert!(rig.fleet.vehicle(1).unwrap().decoder.drops.bad_signature >= 1);
}

#[test]
fn onboard_streams_arrive_at_px4_default_rates() {
    let mut rig = Rig::new();
    let from = rig.now();
    rig.run(4.0);
    let count = |id: u32| {
        rig.client
            .log
            .iter()
            .filter(|(t, m)| *t > from + 500_000 && mavlink::Message::message_id(m) == id)
            .count() as f64
            / 3.5
    };
    for (id, hz) in [
        (0, 1.0),
        (1, 5.0),
        (31, 50.0),
        (32, 30.0),
        (105, 50.0),
        (111, 10.0),
        (245, 5.0),
        (331, 30.0),
    ] {
        let got = count(id);
        assert!(
            (got - hz).abs() <= 0.1 * hz + 0.3,
            "message {id}: {got} Hz, PX4 sends {hz} Hz"
        );
    }
}
