//! The world flown by real PX4 autopilots through PX4's MAVLink simulator interface.
//!
//! Each step (4 ms, the 250 Hz IMU PX4's SITL expects) the world integrates under the motor
//! outputs PX4 sent last, then every autopilot gets its drone's sensors stamped with the world's
//! time, and, in lockstep, the fleet waits for each autopilot's HIL_ACTUATOR_CONTROLS answer:
//! PX4's clock follows the stamps, so PX4 and the world advance together, as fast as the slowest
//! autopilot allows, or paced to a speed factor. Before an autopilot's first answer (PX4 still
//! booting) nothing is waited for. Without lockstep (a Pixhawk in HITL runs on its own clock) the
//! fleet paces itself to the wall clock and takes whatever answers have come.

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;

use super::sensors::{HilSensors, Home, SensorNoise};
use super::transport::{Transport, sitl_port};
use crate::px4::frame::{Encoder, FrameDecoder, Received};
use crate::px4::links::frame_len;
use crate::px4::truth::{AutopilotTruth, Truth};
use crate::world::{RigidBody, World};

/// One simulator step: PX4 SITL's IMU rate (`IMU_INTEG_RATE` 250 Hz in `px4-rc.simulator`).
pub const STEP_US: u64 = 4000;
/// The simulator's own MAVLink identity (PX4 takes HIL messages from any sender).
const SIM_SYSTEM_ID: u8 = 254;
const SIM_COMPONENT_ID: u8 = 1;
/// MAV_MODE_FLAG_SAFETY_ARMED in HIL_ACTUATOR_CONTROLS.mode.
const MODE_ARMED: u8 = 128;

#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    #[error(
        "{name}: did not connect to the simulator within {seconds:.0} s (PX4 connects to TCP 127.0.0.1:{port}; see its log)"
    )]
    NeverConnected { name: String, port: u16, seconds: f64 },
    #[error("{name}: listening on its simulator port: {source}")]
    Listen {
        name: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{name}: the simulator link closed: {source}")]
    Closed {
        name: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{name}: nothing heard on the simulator link for {seconds:.0} s")]
    Silent { name: String, seconds: f64 },
    #[error("{name} flies drone {drone}, but the world has {drones}")]
    NoSuchDrone { name: String, drone: usize, drones: usize },
}

/// How the fleet keeps time with its autopilots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Wait for every autopilot's answer each step (PX4 SITL); off for HITL.
    pub lockstep: bool,
    /// Simulated seconds per wall second at most; `None`: as fast as the autopilots answer.
    /// Without lockstep the fleet always runs at 1.
    pub speed: Option<f64>,
    /// How long one answer is waited for before the step goes on without it.
    pub answer_timeout: Duration,
    /// An autopilot silent this long, once it has answered, has failed.
    pub silence_timeout: Duration,
    /// How long a booting autopilot may take to send its first answer.
    pub boot_timeout: Duration,
}

impl Timing {
    pub fn lockstep(speed: Option<f64>) -> Self {
        Self {
            lockstep: true,
            speed,
            answer_timeout: Duration::from_millis(500),
            silence_timeout: Duration::from_secs(5),
            boot_timeout: Duration::from_secs(60),
        }
    }

    pub fn realtime() -> Self {
        Self {
            lockstep: false,
            speed: Some(1.0),
            ..Self::lockstep(None)
        }
    }
}

/// Counts for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct SitlStats {
    pub steps: u64,
    /// HIL_ACTUATOR_CONTROLS received, from all autopilots.
    pub answers: u64,
    /// Steps that went on without an autopilot's answer.
    pub answers_missed: u64,
}

/// Where an autopilot's other traffic (its telemetry, a ground station's commands) goes: whole
/// MAVLink frames to and from a UDP peer, as jMAVSim's `-qgc` does for a Pixhawk in HITL.
pub struct Forward {
    socket: UdpSocket,
    peer: SocketAddr,
    splitter: FrameSplitter,
}

impl Forward {
    /// Sends to `peer` from an ephemeral port and takes what comes back from anyone.
    pub fn to(peer: SocketAddr) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(("0.0.0.0", 0))?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            peer,
            splitter: FrameSplitter::default(),
        })
    }
}

