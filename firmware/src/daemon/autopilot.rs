//! The MAVLink link to the autopilot: frames in, mapped to the core's inputs with
//! `slung_proto::mavlink_map`; the core's outputs mapped back and written as MAVLink 2 frames.
//!
//! Only frames from the autopilot (system id = `core.drone_id`, component =
//! `core.offboard.target_component`) become inputs; every frame read is offered to the GCS
//! forwarder untouched. Telemetry timestamps are kept on the autopilot's clock (the core detects
//! reboots from it): messages without a time of their own get the autopilot time last seen plus
//! the local time elapsed since.

use std::time::Instant;

use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType};
use mavlink::{AsyncMavlinkReader, MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, Message as _};
use slung_proto::AnyMessage;
use slung_proto::mavlink_map as map;
use slung_proto::msg::{
    BatteryStatus, MarkerObservation, OffboardControlMode, TrajectorySetpoint, VehicleAttitude, VehicleCommand,
    VehicleCommandAck, VehicleLandDetected, VehicleLocalPosition, VehicleOdometry, VehicleStatus,
};
use tokio::sync::mpsc;

use super::config::Connection;
use super::link;

/// Telemetry buffered between the framer and the run loop.
const TELEMETRY_QUEUE: usize = 512;

/// One autopilot message, as the core takes it.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    Status(VehicleStatus),
    LocalPosition(VehicleLocalPosition),
    Attitude(VehicleAttitude),
    Odometry(VehicleOdometry),
    LandDetected(VehicleLandDetected),
    Battery(BatteryStatus),
    Ack(VehicleCommandAck),
}

impl From<Telemetry> for AnyMessage {
    fn from(t: Telemetry) -> Self {
        match t {
            Telemetry::Status(s) => s.into(),
            Telemetry::LocalPosition(p) => p.into(),
            Telemetry::Attitude(a) => a.into(),
            Telemetry::Odometry(o) => o.into(),
            Telemetry::LandDetected(l) => l.into(),
            Telemetry::Battery(b) => b.into(),
            Telemetry::Ack(a) => a.into(),
        }
    }
}

/// Our end of the autopilot link: writes [`Framer`]'s frames to it.
pub struct Autopilot {
    out: mpsc::Sender<Vec<u8>>,
    framer: Framer,
}

/// Who we are and whom we listen to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ids {
    pub drone_id: u8,
    pub our_component: u8,
    pub autopilot_component: u8,
}

impl Autopilot {
    /// Opens the link; telemetry arrives on the receiver, every raw frame also on `raw_tap`.
    pub fn open(
        connection: Connection,
        ids: Ids,
        raw_tap: Option<mpsc::Sender<Vec<u8>>>,
    ) -> (Autopilot, mpsc::Receiver<Telemetry>) {
        let link = link::spawn("autopilot", connection);
        let (tx, rx) = mpsc::channel(TELEMETRY_QUEUE);
        tokio::spawn(read_frames(link.reader, ids, tx, raw_tap));
        let autopilot = Autopilot {
            out: link.writer,
            framer: Framer::new(ids),
        };
        (autopilot, rx)
    }

    /// A sender for raw frames from elsewhere (QGroundControl) to the autopilot.
    pub fn raw_sender(&self) -> mpsc::Sender<Vec<u8>> {
        self.out.clone()
    }

    /// A full queue drops the frame (the link is down or slow).
    fn write(&mut self, frame: Vec<u8>) {
        if self.out.try_send(frame).is_err() {
            tracing::debug!("autopilot link queue full, frame dropped");
        }
    }

    pub fn heartbeat(&mut self) {
        let frame = self.framer.heartbeat();
        self.write(frame);
    }

    /// One of the core's outputs to the autopilot (see [`Framer::output`]); true if a frame went.
    pub fn output(&mut self, message: &AnyMessage) -> bool {
        match self.framer.output(message) {
            Some(Ok(frame)) => {
                self.write(frame);
                true
            }
            Some(Err(e)) => {
                tracing::warn!(topic = message.topic(), error = %e, "autopilot message not sent");
                false
            }
            None => false,
        }
    }
}

