//! The firmware core re-run on a slungd flight log, and its outputs compared with the logged ones
//! (the replay JSON's `differences`).
//!
//! A slungd log holds the daemon's configuration (info `slungd_config`) and a `core_step` record
//! before every step. The inputs logged since the previous `core_step` are what that step read, so
//! the replay files them with the daemon's own rule ([`Inputs::accept`]) and steps a core built
//! from the same configuration at the same times. The outputs logged after a step, up to the next
//! one, are compared with what the re-run step returned, message by message and byte for byte.
//!
//! The estimation is re-run the same way: the daemon feeds it what arrived at each step's time
//! ([`Estimation::take`]), so the replay does too. The daemon logs a step's estimate after the
//! inputs it took, so at each logged `load_pose_estimate` the replay takes what was logged before
//! it, at the estimate's time (the step's), and compares the re-run estimation's with it (channel
//! `load_pose_estimate`). The core is fed the logged estimate, so a difference there does not
//! spread to the other channels.
//!
//! Where the log holds the load's motion-capture pose (`vehicle_mocap_odometry`, which the daemon
//! logs when a lab streams it), the re-run estimates are also scored against it ([`score`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;
use slung_firmware::Phase;
use slung_firmware::core::{Core, Inputs};
use slung_firmware::daemon::DaemonConfig;
use slung_firmware::daemon::run::MOCAP_TOPIC;
use slung_firmware::daemon::ulog_sink::CONFIG_INFO_KEY;
use slung_firmware::estimation::Estimation;
use slung_proto::AnyMessage;
use slung_proto::msg::{LoadPoseEstimate, VehicleOdometry};
use slung_proto::ulog::stream::StreamParser;
use slung_proto::ulog::{InfoValue, UlogMessage};

use super::score::{self, EstimatorScore};

/// One output channel (a topic the core writes): how many messages each side has and how many
/// of them are the same bytes.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Channel {
    pub logged: usize,
    pub replayed: usize,
    pub identical: usize,
    /// Log time (us, daemon clock) of the first step whose output differs, or has a message on
    /// one side only.
    pub first_mismatch_us: Option<u64>,
}

impl Channel {
    pub fn all_identical(&self) -> bool {
        self.first_mismatch_us.is_none()
    }
}

/// What the re-run found; empty (`{}` in the JSON) for a log that is not a slungd one.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Differences {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub core_steps: Option<usize>,
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub channels: BTreeMap<&'static str, Channel>,
}

/// What the re-run found: the differences, and the estimation against the log's truth when it
/// has one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rerun {
    pub differences: Differences,
    pub estimator: Option<EstimatorScore>,
}

/// What the re-run reads of a slungd log: its configuration, its messages in file order, and the
/// load's motion-capture poses.
struct DaemonLog {
    config_toml: String,
    messages: Vec<AnyMessage>,
    mocap: Vec<VehicleOdometry>,
}

