//! The daemon's loop: gather inputs, `core.step(now_us, &inputs)`, dispatch the outputs, and
//! sleep until the core's `next_wake_us` or the next input. Also systemd (READY, WATCHDOG,
//! STOPPING), the signals and the shutdown policy.

use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use slung_proto::AnyMessage;
use slung_proto::msg::{CoreStep, MarkerObservation};
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc::Receiver;
use zenoh_runtime::ZRuntime;

use super::autopilot::{Autopilot, AutopilotClock, Ids, Telemetry};
use super::bus::{Bus, Received};
use super::camera::CameraSocket;
use super::config::{AirborneShutdown, DaemonConfig, LogTarget, LoggingConfig};
use super::gcs;
use super::stats::Latency;
use super::ulog_sink::UlogSink;
use crate::cadence::Cadence;
use crate::core::{Accepted, Core, GroundCommand, Inputs};
use crate::estimation::{Estimation, waited};
use crate::log::{Event, Level};

/// Where a motion-capture system publishes the load's pose on the bus: `<prefix>/mocap/vehicle_mocap_odometry`.
pub const MOCAP_SOURCE: &str = "mocap";
pub const MOCAP_TOPIC: &str = "vehicle_mocap_odometry";

/// `slungd --config FILE` (and `slung-hil daemon --config FILE`): validates the file, then [`run`].
pub fn run_file(path: &std::path::Path) -> anyhow::Result<()> {
    let (config, text) = DaemonConfig::read(path)?;
    run(config, &text)
}

/// Runs the daemon until SIGTERM/SIGINT and the shutdown policy are through. `config_toml` is
/// the text `config` was read from: the flight log keeps it, so a replay rebuilds the same core.
///
/// The loop runs on Zenoh's own `app` runtime (one worker unless `ZENOH_RUNTIME` says
/// otherwise), where Zenoh also sends and receives ([`super::bus::ZENOH_RUNTIME_ONE_THREAD`]): a
/// step's publications then leave together once it yields, and neither a publication nor a
/// peer's message wakes a second thread.
pub fn run(config: DaemonConfig, config_toml: &str) -> anyhow::Result<()> {
    init_tracing(&config.logging)?;
    let daemon = Daemon::start(config, config_toml)?;
    // On a worker, not the blocking main thread: waking it from the link and bus tasks then
    // needs no cross-thread hand-off in the common case.
    let task = ZRuntime::Application.spawn(daemon.run());
    ZRuntime::Application.block_on(async { task.await.context("the daemon task panicked")? })
}

fn init_tracing(logging: &LoggingConfig) -> anyhow::Result<()> {
    use tracing_subscriber::EnvFilter;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(&logging.filter));
    let registry = tracing_subscriber::registry().with(filter);
    // A subscriber already installed (slung-hil running us in-process) is kept.
    let _ = match logging.target {
        LogTarget::Stderr => registry
            .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr))
            .try_init(),
        LogTarget::Journald => registry
            .with(tracing_journald::layer().context("logging.target = journald: no journald socket")?)
            .try_init(),
    };
    Ok(())
}

/// The daemon's monotonic clock, in microseconds since start (never 0), running `rate` times as
/// fast as the system's (`[clock] rate`).
#[derive(Clone, Copy)]
struct Clock {
    start: Instant,
    rate: f64,
}

impl Clock {
    fn now_us(&self) -> u64 {
        self.us_at(Instant::now())
    }

    fn us_at(&self, t: Instant) -> u64 {
        let since = t.saturating_duration_since(self.start);
        if self.rate == 1.0 {
            since.as_micros() as u64 + 1
        } else {
            (since.as_secs_f64() * self.rate * 1e6) as u64 + 1
        }
    }

    fn instant_at(&self, t_us: u64) -> Instant {
        let us = t_us.saturating_sub(1);
        if self.rate == 1.0 {
            self.start + Duration::from_micros(us)
        } else {
            self.start + Duration::from_secs_f64(us as f64 * 1e-6 / self.rate)
        }
    }
}

struct Daemon {
    config: DaemonConfig,
    config_toml: String,
    clock: Clock,
    me: String,
}

