//! One drone's companion computer in a lockstep flight: the portable core and estimation, fed as
//! slungd feeds them (the same `Inputs::accept`, `Estimation::take` at step time, the same
//! MAVLink mapping and framing), with the simulated time for a clock and memory for links.
//!
//! What slungd does with sockets and timers, a node does when the flight loop calls it: bytes
//! from the autopilot in, frames to it out, messages to and from the peers and the ground station.
//! Everything it receives or emits goes into the flight's log on instance `drone_id - 1`.

use mavlink::MavlinkReader;
use mavlink::dialects::common::MavMessage;
use slung_firmware::Phase;
use slung_firmware::cadence::Cadence;
use slung_firmware::core::{Accepted, Core, Inputs};
use slung_firmware::daemon::DaemonConfig;
use slung_firmware::daemon::autopilot::{Framer, Ids, Mapper};
use slung_firmware::estimation::{Estimation, waited};
use slung_proto::AnyMessage;
use slung_proto::flight_log::FlightLog;
use slung_proto::msg::{CoreStep, LoadPoseEstimate, MarkerObservation};

/// What one core step sends.
#[derive(Debug, Default)]
pub struct Sent {
    /// MAVLink frames for the autopilot link.
    pub to_autopilot: Vec<u8>,
    /// The step's outputs, as logged (PeerStatus, FlightPhase and this drone's marker
    /// observations go to the other drones).
    pub messages: Vec<AnyMessage>,
    /// The load estimate the step published, if one was due.
    pub estimate: Option<LoadPoseEstimate>,
}

pub struct Node {
    drone_id: u8,
    core: Core,
    estimation: Estimation,
    inputs: Inputs,
    /// What arrived for the estimation since the last step (see `Estimation::take`), each with
    /// its arrival time.
    estimation_inputs: Vec<(u64, AnyMessage)>,
    /// What this drone's camera saw since the last step: slungd reads its camera socket at steps.
    camera: Vec<MarkerObservation>,
    /// Also the autopilot's clock: it is handed the node's (simulated) time, as slungd's is.
    mapper: Mapper,
    framer: Framer,
    wake_us: u64,
    /// Something arrived since the last step.
    pending: bool,
    /// The estimates' schedule: they go out with steps, as slungd's do.
    estimates: Cadence,
    steps: u64,
}

impl Node {
    pub fn new(config: &DaemonConfig) -> anyhow::Result<Self> {
        let core =
            Core::new(config.core.clone()).map_err(|e| anyhow::anyhow!("drone {}: {e}", config.core.drone_id))?;
        let ids = Ids {
            drone_id: config.core.drone_id,
            // CoreConfig::validate keeps it within 0..=255.
            our_component: config.core.offboard.source_component as u8,
            autopilot_component: config.core.offboard.target_component,
        };
        let marker_camera = config.camera.as_ref().map(|c| c.marker_camera());
        Ok(Self {
            drone_id: config.core.drone_id,
            core,
            estimation: Estimation::new(&config.core, marker_camera.as_ref(), &config.estimator),
            inputs: Inputs::default(),
            estimation_inputs: Vec::new(),
            camera: Vec::new(),
            mapper: Mapper::new(ids),
            framer: Framer::new(ids),
            wake_us: 0,
            pending: false,
            estimates: Cadence::at_hz(config.estimator.publish_rate_hz),
            steps: 0,
        })
    }

    pub fn drone_id(&self) -> u8 {
        self.drone_id
    }

    pub fn phase(&self) -> Phase {
        self.core.phase()
    }

    pub fn airborne(&self) -> bool {
        self.core.airborne()
    }

    pub fn core_steps(&self) -> u64 {
        self.steps
    }

    fn instance(&self) -> u8 {
        self.drone_id - 1
    }

    fn log(&self, log: &mut FlightLog<Vec<u8>>, message: &AnyMessage) -> anyhow::Result<()> {
        log_to(log, message, self.instance())
    }

    /// Files a message for the core's next step, logged as slungd logs it.
    fn accept(&mut self, message: AnyMessage, log: &mut FlightLog<Vec<u8>>) -> anyhow::Result<()> {
        self.log(log, &message)?;
        let _: Accepted = self.inputs.accept(&message, self.drone_id);
        self.pending = true;
        Ok(())
    }