/// Re-runs the core on the slungd log `bytes` (named `source` in errors). `pace` is called with
/// each step's time before it runs (`--realtime` sleeps there). A log without a slungd
/// configuration gives empty differences.
pub fn rerun(bytes: &[u8], source: &str, pace: &mut dyn FnMut(u64)) -> Result<Rerun> {
    let Some(log) = daemon_log(bytes, source)? else {
        return Ok(Rerun::default());
    };
    let config = DaemonConfig::from_toml(&log.config_toml)
        .map_err(|(key, problem)| anyhow!("{source}: the logged {CONFIG_INFO_KEY}: {key}: {problem}"))?;
    let me = config.core.drone_id;
    let marker_camera = config.camera.as_ref().map(|c| c.marker_camera());
    let mut estimation = Estimation::new(&config.core, marker_camera.as_ref(), &config.estimator);
    let mut core = Core::new(config.core).map_err(|e| anyhow!("{source}: the logged core configuration: {e}"))?;
    let mut estimation_inputs: Vec<AnyMessage> = Vec::new();
    // The re-run estimates, each with whether our phase then is one the scoring counts.
    let mut estimates: Vec<(LoadPoseEstimate, bool)> = Vec::new();
    let mut phase = Phase::Setup;

    let mut differences = Differences::default();
    let mut core_steps = 0;
    let mut inputs = Inputs::default();
    // The step under comparison: its time, what the re-run returned and what the log holds.
    let mut step: Option<(u64, Vec<AnyMessage>)> = None;
    let mut logged: Vec<AnyMessage> = Vec::new();
    for message in &log.messages {
        if let AnyMessage::CoreStep(s) = message {
            if let Some((at_us, replayed)) = step.take() {
                compare(&mut differences.channels, at_us, &replayed, &logged);
            }
            logged.clear();
            pace(s.timestamp);
            // A refused observation is refused in flight too: the estimates still match.
            estimation.step(s.timestamp, estimation_inputs.drain(..), false, |_| {});
            let out = core.step(s.timestamp, &inputs);
            step = Some((s.timestamp, out.messages().collect()));
            inputs = Inputs::default();
            core_steps += 1;
        } else if is_own_output(message, me) {
            if let AnyMessage::FlightPhase(p) = message {
                phase = Phase::from_code(p.phase).unwrap_or(phase);
            }
            logged.push(*message);
        } else {
            if let AnyMessage::LoadPoseEstimate(e) = message {
                // The step's inputs, then its estimate, as the daemon ran them.
                let rerun_estimate = estimation.step(e.timestamp, estimation_inputs.drain(..), true, |_| {});
                if let Some(r) = rerun_estimate {
                    estimates.push((r, crate::demo::record::scored(phase)));
                }
                let replayed = rerun_estimate.map(AnyMessage::from);
                compare(
                    &mut differences.channels,
                    e.timestamp,
                    replayed.as_slice(),
                    std::slice::from_ref(message),
                );
            }
            inputs.accept(message, me);
            estimation_inputs.push(*message);
        }
    }
    if let Some((at_us, replayed)) = step {
        compare(&mut differences.channels, at_us, &replayed, &logged);
    }
    differences.core_steps = Some(core_steps);
    Ok(Rerun {
        differences,
        estimator: score::score(&estimates, &log.mocap),
    })
}

/// [`rerun`] on a file; errors name it.
pub fn rerun_file(path: &Path, pace: &mut dyn FnMut(u64)) -> Result<Rerun> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    rerun(&bytes, &path.display().to_string(), pace)
}