/// Input channels. What the core takes wakes the daemon, as it dates an input by the step that
/// takes it. The rest waits for the next step: marker observations (the estimation places each
/// at its capture time, whenever it is taken), and what is only logged (peers' phases, motion
/// capture).
struct Links {
    telemetry: Receiver<Telemetry>,
    peers: Receiver<Received>,
    ground: Receiver<Received>,
    peer_markers: Receiver<Received>,
    camera: Option<CameraSocket>,
    peer_phases: Receiver<Received>,
    mocap: Receiver<Received>,
}

impl Daemon {
    fn start(config: DaemonConfig, config_toml: &str) -> anyhow::Result<Self> {
        let clock = Clock {
            start: Instant::now(),
            rate: config.clock.rate,
        };
        Ok(Self {
            me: config.core.drone_id.to_string(),
            config,
            config_toml: config_toml.to_string(),
            clock,
        })
    }

    async fn run(self) -> anyhow::Result<()> {
        let cfg = &self.config;
        let drone_id = cfg.core.drone_id;
        let mut core = Core::new(cfg.core.clone()).map_err(|e| anyhow!("core configuration: {e}"))?;
        let mut log = UlogSink::create(&cfg.log.dir, drone_id, &self.config_toml, self.clock.now_us())?;
        let bus = Bus::open(&cfg.bus).await?;
        let ids = Ids {
            drone_id,
            // CoreConfig::validate keeps it within 0..=255.
            our_component: cfg.core.offboard.source_component as u8,
            autopilot_component: cfg.core.offboard.target_component,
        };
        let (tap, tap_rx) = match &cfg.gcs {
            Some(_) => {
                let (tx, rx) = tokio::sync::mpsc::channel(gcs::TAP_QUEUE);
                (Some(tx), Some(rx))
            }
            None => (None, None),
        };
        let (mut autopilot, telemetry) = Autopilot::open(cfg.autopilot.connection.clone(), ids, tap);
        if let (Some(g), Some(rx)) = (&cfg.gcs, tap_rx) {
            gcs::spawn(g.forward.clone(), rx, autopilot.raw_sender());
        }
        let camera = match &cfg.camera {
            Some(c) => Some(CameraSocket::bind(c.listen.0, drone_id)?),
            None => None,
        };
        let mut links = Links {
            telemetry,
            peers: bus.subscribe("*", "peer_status").await?,
            ground: bus.subscribe("gcs", "ground_command").await?,
            peer_markers: bus.subscribe("*", "marker_observation").await?,
            camera,
            peer_phases: bus.subscribe("*", "flight_phase").await?,
            mocap: bus.subscribe(MOCAP_SOURCE, MOCAP_TOPIC).await?,
        };
        let mut sigterm = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
        let mut sigint = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
        let watchdog = sd_notify::watchdog_enabled();
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
        tracing::info!(drone_id, autopilot = %cfg.autopilot.connection, "slungd ready");

        let marker_camera = cfg.camera.as_ref().map(|c| c.marker_camera());
        let mut estimation = Estimation::new(&cfg.core, marker_camera.as_ref(), &cfg.estimator);
        if !estimation.is_available() {
            tracing::warn!(
                drones = cfg.core.drones,
                max = crate::estimator::MAX_DRONES,
                "more drones than the estimator handles: no load estimate"
            );
        }
        // Goes out with the steps, as the core's periodic outputs do.
        let mut estimates = Cadence::at_hz(cfg.estimator.publish_rate_hz);
        let mut sync_tick = tokio::time::interval(Duration::from_secs_f64(cfg.log.sync_interval_s));
        let mut watchdog_tick = tokio::time::interval(watchdog.map_or(Duration::from_secs(3600), |w| w / 2));
        for t in [&mut sync_tick, &mut watchdog_tick] {
            t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        }

        let mut inputs = Inputs::default();
        // What arrived for the estimation since the last step (see `Estimation::take`).
        let mut estimation_inputs: Vec<AnyMessage> = Vec::new();
        let mut wake_us = 0u64;
        let mut ap_clock = AutopilotClock::default();
        let mut latency = Latency::default();
        let mut stop_deadline: Option<Instant> = None;

        loop {
            let wake = self.clock.instant_at(wake_us);
            let mut stop = false;
            tokio::select! {
                _ = sigterm.recv() => stop = true,
                _ = sigint.recv() => stop = true,
                Some(t) = links.telemetry.recv() => {
                    self.telemetry(t, &mut inputs, &mut ap_clock, &mut latency, &mut estimation_inputs, &mut log);
                }
                Some(r) = links.peers.recv() => self.peer(r, &mut inputs, &mut estimation_inputs, &mut log),
                Some(r) = links.ground.recv() => self.ground(r, &mut inputs, &mut log),
                _ = sync_tick.tick() => {
                    if let Err(e) = log.sync() {
                        tracing::error!(error = %e, "flight log sync failed");
                    }
                }
                _ = watchdog_tick.tick(), if watchdog.is_some() => {
                    let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
                }
                _ = tokio::time::sleep_until(wake.into()) => {}
            }
            // The step's time: what waited for it is aged by the wait.
            let now_us = self.clock.now_us();
            // Everything else already waiting goes into the same step.
            while let Ok(t) = links.telemetry.try_recv() {
                self.telemetry(
                    t,
                    &mut inputs,
                    &mut ap_clock,
                    &mut latency,
                    &mut estimation_inputs,
                    &mut log,
                );
            }
            while let Ok(r) = links.peers.try_recv() {
                self.peer(r, &mut inputs, &mut estimation_inputs, &mut log);
            }
            while let Ok(r) = links.ground.try_recv() {
                self.ground(r, &mut inputs, &mut log);
            }
            while let Ok(r) = links.peer_markers.try_recv() {
                self.peer_marker(r, now_us, &mut estimation_inputs, &mut log);
            }
            while let Some(o) = links.camera.as_mut().and_then(CameraSocket::try_recv) {
                self.own_marker(o, now_us, &ap_clock, &bus, &mut estimation_inputs, &mut log)
                    .await;
            }
            while let Ok(r) = links.peer_phases.try_recv() {
                self.peer_phase(r, &mut log);
            }
            while let Ok(r) = links.mocap.try_recv() {
                self.mocap(r, &mut log);
            }

            if stop && stop_deadline.is_none() {
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
                if core.airborne() {
                    let command = match cfg.shutdown.airborne {
                        AirborneShutdown::Hold => GroundCommand::Hold,
                        AirborneShutdown::Land => GroundCommand::Land,
                    };
                    tracing::warn!(
                        ?command,
                        timeout_s = cfg.shutdown.timeout_s,
                        "signal while airborne: shutdown policy"
                    );
                    let policy = slung_proto::msg::GroundCommand {
                        timestamp: self.clock.now_us(),
                        target_drone: drone_id,
                        command: command.code(),
                    };
                    self.accept(AnyMessage::GroundCommand(policy), &mut inputs, &mut log);
                    stop_deadline = Some(Instant::now() + Duration::from_secs_f64(cfg.shutdown.timeout_s));
                } else {
                    tracing::info!("signal on the ground: stopping");
                    break;
                }
            } else if stop {
                tracing::warn!("second signal: stopping now");
                break;
            }
            if let Some(deadline) = stop_deadline {
                if !core.airborne() {
                    tracing::info!("landed: stopping");
                    break;
                }
                if Instant::now() >= deadline {
                    tracing::error!("shutdown timeout while airborne: stopping anyway");
                    break;
                }
            }

            // The estimation takes what arrived at the step's time, as the core does, so the
            // log's core_step times replay it too; the estimate is logged after those inputs.
            let refused = |e| tracing::debug!(error = %e, "marker observation refused");
            if let Some(e) = estimation.step(now_us, estimation_inputs.drain(..), estimates.take(now_us), refused) {
                self.accept(AnyMessage::LoadPoseEstimate(e), &mut inputs, &mut log);
                self.publish(&bus, &e).await;
            }
            // Marks which logged inputs this step read: what makes the log replayable.
            log.log(&AnyMessage::CoreStep(CoreStep { timestamp: now_us }), 0);
            let out = core.step(now_us, &inputs);
            inputs = Inputs::default();
            // At least 100 us (no busy loop), at most 100 ms (signals and shutdown are checked here).
            wake_us = out
                .next_wake_us
                .min(estimates.deadline_us())
                .clamp(now_us + 100, now_us + 100_000);

            for message in out.messages() {
                let multi_id = match message {
                    AnyMessage::PeerStatus(_) | AnyMessage::FlightPhase(_) => drone_id,
                    _ => 0,
                };
                log.log(&message, multi_id);
                let framed = autopilot.output(&message);
                match message {
                    AnyMessage::TrajectorySetpoint(sp) => {
                        if framed {
                            latency.setpoint_out(Instant::now());
                        }
                        self.publish(&bus, &sp).await;
                    }
                    AnyMessage::PeerStatus(s) => self.publish(&bus, &s).await,
                    AnyMessage::FlightPhase(p) => self.publish(&bus, &p).await,
                    AnyMessage::FormationReference(f) => self.publish(&bus, &f).await,
                    _ => {}
                }
            }
            if out.heartbeat {
                autopilot.heartbeat();
            }
            for e in &out.events {
                event(e, now_us, &mut log);
            }
            if out.events_dropped > 0 {
                tracing::warn!(dropped = out.events_dropped, "core events dropped");
            }
        }

        if let (Some(newest), Some(first)) = (latency.from_newest(), latency.from_first()) {
            tracing::info!(
                p50_us = newest.p50_us,
                p99_us = newest.p99_us,
                from_first_p50_us = first.p50_us,
                from_first_p99_us = first.p99_us,
                samples = newest.samples,
                "telemetry-in to setpoint-out latency, from the newest position (and from the first since the last setpoint)"
            );
        }
        let path = log.path().to_path_buf();
        log.close()?;
        tracing::info!(path = %path.display(), "flight log closed");
        bus.close().await?;
        Ok(())
    }