/// Cuts a byte stream into whole MAVLink 1 and 2 frames (checksums are the receiver's to check).
#[derive(Debug, Default)]
struct FrameSplitter {
    buf: Vec<u8>,
}

impl FrameSplitter {
    fn push(&mut self, bytes: &[u8], mut frame: impl FnMut(&[u8])) {
        self.buf.extend_from_slice(bytes);
        let mut start = 0;
        while start < self.buf.len() {
            let b = &self.buf[start..];
            if !matches!(b[0], 0xFD | 0xFE) {
                start += 1;
                continue;
            }
            let Some(len) = frame_len(b).filter(|len| *len <= b.len()) else {
                break;
            };
            frame(&b[..len]);
            start += len;
        }
        self.buf.drain(..start);
    }
}

fn closed(name: &str, source: std::io::Error) -> SitlError {
    SitlError::Closed {
        name: name.to_string(),
        source,
    }
}

/// One autopilot on the other end of a simulator link.
pub struct Autopilot {
    name: String,
    drone: usize,
    transport: Transport,
    decoder: FrameDecoder,
    encoder: Encoder,
    forward: Option<Forward>,
    armed: bool,
    controls: [f64; 4],
    /// In lockstep: the sensor time stamp whose answer is awaited (PX4 stamps its answer with
    /// its clock, which that sensor message set, so an answer at or after it is the one).
    awaiting_us: Option<u64>,
    /// HIL_ACTUATOR_CONTROLS received; none yet means PX4 is still booting.
    answers: u64,
    /// Its link closed while the fleet was stopping (PX4 shutting down): skipped from then on.
    gone: bool,
    connected_at: Instant,
    last_heard: Instant,
}

impl Autopilot {
    /// `name` says which autopilot it is in errors ("PX4 instance 0"); it flies world drone
    /// `drone` (0-based).
    pub fn new(name: impl Into<String>, drone: usize, transport: Transport) -> Self {
        let now = Instant::now();
        Self {
            name: name.into(),
            drone,
            transport,
            decoder: FrameDecoder::new(),
            encoder: Encoder::new(SIM_SYSTEM_ID, SIM_COMPONENT_ID),
            forward: None,
            armed: false,
            controls: [0.0; 4],
            awaiting_us: None,
            answers: 0,
            gone: false,
            connected_at: now,
            last_heard: now,
        }
    }