    /// The bytes the autopilot link delivered by `now_us`: its telemetry, mapped as slungd maps it.
    pub fn autopilot_bytes(&mut self, now_us: u64, bytes: &[u8], log: &mut FlightLog<Vec<u8>>) -> anyhow::Result<()> {
        let mut reader = MavlinkReader::new(bytes);
        // The link carries whole frames; a read error is the end of what arrived.
        while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
            if !self.mapper.accepts(raw.system_id(), raw.component_id()) {
                continue;
            }
            let Ok(message) = <MavMessage as mavlink::Message>::parse(raw.version(), raw.message_id(), raw.payload())
            else {
                continue;
            };
            let Some(t) = self.mapper.map(&message, self.drone_id, raw.component_id(), now_us) else {
                continue;
            };
            let message = AnyMessage::from(t);
            self.estimation_inputs.push((now_us, message));
            self.accept(message, log)?;
        }
        Ok(())
    }

    /// A peer's PeerStatus or MarkerObservation, as the bus delivers it at `now_us` (the sender
    /// logged it). A status wakes a step; an observation waits for the next, as in slungd.
    pub fn from_peer(&mut self, now_us: u64, message: &AnyMessage) {
        match message {
            AnyMessage::PeerStatus(s) if s.drone_id != self.drone_id => {
                self.estimation_inputs.push((now_us, *message));
                let _ = self.inputs.accept(message, self.drone_id);
                self.pending = true;
            }
            AnyMessage::MarkerObservation(o) if o.drone_id != self.drone_id => {
                self.estimation_inputs.push((now_us, *message));
            }
            _ => {}
        }
    }

    /// A ground-station command.
    pub fn ground(&mut self, message: AnyMessage, log: &mut FlightLog<Vec<u8>>) -> anyhow::Result<()> {
        self.accept(message, log)
    }

    /// This drone's camera saw the marker: it waits in the camera's socket for the next step.
    pub fn own_marker(&mut self, observation: MarkerObservation) {
        self.camera.push(observation);
    }

    fn step_due(&self, now_us: u64) -> bool {
        now_us >= self.wake_us || self.pending
    }

    /// Steps the core when something arrived or it asked to be woken by `now_us`: slungd's loop
    /// (which steps after every wake-up of its `select!`), on simulated time. As there, the
    /// camera is read, the estimation takes what arrived, and a due estimate goes into the core's
    /// inputs, before the core steps.
    pub fn step_if_due(&mut self, now_us: u64, log: &mut FlightLog<Vec<u8>>) -> anyhow::Result<Option<Sent>> {
        if !self.step_due(now_us) {
            return Ok(None);
        }
        self.pending = false;
        let mut sent = Sent::default();
        let instance = self.instance();
        for mut observation in self.camera.drain(..) {
            // Its age is `timestamp - timestamp_sample`, stamped as slungd stamps it.
            self.mapper.clock().stamp_publication(&mut observation, now_us);
            let message = AnyMessage::MarkerObservation(observation);
            log_to(log, &message, instance)?;
            self.estimation_inputs.push((now_us, message));
            sent.messages.push(message);
        }
        // Observations are aged by their wait for this step, as slungd ages them (the sender
        // logged them); a refused one changes nothing, slungd only traces it.
        let arrived = self.estimation_inputs.drain(..).map(|(arrived_us, m)| match m {
            AnyMessage::MarkerObservation(o) => AnyMessage::MarkerObservation(waited(o, now_us - arrived_us)),
            other => other,
        });
        if let Some(e) = self
            .estimation
            .step(now_us, arrived, self.estimates.take(now_us), |_| {})
        {
            let message = AnyMessage::LoadPoseEstimate(e);
            self.log(log, &message)?;
            let _: Accepted = self.inputs.accept(&message, self.drone_id);
            sent.estimate = Some(e);
        }
        self.log(log, &AnyMessage::CoreStep(CoreStep { timestamp: now_us }))?;
        let inputs = std::mem::take(&mut self.inputs);
        // The step's outputs borrow the core: the log instance is read before.
        let instance = self.instance();
        let out = self.core.step(now_us, &inputs);
        self.steps += 1;
        // The daemon's bounds: no busy loop, and never more than 100 ms asleep.
        self.wake_us = out
            .next_wake_us
            .min(self.estimates.deadline_us())
            .clamp(now_us + 100, now_us + 100_000);
        for message in out.messages() {
            log_to(log, &message, instance)?;
            match self.framer.output(&message) {
                Some(Ok(frame)) => sent.to_autopilot.extend_from_slice(&frame),
                // slungd can only warn; here it is a core bug worth stopping for.
                Some(Err(e)) => anyhow::bail!("drone {}: {} has no MAVLink form: {e}", self.drone_id, message.topic()),
                None => {}
            }
            sent.messages.push(message);
        }
        if out.heartbeat {
            sent.to_autopilot.extend_from_slice(&self.framer.heartbeat());
        }
        Ok(Some(sent))
    }
}

fn log_to(log: &mut FlightLog<Vec<u8>>, message: &AnyMessage, multi_id: u8) -> anyhow::Result<()> {
    log.log_any(message, multi_id)
        .map_err(|e| anyhow::anyhow!("logging {}: {e}", message.topic()))
}

/// A daemon config from its TOML text (the demo's generator), its errors naming the drone.
pub fn config_from_toml(text: &str, drone_id: u8) -> anyhow::Result<DaemonConfig> {
    DaemonConfig::from_toml(text).map_err(|(key, e)| anyhow::anyhow!("drone {drone_id}'s generated config: {key}: {e}"))
}