    async fn publish<M: slung_proto::Message>(&self, bus: &Bus, message: &M) {
        if let Err(e) = bus.publish(&self.me, message).await {
            tracing::warn!(error = %e, "bus publish failed");
        }
    }

    /// Logs a message the core takes and files it for the next step (see [`Inputs::accept`]).
    fn accept(&self, message: AnyMessage, inputs: &mut Inputs, log: &mut UlogSink) {
        let multi_id = match message {
            AnyMessage::PeerStatus(s) => s.drone_id,
            _ => 0,
        };
        log.log(&message, multi_id);
        match inputs.accept(&message, self.config.core.drone_id) {
            Accepted::Taken => {
                if let AnyMessage::GroundCommand(g) = message {
                    tracing::info!(command = ?GroundCommand::from_code(g.command), "ground command");
                }
            }
            Accepted::NotAnInput | Accepted::NotForUs => {}
            Accepted::UnknownCommand(code) => tracing::warn!(command = code, "unknown ground command ignored"),
            Accepted::Full => tracing::warn!(topic = message.topic(), "more of these than one step takes: dropped"),
        }
    }

    fn telemetry(
        &self,
        t: Telemetry,
        inputs: &mut Inputs,
        ap_clock: &mut AutopilotClock,
        latency: &mut Latency,
        estimation_inputs: &mut Vec<AnyMessage>,
        log: &mut UlogSink,
    ) {
        let now_us = self.clock.now_us();
        let stamped = match &t {
            Telemetry::LocalPosition(p) => Some(p.timestamp),
            Telemetry::Odometry(o) => Some(o.timestamp),
            Telemetry::Attitude(a) => Some(a.timestamp),
            Telemetry::Status(_) | Telemetry::LandDetected(_) | Telemetry::Battery(_) | Telemetry::Ack(_) => None,
        };
        if let Some(autopilot_us) = stamped {
            ap_clock.saw(autopilot_us, now_us);
        }
        // A position is what a setpoint answers.
        if matches!(t, Telemetry::LocalPosition(_) | Telemetry::Odometry(_)) {
            latency.telemetry_in(Instant::now());
        }
        let message = AnyMessage::from(t);
        estimation_inputs.push(message);
        self.accept(message, inputs, log);
    }