/// A slungd log's configuration and messages (other message kinds left out), or `None` for a log
/// without a slungd configuration. Errors name `source` and the byte offset.
fn daemon_log(bytes: &[u8], source: &str) -> Result<Option<DaemonLog>> {
    let mut parser: StreamParser = StreamParser::new();
    // msg_id -> (type name, whether it is the mocap topic)
    let mut subscriptions: BTreeMap<u16, (&'static str, bool)> = BTreeMap::new();
    let mut config_toml: Option<String> = None;
    let mut messages = Vec::new();
    let mut mocap = Vec::new();
    let mut failure: Option<anyhow::Error> = None;
    parser.push(bytes, |item| {
        if failure.is_some() {
            return;
        }
        let parsed = match item {
            Ok(p) => p,
            Err(e) if e.is_recoverable() => return,
            Err(e) => {
                failure = Some(anyhow!("{source}: {e}"));
                return;
            }
        };
        match parsed.message {
            UlogMessage::Info {
                key,
                value: InfoValue::Chars(text),
            } if key == CONFIG_INFO_KEY => match std::str::from_utf8(text) {
                Ok(t) => config_toml = Some(t.to_string()),
                Err(_) => {
                    failure = Some(anyhow!(
                        "{source}: info {CONFIG_INFO_KEY} at byte offset {} is not UTF-8",
                        parsed.offset
                    ))
                }
            },
            UlogMessage::AddLogged { msg_id, name, .. } => {
                if let Some(type_name) = AnyMessage::type_of_topic(name) {
                    subscriptions.insert(msg_id, (type_name, name == MOCAP_TOPIC));
                }
            }
            // Only a slungd log (its configuration comes first) is decoded: another logger's
            // topics may share our names with other fields.
            UlogMessage::Data { .. } if config_toml.is_none() => {}
            UlogMessage::Data { msg_id, data } => {
                let Some(&(type_name, is_mocap)) = subscriptions.get(&msg_id) else {
                    return;
                };
                match AnyMessage::decode_ulog(type_name, data) {
                    Ok(AnyMessage::VehicleOdometry(o)) if is_mocap => mocap.push(o),
                    Ok(m) => messages.push(m),
                    Err(e) => {
                        failure = Some(anyhow!(
                            "{source}: {type_name} record at byte offset {}: {e}",
                            parsed.offset
                        ))
                    }
                }
            }
            _ => {}
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    // A daemon killed mid-write leaves a cut last record; everything before it replays.
    if let Err(e) = parser.finish()
        && !matches!(e, slung_proto::ulog::UlogError::Truncated { .. })
    {
        bail!("{source}: {e}");
    }
    Ok(config_toml.map(|config_toml| DaemonLog {
        config_toml,
        messages,
        mocap,
    }))
}

/// The messages the daemon logs after a step, in the order it logs them.
/// Whether the daemon of drone `me` logged `message` as an output of its core.
fn is_own_output(message: &AnyMessage, me: u8) -> bool {
    match message {
        AnyMessage::VehicleCommand(_)
        | AnyMessage::OffboardControlMode(_)
        | AnyMessage::TrajectorySetpoint(_)
        | AnyMessage::FormationReference(_) => true,
        AnyMessage::PeerStatus(s) => s.drone_id == me,
        AnyMessage::FlightPhase(p) => p.drone_id == me,
        _ => false,
    }
}

/// Compares one step's outputs per topic, in order; NaN fields (PX4's "not controlled") compare
/// by their bytes like every other field.
fn compare(channels: &mut BTreeMap<&'static str, Channel>, at_us: u64, replayed: &[AnyMessage], logged: &[AnyMessage]) {
    let topics = replayed.iter().chain(logged).map(AnyMessage::topic);
    for topic in topics.collect::<std::collections::BTreeSet<_>>() {
        let of_topic = |messages: &[AnyMessage]| -> Vec<Vec<u8>> {
            messages.iter().filter(|m| m.topic() == topic).map(ulog_bytes).collect()
        };
        let (ours, theirs) = (of_topic(replayed), of_topic(logged));
        let channel = channels.entry(topic).or_default();
        let identical = ours.iter().zip(&theirs).filter(|(a, b)| a == b).count();
        channel.replayed += ours.len();
        channel.logged += theirs.len();
        channel.identical += identical;
        if (identical < ours.len() || ours.len() != theirs.len()) && channel.first_mismatch_us.is_none() {
            channel.first_mismatch_us = Some(at_us);
        }
    }
}

fn ulog_bytes(message: &AnyMessage) -> Vec<u8> {
    let mut buf = vec![0u8; slung_proto::msg::MAX_PACKED_SIZE];
    let n = message.encode_ulog(&mut buf).unwrap_or(0);
    buf.truncate(n);
    buf
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_proto::flight_log::FlightLog;
    use slung_proto::msg::{CoreStep, TrajectorySetpoint, VehicleLocalPosition, VehicleStatus};

    const CONFIG: &str = "[core]\ndrone_id = 1\ndrones = 3\n\n[autopilot]\nconnection = \"udpin:127.0.0.1:14540\"\n";

    /// A log written as the daemon writes it: each step's inputs, its `core_step`, its outputs;
    /// `tamper` may change the outputs before they are logged.
    fn written_as_the_daemon_does(tamper: &mut dyn FnMut(usize, &mut Vec<AnyMessage>)) -> Vec<u8> {
        let config = DaemonConfig::from_toml(CONFIG).expect("valid config");
        let mut core = Core::new(config.core.clone()).expect("valid core");
        let mut log = FlightLog::new(Vec::new(), 1).expect("Vec sink");
        log.info(CONFIG_INFO_KEY, InfoValue::Chars(CONFIG.as_bytes()))
            .expect("info");
        for i in 0..200u64 {
            let t = 1_000 + i * 20_000;
            let mut inputs = Inputs::default();
            let received = [
                AnyMessage::VehicleStatus(VehicleStatus {
                    timestamp: t,
                    ..VehicleStatus::default()
                }),
                AnyMessage::VehicleLocalPosition(VehicleLocalPosition {
                    timestamp: t,
                    x: 0.01 * i as f32,
                    xy_valid: true,
                    z_valid: true,
                    ..VehicleLocalPosition::default()
                }),
            ];
            for m in &received {
                log.log_any(m, 0).expect("logged");
                inputs.accept(m, config.core.drone_id);
            }
            log.log_any(&AnyMessage::CoreStep(CoreStep { timestamp: t }), 0)
                .expect("logged");
            let mut outputs: Vec<AnyMessage> = core.step(t, &inputs).messages().collect();
            tamper(i as usize, &mut outputs);
            for m in &outputs {
                log.log_any(m, 0).expect("logged");
            }
        }
        log.into_inner()
    }

    #[test]
    fn an_untouched_log_re_runs_identically() {
        let d = rerun(&written_as_the_daemon_does(&mut |_, _| {}), "ok.ulg", &mut |_| {})
            .expect("re-runs")
            .differences;
        assert_eq!(d.core_steps, Some(200));
        assert!(!d.channels.is_empty(), "the core said something in 200 steps");
        for (topic, c) in &d.channels {
            assert!(
                c.all_identical() && c.identical == c.logged && c.logged == c.replayed,
                "{topic} {c:?}"
            );
        }
    }

    #[test]
    fn a_changed_or_missing_output_is_found_at_its_step() {
        let (mut cleared, mut cleared_at) = (0, 0);
        let mut tamper = |i: usize, outputs: &mut Vec<AnyMessage>| {
            if i == 150 {
                outputs.push(AnyMessage::TrajectorySetpoint(TrajectorySetpoint {
                    timestamp: 1,
                    ..TrajectorySetpoint::default()
                }));
            }
            // The first step from 170 on that says anything.
            if i >= 170 && cleared == 0 {
                (cleared, cleared_at) = (outputs.len(), i as u64);
                outputs.clear();
            }
        };
        let log = written_as_the_daemon_does(&mut tamper);
        assert!(cleared > 0, "the core had outputs from step 170 on to leave out");
        let d = rerun(&log, "tampered.ulg", &mut |_| {}).expect("re-runs").differences;
        let setpoints = &d.channels["trajectory_setpoint"];
        assert_eq!(setpoints.first_mismatch_us, Some(1_000 + 150 * 20_000), "{setpoints:?}");
        let logged: usize = d.channels.values().map(|c| c.logged).sum();
        let replayed: usize = d.channels.values().map(|c| c.replayed).sum();
        assert_eq!(logged + cleared, replayed + 1);
        let late = d.channels.values().filter_map(|c| c.first_mismatch_us).max();
        assert_eq!(
            late,
            Some(1_000 + cleared_at * 20_000),
            "the emptied step shows on another channel"
        );
    }

    #[test]
    fn a_log_that_is_not_slungd_s_has_no_differences_and_a_cut_one_names_the_offset() {
        let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/px4-ulog/sample.ulg");
        let r = rerun_file(&data, &mut |_| {}).expect("PX4's log reads");
        assert_eq!(r, Rerun::default());
        assert_eq!(serde_json::to_string(&r.differences).unwrap(), "{}");

        let log = written_as_the_daemon_does(&mut |_, _| {});
        let cut = &log[..log.len() - 3];
        assert!(
            rerun(cut, "cut.ulg", &mut |_| {}).is_ok(),
            "a cut last record is left out"
        );
        for (name, bytes) in [("header.ulg", &log[..10]), ("empty.ulg", &log[..0])] {
            let e = rerun(bytes, name, &mut |_| {}).expect_err(name);
            assert!(e.to_string().starts_with(&format!("{name}: ")), "{e}");
            assert!(e.to_string().contains("byte offset"), "{e}");
        }
    }
}