/// The core's outputs to the autopilot as MAVLink 2 frames from (drone_id, our component),
/// sans-I/O: the daemon writes them to its link, a lockstep flight to an in-memory one.
pub struct Framer {
    header: MavHeader,
    target_system: u8,
    target_component: u8,
    /// The core's last OffboardControlMode: it masks every setpoint after it.
    mode: Option<OffboardControlMode>,
}

impl Framer {
    pub fn new(ids: Ids) -> Self {
        Self {
            header: MavHeader {
                system_id: u32::from(ids.drone_id),
                component_id: ids.our_component,
                sequence: 0,
            },
            target_system: ids.drone_id,
            target_component: ids.autopilot_component,
            mode: None,
        }
    }

    /// The frame one of the core's outputs sends the autopilot, in `Outputs::messages` order: a
    /// vehicle command, or a setpoint masked by the last control mode (none before one came).
    /// Other messages are not the autopilot's (None); an OffboardControlMode is kept.
    pub fn output(&mut self, message: &AnyMessage) -> Option<Result<Vec<u8>, map::MapError>> {
        match message {
            AnyMessage::VehicleCommand(c) => Some(self.command(c)),
            AnyMessage::OffboardControlMode(mode) => {
                self.mode = Some(*mode);
                None
            }
            AnyMessage::TrajectorySetpoint(sp) => {
                let mode = self.mode?;
                Some(Ok(self.setpoint(sp, &mode)))
            }
            _ => None,
        }
    }

    /// One message as a MAVLink 2 frame, with the next sequence number.
    pub fn frame(&mut self, message: &MavMessage) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(self.header, message);
        self.header.sequence = self.header.sequence.wrapping_add(1);
        raw.raw_bytes().to_vec()
    }

    /// Our HEARTBEAT: an onboard controller, active.
    pub fn heartbeat(&mut self) -> Vec<u8> {
        self.frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
    }

    /// A vehicle command as COMMAND_LONG (SET_MESSAGE_INTERVAL included).
    fn command(&mut self, command: &VehicleCommand) -> Result<Vec<u8>, map::MapError> {
        let c = map::command_to_mavlink(command)?;
        Ok(self.frame(&MavMessage::COMMAND_LONG(c)))
    }

    /// The setpoint as SET_POSITION_TARGET_LOCAL_NED, masked by the control mode.
    fn setpoint(&mut self, setpoint: &TrajectorySetpoint, mode: &OffboardControlMode) -> Vec<u8> {
        let data = map::setpoint_to_mavlink(setpoint, mode, self.target_system, self.target_component);
        self.frame(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(data))
    }
}

/// The autopilot's clock, carried forward by a local clock (microseconds, any origin): stamps for
/// messages that have no time of their own, and the age of camera captures. The local clock is the
/// daemon's in flight, a log's in replay.
///
/// PX4 stamps its estimates with their sample time, and a stream sends them up to one period
/// later, so each message's stamp is late by a varying delay. The clock keeps the offset of the
/// least-delayed stamp (a minimum-delay filter, as NTP keeps), lets it slip back slowly so crystal
/// drift is followed, and starts again when the autopilot's clock jumps back (a reboot).
#[derive(Debug, Default, Clone, Copy)]
pub struct AutopilotClock(Option<ClockOffset>);

/// Autopilot time minus local time, as it stood at a local time.
#[derive(Debug, Clone, Copy)]
struct ClockOffset {
    offset_us: i64,
    at_local_us: u64,
}

/// How fast the kept offset slips back: 100 ppm, above any crystal's drift.
const CLOCK_SLIP_PER_US: f64 = 1e-4;
/// A stamp this far behind the kept offset means the autopilot's clock restarted.
const CLOCK_JUMP_US: i64 = 1_000_000;

impl ClockOffset {
    fn at(&self, local_us: u64) -> i64 {
        let elapsed = local_us.saturating_sub(self.at_local_us) as f64;
        self.offset_us - (elapsed * CLOCK_SLIP_PER_US) as i64
    }
}

impl AutopilotClock {
    pub fn saw(&mut self, autopilot_us: u64, local_us: u64) {
        if autopilot_us == 0 {
            return;
        }
        let seen = autopilot_us as i64 - local_us as i64;
        let offset_us = match self.0 {
            Some(kept) => {
                let kept = kept.at(local_us);
                if seen > kept || seen < kept - CLOCK_JUMP_US {
                    seen
                } else {
                    kept
                }
            }
            None => seen,
        };
        self.0 = Some(ClockOffset {
            offset_us,
            at_local_us: local_us,
        });
    }