    fn peer(&self, r: Received, inputs: &mut Inputs, estimation_inputs: &mut Vec<AnyMessage>, log: &mut UlogSink) {
        if r.source == self.me {
            return;
        }
        if let AnyMessage::PeerStatus(_) = r.message {
            estimation_inputs.push(r.message);
            self.accept(r.message, inputs, log);
        }
    }

    fn ground(&self, r: Received, inputs: &mut Inputs, log: &mut UlogSink) {
        if let AnyMessage::GroundCommand(_) = r.message {
            self.accept(r.message, inputs, log);
        }
    }

    /// A peer's marker observation, taken at the step `now_us`: its age (`timestamp -
    /// timestamp_sample`, on the peer's clock) grows by the time it waited here, so the
    /// estimation places the capture where it was. Logged so, which the replay then takes as is.
    fn peer_marker(&self, r: Received, now_us: u64, estimation_inputs: &mut Vec<AnyMessage>, log: &mut UlogSink) {
        if r.source == self.me {
            return;
        }
        let AnyMessage::MarkerObservation(o) = r.message else {
            return;
        };
        let o = waited(o, now_us.saturating_sub(self.clock.us_at(r.arrived)));
        let message = AnyMessage::MarkerObservation(o);
        log.log(&message, o.drone_id);
        estimation_inputs.push(message);
    }