    pub fn with_forward(mut self, forward: Forward) -> Self {
        self.forward = Some(forward);
        self
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The motor outputs last received (0..1).
    pub fn controls(&self) -> [f64; 4] {
        self.controls
    }

    /// Reads what has arrived; takes actuator answers, forwards the rest.
    fn poll(&mut self, buf: &mut [u8], received: &mut Vec<Received>) -> Result<(), SitlError> {
        loop {
            let n = self.transport.recv(buf).map_err(|e| closed(&self.name, e))?;
            if n == 0 {
                break;
            }
            self.last_heard = Instant::now();
            if let Some(f) = &mut self.forward {
                let (socket, peer) = (&f.socket, f.peer);
                f.splitter.push(&buf[..n], |frame| {
                    // A ground station that is not there loses the telemetry, as over radio.
                    let _ = socket.send_to(frame, peer);
                });
            }
            received.clear();
            self.decoder.push(&buf[..n], None, received);
            for r in received.iter() {
                if let MavMessage::HIL_ACTUATOR_CONTROLS(a) = &r.message {
                    self.armed = a.mode.bits() & MODE_ARMED != 0;
                    for (c, v) in self.controls.iter_mut().zip(a.controls) {
                        *c = f64::from(v).clamp(0.0, 1.0);
                    }
                    self.answers += 1;
                    if self.awaiting_us.is_some_and(|t| a.time_usec >= t) {
                        self.awaiting_us = None;
                    }
                }
            }
        }
        if let Some(f) = &mut self.forward {
            while let Ok((n, from)) = f.socket.recv_from(buf) {
                f.peer = from;
                self.transport.send(&buf[..n]).map_err(|e| closed(&self.name, e))?;
            }
        }
        Ok(())
    }

    fn check_alive(&self, timing: &Timing) -> Result<(), SitlError> {
        let (since, limit) = if self.answers > 0 {
            (self.last_heard.elapsed(), timing.silence_timeout)
        } else {
            (self.connected_at.elapsed(), timing.boot_timeout)
        };
        if since > limit {
            return Err(SitlError::Silent {
                name: self.name.clone(),
                seconds: since.as_secs_f64(),
            });
        }
        Ok(())
    }
}

/// Accepts each PX4 SITL instance on its bound simulator port; the k-th listener's instance flies
/// drone `k`. Bind first ([`listen_for_instances`]), then start PX4, then accept.
pub fn accept_instances(
    listeners: Vec<(u16, std::net::TcpListener)>,
    timeout: Duration,
) -> Result<Vec<Autopilot>, SitlError> {
    let deadline = Instant::now() + timeout;
    let mut out = Vec::new();
    for (k, (instance, listener)) in listeners.into_iter().enumerate() {
        let name = format!("PX4 instance {instance}");
        let left = deadline.saturating_duration_since(Instant::now());
        let transport = Transport::accept(&listener, left).map_err(|_| SitlError::NeverConnected {
            name: name.clone(),
            port: sitl_port(instance).unwrap_or(0),
            seconds: timeout.as_secs_f64(),
        })?;
        out.push(Autopilot::new(name, k, transport));
    }
    Ok(out)
}

/// Binds the simulator ports of PX4 SITL instances `first..first + count`.
pub fn listen_for_instances(first: u16, count: u16) -> Result<Vec<(u16, std::net::TcpListener)>, SitlError> {
    (first..first + count)
        .map(|i| {
            Transport::listen_for_instance(i)
                .map(|l| (i, l))
                .map_err(|source| SitlError::Listen {
                    name: format!("PX4 instance {i}"),
                    source,
                })
        })
        .collect()
}

/// The world and the autopilots flying it.
pub struct SitlFleet {
    world: World,
    autopilots: Vec<Autopilot>,
    sensors: HilSensors,
    /// `effects.sensor_latency_s` in steps, and each drone's states over it (newest last): PX4's
    /// sensors read the drone as it was then, so its EKF lags the truth.
    latency_steps: usize,
    history: Vec<VecDeque<RigidBody>>,
    timing: Timing,
    time_us: u64,
    started: Option<(Instant, u64)>,
    /// The autopilots are being shut down: a link that closes is no error.
    stopping: bool,
    stats: SitlStats,
    buf: Vec<u8>,
    messages: Vec<MavMessage>,
    received: Vec<Received>,
    bytes: Vec<u8>,
}

impl SitlFleet {
    pub fn new(world: World, autopilots: Vec<Autopilot>, timing: Timing) -> Result<Self, SitlError> {
        let drones = world.drone_count();
        if let Some(ap) = autopilots.iter().find(|a| a.drone >= drones) {
            return Err(SitlError::NoSuchDrone {
                name: ap.name.clone(),
                drone: ap.drone + 1,
                drones,
            });
        }
        let unix_start_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let cfg = world.config();
        let sensors = HilSensors::new(
            drones,
            Home::PX4_DEFAULT,
            SensorNoise::PIXHAWK,
            cfg.gravity_m_s2,
            cfg.seed ^ 0x5177,
            unix_start_us,
        );
        let latency_steps = (cfg.sensors.odometry_latency_s * 1e6 / STEP_US as f64).round() as usize;
        Ok(Self {
            time_us: world.time_us(),
            history: vec![VecDeque::with_capacity(latency_steps + 1); drones],
            latency_steps,
            world,
            autopilots,
            sensors,
            timing,
            started: None,
            stopping: false,
            stats: SitlStats::default(),
            buf: vec![0u8; 16 * 1024],
            messages: Vec::new(),
            received: Vec::new(),
            bytes: Vec::new(),
        })
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    pub fn autopilots(&self) -> &[Autopilot] {
        &self.autopilots
    }

    /// Simulated time, µs: the autopilots' clock in lockstep.
    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    pub fn stats(&self) -> SitlStats {
        self.stats
    }

    /// From now on an autopilot that closes its link (PX4 shutting down) drops out of the fleet
    /// instead of stopping it. PX4 in lockstep needs its clock to advance to shut down, so the
    /// fleet keeps stepping while it does.
    pub fn set_stopping(&mut self) {
        self.stopping = true;
    }

    /// Whether every autopilot has closed its link.
    pub fn all_gone(&self) -> bool {
        self.autopilots.iter().all(|a| a.gone)
    }

    /// One step: physics under the last motor outputs, sensors out, answers in.
    pub fn step(&mut self) -> Result<(), SitlError> {
        let (wall0, sim0) = *self.started.get_or_insert((Instant::now(), self.time_us));
        for ap in &self.autopilots {
            self.world.set_actuators(ap.drone, Some(ap.controls));
            self.world.set_armed(ap.drone, ap.armed);
        }
        let t = self.time_us + STEP_US;
        self.world.run_until(t as f64 * 1e-6);
        self.time_us = t;
        // PX4's EKF makes the drones' odometry; the world's own estimate is not wanted here.
        let out = self.world.outputs_mut();
        out.odometry.clear();
        out.load_imu.clear();
        out.load_truth.clear();
        let dt_s = STEP_US as f64 * 1e-6;
        for ap in self.autopilots.iter_mut().filter(|a| !a.gone) {
            self.messages.clear();
            let truth = self.world.drone(ap.drone);
            let sensed = if self.latency_steps == 0 {
                truth
            } else {
                let past = &mut self.history[ap.drone];
                past.push_back(truth.clone());
                if past.len() > self.latency_steps + 1 {
                    past.pop_front();
                }
                past.front().unwrap_or(truth)
            };
            self.sensors
                .sample(ap.drone, t, sensed, truth, dt_s, &mut self.messages);
            self.bytes.clear();
            for m in &self.messages {
                ap.encoder.push(m, None, &mut self.bytes);
            }
            match ap.transport.send(&self.bytes) {
                Ok(()) => ap.awaiting_us = (self.timing.lockstep && ap.answers > 0).then_some(t),
                Err(_) if self.stopping => ap.gone = true,
                Err(e) => return Err(closed(&ap.name, e)),
            }
        }
        self.collect_answers()?;
        self.stats.steps += 1;
        if let Some(speed) = self.timing.speed.filter(|s| *s > 0.0) {
            let due = wall0 + Duration::from_secs_f64((t - sim0) as f64 * 1e-6 / speed);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        Ok(())
    }

    fn collect_answers(&mut self) -> Result<(), SitlError> {
        let deadline = Instant::now() + self.timing.answer_timeout;
        loop {
            for ap in self.autopilots.iter_mut().filter(|a| !a.gone) {
                let polled = ap
                    .poll(&mut self.buf, &mut self.received)
                    .and_then(|()| ap.check_alive(&self.timing));
                match polled {
                    Ok(()) => {}
                    Err(_) if self.stopping => {
                        ap.gone = true;
                        ap.awaiting_us = None;
                    }
                    Err(e) => return Err(e),
                }
            }
            if self.autopilots.iter().all(|a| a.awaiting_us.is_none()) {
                break;
            }
            if Instant::now() >= deadline {
                for ap in self.autopilots.iter_mut().filter(|a| a.awaiting_us.is_some()) {
                    ap.awaiting_us = None;
                    self.stats.answers_missed += 1;
                }
                break;
            }
            std::thread::sleep(Duration::from_micros(50));
        }
        self.stats.answers = self.autopilots.iter().map(|a| a.answers).sum();
        Ok(())
    }

    /// The world's true state, with each drone's arming as its autopilot reports it (the
    /// simulator link does not carry PX4's navigation state).
    pub fn truth(&self) -> Truth {
        Truth::of_world(&self.world, self.time_us, |i| AutopilotTruth {
            armed: self.autopilots.iter().any(|a| a.drone == i && a.armed),
            ..AutopilotTruth::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::px4::frame::{Encoder, FrameDecoder};
    use crate::world::{Scenario, WorldConfig};
    use mavlink::dialects::common::{HIL_ACTUATOR_CONTROLS_DATA, HilActuatorControlsFlags, MavModeFlag};
    use std::io::{Read, Write};
    use std::net::TcpStream;

    fn one_drone_world() -> World {
        world_with("")
    }

    fn world_with(effects: &str) -> World {
        let text = format!("[mission]\ndrones = 1\n[world]\nload_mass_kg = 0.2\nstart = \"ground\"\n{effects}");
        let scenario = Scenario::from_toml_str(&text, "fleet.rs").unwrap();
        World::new(WorldConfig::from_scenario(&scenario)).unwrap()
    }

    /// Flies at full thrust for 2 s after the first answer; the GNSS altitude's lag behind the
    /// truth in the last 0.5 s, m.
    fn gnss_lag_climbing(world: World) -> f64 {
        let (port, l) = listener();
        let px4 = fake_px4(port, 1.0, usize::MAX, true);
        let ap = Autopilot::new("fake PX4", 0, Transport::accept(&l, Duration::from_secs(5)).unwrap());
        let mut fleet = SitlFleet::new(world, vec![ap], Timing::lockstep(None)).unwrap();
        step_until_answered(&mut fleet);
        for _ in 0..500 {
            fleet.step().unwrap();
        }
        drop(fleet);
        let (_, altitudes) = px4.join().unwrap();
        let last: Vec<f64> = altitudes
            .iter()
            .rev()
            .take(5)
            .map(|(g, t)| f64::from(t - g) * 1e-3)
            .collect();
        last.iter().sum::<f64>() / last.len() as f64
    }

    #[test]
    fn sensor_latency_delays_what_px4_senses_and_not_the_truth() {
        let none = gnss_lag_climbing(one_drone_world());
        let lagged = gnss_lag_climbing(world_with("[effects]\nsensor_latency_s = 0.1\n"));
        // RTK noise of 1 cm without latency; climbing at 5-10 m/s, 0.1 s is half a metre or more.
        assert!(none.abs() < 0.05, "{none}");
        assert!(lagged > 0.4, "{lagged}");
    }

    /// What the stand-in PX4 saw: the sensor stamps it answered, and each GNSS altitude beside
    /// the ground truth's of the same step (mm above sea level).
    type Seen = (Vec<u64>, Vec<(i32, i32)>);

    /// A stand-in for PX4's simulator_mavlink: connects, and answers the first `answers`
    /// HIL_SENSOR with armed motor outputs `u`; then hangs up, or with `stay` reads on until the
    /// fleet hangs up.
    fn fake_px4(port: u16, u: f32, answers: usize, stay: bool) -> std::thread::JoinHandle<Seen> {
        std::thread::spawn(move || {
            let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
            let (mut dec, mut enc) = (FrameDecoder::new(), Encoder::new(1, 1));
            let (mut buf, mut got, mut stamps) = ([0u8; 4096], Vec::new(), Vec::new());
            let (mut gps_alt, mut altitudes) = (None, Vec::new());
            loop {
                let n = s.read(&mut buf).unwrap_or(0);
                if n == 0 || (!stay && stamps.len() >= answers) {
                    break;
                }
                got.clear();
                dec.push(&buf[..n], None, &mut got);
                for r in &got {
                    match &r.message {
                        MavMessage::HIL_GPS(g) => gps_alt = Some(g.alt),
                        MavMessage::HIL_STATE_QUATERNION(q) => {
                            if let Some(alt) = gps_alt.take() {
                                altitudes.push((alt, q.alt));
                            }
                        }
                        _ => {}
                    }
                    if let (MavMessage::HIL_SENSOR(h), true) = (&r.message, stamps.len() < answers) {
                        stamps.push(h.time_usec);
                        let mut controls = [0.0f32; 16];
                        controls[..4].fill(u);
                        let answer = MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
                            time_usec: h.time_usec,
                            flags: HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
                            controls,
                            mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                        });
                        let mut out = Vec::new();
                        enc.push(&answer, None, &mut out);
                        s.write_all(&out).unwrap();
                    }
                }
            }
            (stamps, altitudes)
        })
    }

    fn listener() -> (u16, std::net::TcpListener) {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        (l.local_addr().unwrap().port(), l)
    }

    /// Steps until the autopilots have answered once (the fake connects in its own time).
    fn step_until_answered(fleet: &mut SitlFleet) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while fleet.stats().answers == 0 {
            assert!(Instant::now() < deadline, "no answer");
            fleet.step().unwrap();
        }
    }

    #[test]
    fn lockstep_waits_for_each_answer_and_full_thrust_lifts_the_drone() {
        let (port, l) = listener();
        let px4 = fake_px4(port, 1.0, usize::MAX, true);
        let ap = Autopilot::new("fake PX4", 0, Transport::accept(&l, Duration::from_secs(5)).unwrap());
        let mut fleet = SitlFleet::new(one_drone_world(), vec![ap], Timing::lockstep(None)).unwrap();
        step_until_answered(&mut fleet);
        let (z0, answers0, steps0) = (
            fleet.world().drone(0).pos_ned_m.z,
            fleet.stats().answers,
            fleet.stats().steps,
        );
        for _ in 0..500 {
            fleet.step().unwrap();
        }
        let stats = fleet.stats();
        let climbed = z0 - fleet.world().drone(0).pos_ned_m.z;
        let armed = fleet.autopilots()[0].armed();
        drop(fleet);
        let (stamps, _) = px4.join().unwrap();
        // PX4's clock: one stamp per 4 ms step, none skipped or repeated.
        assert!(stamps.len() as u64 >= 500 && stamps.len() as u64 <= steps0 + 500);
        assert!(stamps.windows(2).all(|w| w[1] - w[0] == STEP_US), "{:?}", &stamps[..5]);
        assert!(armed);
        // In lockstep every step waited for its own answer: each sensor stamp was answered (those
        // sent before the first answer came late) and none was given up on.
        assert!(stats.answers > answers0 + 490, "{stats:?}");
        assert_eq!(stats.answers, stats.steps, "{stats:?}");
        assert_eq!(stats.answers_missed, 0);
        // 34 N against 21 N of weight (and the 0.2 kg load once lifted) for 2 s.
        assert!(climbed > 5.0, "climbed {climbed} m");
    }

    #[test]
    fn an_autopilot_that_hangs_up_is_named() {
        let (port, l) = listener();
        let px4 = fake_px4(port, 0.0, 3, false);
        let ap = Autopilot::new(
            "PX4 instance 7",
            0,
            Transport::accept(&l, Duration::from_secs(5)).unwrap(),
        );
        let mut fleet = SitlFleet::new(one_drone_world(), vec![ap], Timing::lockstep(None)).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let err = loop {
            if let Err(e) = fleet.step() {
                break e;
            }
            assert!(Instant::now() < deadline, "the closed link is an error");
        };
        px4.join().unwrap();
        let text = err.to_string();
        assert!(text.starts_with("PX4 instance 7: the simulator link closed"), "{text}");
    }

    #[test]
    fn an_autopilot_that_never_connects_is_named_with_its_port() {
        let listeners = vec![(3, std::net::TcpListener::bind("127.0.0.1:0").unwrap())];
        let err = accept_instances(listeners, Duration::from_millis(100)).err().unwrap();
        let text = err.to_string();
        assert!(
            text.contains("PX4 instance 3") && text.contains("127.0.0.1:4563"),
            "{text}"
        );
    }

    #[test]
    fn a_stopping_fleet_lets_autopilots_go() {
        let (port, l) = listener();
        let px4 = fake_px4(port, 0.0, 3, false);
        let ap = Autopilot::new(
            "PX4 instance 0",
            0,
            Transport::accept(&l, Duration::from_secs(5)).unwrap(),
        );
        let mut fleet = SitlFleet::new(one_drone_world(), vec![ap], Timing::lockstep(None)).unwrap();
        fleet.set_stopping();
        let deadline = Instant::now() + Duration::from_secs(10);
        while !fleet.all_gone() {
            assert!(Instant::now() < deadline, "the hang-up was never taken");
            fleet.step().unwrap();
        }
        px4.join().unwrap();
    }

    #[test]
    fn splitter_yields_whole_frames_across_reads_and_skips_noise() {
        let v2 = |len: u8| {
            let mut f = vec![0xFD, len, 0, 0, 0, 1, 1, 0, 0, 0];
            f.extend(std::iter::repeat_n(7u8, usize::from(len) + 2));
            f
        };
        let (a, b) = (v2(3), v2(5));
        let mut stream = vec![0x00, 0x42];
        stream.extend(&a);
        stream.extend(&b);
        let mut s = FrameSplitter::default();
        let mut frames = Vec::new();
        let (first, second) = stream.split_at(9);
        s.push(first, |f| frames.push(f.to_vec()));
        assert!(frames.is_empty());
        s.push(second, |f| frames.push(f.to_vec()));
        assert_eq!(frames, vec![a, b]);
    }
}