    /// The autopilot's time at `local_us`, if any timestamped message has arrived yet.
    pub fn now_us(&self, local_us: u64) -> Option<u64> {
        self.0.map(|o| (local_us as i64 + o.at(local_us)).max(0) as u64)
    }

    /// Stamps a camera observation published at `local_us`: `timestamp` becomes the autopilot's
    /// time then, so `timestamp - timestamp_sample` is its age for every receiver.
    pub fn stamp_publication(&self, observation: &mut MarkerObservation, local_us: u64) {
        let now = self.now_us(local_us).unwrap_or(observation.timestamp_sample);
        observation.timestamp = now.max(observation.timestamp_sample);
    }
}

/// Maps autopilot frames to telemetry, keeping its clock.
pub struct Mapper {
    ids: Ids,
    clock: AutopilotClock,
}

impl Mapper {
    pub fn new(ids: Ids) -> Self {
        Self {
            ids,
            clock: AutopilotClock::default(),
        }
    }

    /// The autopilot's clock as this mapper has seen it, on the `local_us` it was given.
    pub fn clock(&self) -> &AutopilotClock {
        &self.clock
    }

    /// The autopilot's time at `local_us`, as best known (0 before any timestamped message).
    fn autopilot_now_us(&self, local_us: u64) -> u64 {
        self.clock.now_us(local_us).unwrap_or(0)
    }

    /// Whether a frame comes from our autopilot.
    pub fn accepts(&self, system_id: u32, component_id: u8) -> bool {
        system_id == u32::from(self.ids.drone_id) && component_id == self.ids.autopilot_component
    }

    /// The telemetry one of our autopilot's messages carries, if the core takes it; `local_us` is
    /// when it arrived, on the local clock.
    pub fn map(&mut self, message: &MavMessage, system_id: u8, component_id: u8, local_us: u64) -> Option<Telemetry> {
        match message {
            MavMessage::HEARTBEAT(h) => {
                // Only the autopilot's own heartbeat describes the vehicle.
                match map::status_from_heartbeat(h, system_id, component_id, self.autopilot_now_us(local_us)) {
                    Ok(s) => Some(Telemetry::Status(s)),
                    Err(e) => {
                        tracing::debug!(error = %e, "HEARTBEAT not mapped");
                        None
                    }
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let p = map::local_position_from_mavlink(p);
                self.clock.saw(p.timestamp, local_us);
                Some(Telemetry::LocalPosition(p))
            }
            MavMessage::ATTITUDE_QUATERNION(a) => {
                let (a, _rates) = map::attitude_from_mavlink(a);
                self.clock.saw(a.timestamp, local_us);
                Some(Telemetry::Attitude(a))
            }
            MavMessage::ODOMETRY(o) => {
                // On the autopilot's clock, like the other telemetry.
                let o = map::odometry_from_mavlink(o, o.time_usec);
                self.clock.saw(o.timestamp, local_us);
                Some(Telemetry::Odometry(o))
            }
            MavMessage::EXTENDED_SYS_STATE(s) => Some(Telemetry::LandDetected(
                map::land_detected_from_extended_sys_state(s, self.autopilot_now_us(local_us)),
            )),
            MavMessage::BATTERY_STATUS(b) => Some(Telemetry::Battery(map::battery_status_from_mavlink(
                b,
                self.autopilot_now_us(local_us),
            ))),
            MavMessage::COMMAND_ACK(a) => Some(Telemetry::Ack(map::command_ack_from_mavlink(
                a,
                self.autopilot_now_us(local_us),
            ))),
            _ => None,
        }
    }
}

async fn read_frames(
    reader: tokio::io::DuplexStream,
    ids: Ids,
    tx: mpsc::Sender<Telemetry>,
    raw_tap: Option<mpsc::Sender<Vec<u8>>>,
) {
    let mut reader = AsyncMavlinkReader::new(reader);
    let mut mapper = Mapper::new(ids);
    let start = Instant::now();
    loop {
        let raw = match reader.read_any_raw_message::<MavMessage>().await {
            Ok(raw) => raw,
            Err(mavlink::error::MessageReadError::Io(e)) => {
                tracing::debug!(error = %e, "autopilot framer stops");
                return;
            }
            Err(e) => {
                tracing::debug!(error = %e, "autopilot frame skipped");
                continue;
            }
        };
        if let Some(tap) = &raw_tap {
            // The GCS forward is best effort.
            let _ = tap.try_send(raw_bytes(&raw).to_vec());
        }
        if !mapper.accepts(raw.system_id(), raw.component_id()) {
            continue;
        }
        let message = match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(m) => m,
            Err(e) => {
                tracing::debug!(message_id = raw.message_id(), error = %e, "autopilot message not parsed");
                continue;
            }
        };
        let local_us = start.elapsed().as_micros() as u64;
        if let Some(t) = mapper.map(&message, ids.drone_id, raw.component_id(), local_us)
            && tx.send(t).await.is_err()
        {
            return;
        }
    }
}