    /// The load's motion-capture pose, where a lab streams one: logged stamped with its arrival
    /// on our clock, as the estimates are, so a replay can score the estimation against it.
    /// Nothing on board uses it.
    fn mocap(&self, r: Received, log: &mut UlogSink) {
        let AnyMessage::VehicleOdometry(mut o) = r.message else {
            return;
        };
        let arrived_us = self.clock.us_at(r.arrived);
        (o.timestamp, o.timestamp_sample) = (arrived_us, arrived_us);
        log.log_on(MOCAP_TOPIC, &AnyMessage::VehicleOdometry(o), 0);
    }

    fn peer_phase(&self, r: Received, log: &mut UlogSink) {
        if r.source == self.me {
            return;
        }
        let AnyMessage::FlightPhase(p) = r.message else { return };
        log.log(&AnyMessage::FlightPhase(p), p.drone_id);
    }

    async fn own_marker(
        &self,
        mut o: MarkerObservation,
        now_us: u64,
        ap_clock: &AutopilotClock,
        bus: &Bus,
        estimation_inputs: &mut Vec<AnyMessage>,
        log: &mut UlogSink,
    ) {
        // Its age is timestamp - timestamp_sample, both on our autopilot's clock, for the peers
        // and for our own estimation alike.
        ap_clock.stamp_publication(&mut o, now_us);
        let message = AnyMessage::MarkerObservation(o);
        log.log(&message, o.drone_id);
        estimation_inputs.push(message);
        self.publish(bus, &o).await;
    }
}

fn event(e: &Event, now_us: u64, log: &mut UlogSink) {
    let text = format!("{e:?}");
    match (e.level(), e) {
        (_, Event::PhaseChanged { from, to, reason }) => {
            tracing::info!(from = from.name(), to = to.name(), reason, "phase change");
        }
        (Level::Info, _) => tracing::info!(event = %text, "core"),
        (Level::Warn, _) => tracing::warn!(event = %text, "core"),
        (Level::Error, _) => tracing::error!(event = %text, "core"),
    }
    let level = match e.level() {
        Level::Info => 6,
        Level::Warn => 4,
        Level::Error => 3,
    };
    log.text(level, now_us, &text);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_faster_clock_counts_faster_and_maps_back_to_the_same_instant() {
        let start = Instant::now();
        let one = Clock { start, rate: 1.0 };
        let two = Clock { start, rate: 2.0 };
        let later = start + Duration::from_millis(1500);
        assert_eq!(one.us_at(later), 1_500_001);
        assert_eq!(two.us_at(later), 3_000_001);
        for clock in [one, two] {
            let back = clock.instant_at(clock.us_at(later));
            assert!(
                back.max(later) - back.min(later) < Duration::from_micros(1),
                "{:?}",
                back - start
            );
        }
    }
}
