//! The one replay model: a log as a time-ordered stream of proto messages, each on its topic and
//! instance; and that stream written as a ULog, so every format exports the same way.

use std::collections::BTreeMap;

use anyhow::{Context, Result, anyhow};
use slung_firmware::config::OffboardConfig;
use slung_firmware::daemon::autopilot::{Ids, Mapper, Telemetry};
use slung_proto::AnyMessage;
use slung_proto::flight_log::FlightLog;
use slung_proto::ulog::file::UlogFile;

use crate::logs::tlog::Tlog;

/// One message of the stream, with the topic it is carried on.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamMessage {
    pub timestamp_us: u64,
    pub topic: &'static str,
    pub multi_id: u8,
    pub message: AnyMessage,
}

/// A tlog's autopilot telemetry as the daemon's core receives it (the daemon's own MAVLink
/// mapping, on the autopilot's clock), instance = system id; plus the offboard setpoints sent to
/// each vehicle. Stream time is the logger's receive time since the first record.
pub fn tlog_stream(log: &Tlog) -> Vec<StreamMessage> {
    use mavlink::dialects::common::MavMessage;
    let t0 = log.records.first().map_or(0, |r| r.timestamp_us);
    // Whose frames carry a vehicle's state: the autopilot component the daemon listens to.
    let autopilot_component = OffboardConfig::default().target_component;
    let mut mappers: BTreeMap<u8, Mapper> = BTreeMap::new();
    // Each vehicle's last yaw: body-frame setpoints are rotated by it, as PX4 does.
    let mut yaw_rad: BTreeMap<u8, f32> = BTreeMap::new();
    let mut out = Vec::new();
    for r in &log.records {
        let local_us = r.timestamp_us.saturating_sub(t0);
        let at = |topic, multi_id, message| StreamMessage {
            timestamp_us: local_us,
            topic,
            multi_id,
            message,
        };
        if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = &r.message {
            let yaw = yaw_rad.get(&sp.target_system).copied().unwrap_or(0.0);
            // A frame PX4 would refuse is left out, as PX4 leaves it.
            if let Ok((setpoint, _mode)) = slung_proto::mavlink_map::setpoint_from_mavlink(sp, yaw, local_us) {
                out.push(at("trajectory_setpoint", sp.target_system, setpoint.into()));
            }
            continue;
        }
        if r.component_id != autopilot_component {
            continue;
        }
        let mapper = mappers.entry(r.system_id).or_insert_with(|| {
            Mapper::new(Ids {
                drone_id: r.system_id,
                our_component: 0,
                autopilot_component,
            })
        });
        if let Some(t) = mapper.map(&r.message, r.system_id, r.component_id, local_us) {
            if let Telemetry::LocalPosition(p) = &t
                && p.heading.is_finite()
            {
                yaw_rad.insert(r.system_id, p.heading);
            }
            let message = AnyMessage::from(t);
            out.push(at(message.topic(), r.system_id, message));
        }
    }
    out
}

/// The stream as a ULog (what pyulog and our own readers take), named `sys_name` = `source`.
pub fn to_ulog(stream: &[StreamMessage], source: &str) -> Result<UlogFile> {
    let start_us = stream.first().map_or(0, |m| m.timestamp_us);
    let mut log = FlightLog::new(Vec::new(), start_us).map_err(|e| anyhow!("ULog header: {e}"))?;
    log.info("sys_name", slung_proto::ulog::InfoValue::Chars(source.as_bytes()))
        .map_err(|e| anyhow!("ULog info: {e}"))?;
    for m in stream {
        log.log_any_on(m.topic, &m.message, m.multi_id)
            .map_err(|e| anyhow!("{} instance {} at {} us: {e}", m.topic, m.multi_id, m.timestamp_us))?;
    }
    UlogFile::parse(&log.into_inner()).context("reading back the converted log")
}