fn raw_bytes(raw: &MAVLinkMessageRaw) -> &[u8] {
    match raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes(),
        MAVLinkMessageRaw::V2(m) => m.raw_bytes(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_keeps_the_least_delayed_stamp_follows_drift_and_restarts_after_a_reboot() {
        let mut clock = AutopilotClock::default();
        assert_eq!(clock.now_us(5), None);
        // Autopilot time = local time + 1 s; each stamp arrives 0 to 19 ms late.
        for k in 0..100u64 {
            let local = 2_000_000 + k * 20_000;
            let delay = (k * 7_919) % 20_000;
            clock.saw(local + 1_000_000 - delay, local);
        }
        // The latest stamp is 15 ms late: taking it as "now" would put the clock 15 ms behind.
        clock.saw(4_000_000 + 1_000_000 - 15_000, 4_000_000);
        let local = 4_000_000;
        let error = clock.now_us(local).unwrap() as i64 - (local as i64 + 1_000_000);
        // The least-delayed stamps (a few microseconds late) win; the slip adds a fraction of 1 ms.
        assert!((-500..=0).contains(&error), "{error} us");
        // The autopilot's crystal runs 50 ppm fast: followed within the slip's tolerance.
        let mut autopilot = 5_000_000.0f64;
        for k in 0..5_000u64 {
            let local = 4_000_000 + k * 20_000;
            autopilot += 20_000.0 * (1.0 + 50e-6);
            clock.saw(autopilot as u64, local);
        }
        let error = clock.now_us(4_000_000 + 4_999 * 20_000).unwrap() as i64 - autopilot as i64;
        assert!(error.abs() < 100, "{error} us after 100 s of drift");
        // A reboot: the autopilot's clock starts again near zero.
        clock.saw(10_000, 104_000_000);
        assert_eq!(clock.now_us(104_000_000), Some(10_000));
    }

    #[test]
    fn setpoints_go_out_only_after_a_control_mode_and_are_masked_by_it() {
        let mut framer = Framer::new(Ids {
            drone_id: 2,
            our_component: 191,
            autopilot_component: 1,
        });
        let setpoint = AnyMessage::TrajectorySetpoint(TrajectorySetpoint {
            position: [1.0, 2.0, -3.0],
            velocity: [f32::NAN; 3],
            acceleration: [f32::NAN; 3],
            ..TrajectorySetpoint::default()
        });
        assert!(
            framer.output(&setpoint).is_none(),
            "no mode yet: nothing to mask it with"
        );
        let mode = OffboardControlMode {
            position: true,
            ..OffboardControlMode::default()
        };
        assert!(framer.output(&AnyMessage::OffboardControlMode(mode)).is_none());
        let frame = framer.output(&setpoint).expect("a setpoint frame").expect("framed");
        let mut reader = mavlink::MavlinkReader::new(&frame[..]);
        let (header, message) = reader.read_any_message::<MavMessage>().expect("one MAVLink frame");
        assert_eq!((header.system_id, header.component_id), (2, 191));
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = message else {
            panic!("{message:?}")
        };
        assert_eq!((sp.target_system, sp.x, sp.z), (2, 1.0, -3.0));
        let peer = AnyMessage::PeerStatus(slung_proto::msg::PeerStatus::default());
        assert!(framer.output(&peer).is_none(), "not the autopilot's");
    }
}
