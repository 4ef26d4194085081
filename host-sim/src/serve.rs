//! `slung-sim serve` (DESIGN.md §6) and `slung-sim serve-bench`.
//!
//! `serve` builds one world with N drones, gives each an emulated PX4 autopilot (system id i,
//! component 1) on a pseudo-terminal (`--pty-dir DIR`, with the symlink `DIR/vehicle<i>`) or on
//! UDP (`--udp PORT`: vehicle i sends to 127.0.0.1:PORT+i-1 and answers whoever replies), prints
//! `{"vehicle":i,"sysid":i,"link":".."}` per vehicle and serves until SIGINT or SIGTERM.
//!
//! # Control lines on stdin
//!
//! One command per line; each answer is one line on stdout (after the vehicle lines).
//! - `step SECONDS` (lockstep only): advance simulated time, answer `ok TIME_US`.
//! - `time`: answer `time TIME_US`.
//! - `rc I posctl` / `rc I offboard`: the pilot of vehicle I flips the RC mode switch out of
//!   OFFBOARD into POSCTL, or back; answer `ok changed` or `ok unchanged` (e.g. no setpoint stream).
//! - `cut I SECONDS`: vehicle I's link drops everything, both ways, for SECONDS; answer `ok`.
//! - `truth`: answer one JSON line, [`crate::px4::Truth`]: `{"time_us","load":{..},"drones":[..]}`
//!   with positions, velocities and attitudes, armed / landed / nav_state and cable tensions.
//! - `quit`: stop.
//!
//! `--camera-udp PORT` sends each drone's marker observations as CDR-encapsulated
//! `MarkerObservation` datagrams to 127.0.0.1:(PORT + i - 1) ([`crate::px4::camera_feed`]).
//!
//! In-process harnesses use [`RealtimeSim`]: the fleet on its own thread in real time, truth
//! snapshots on a channel, fault requests the other way.
//!
//! In real time the world follows the wall clock and stdin is optional (end of input is ignored).
//! With `--lockstep`, time stands still between `step` lines and end of input stops the server.

use std::io::{BufRead, Write};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use crate::px4::frame::parse_signing_key;
use crate::px4::{CameraFeed, Fleet, Link, PtyLink, RcSwitch, TICK_US, Truth, UdpLink, memory_pair};
use crate::world::{Scenario, World, WorldConfig};

/// What `slung-sim serve` was asked for.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    pub drones: u8,
    pub pty_dir: Option<PathBuf>,
    pub udp: Option<u16>,
    pub world: Option<PathBuf>,
    pub lockstep: bool,
    /// 64 hex digits; with it every vehicle signs and accepts only signed messages.
    pub signing_key: Option<String>,
    /// Send marker observations to 127.0.0.1:(PORT + i - 1).
    pub camera_udp: Option<u16>,
}

/// The world `--world FILE` describes (or the default one) with `drones` drones.
pub fn world_config(file: Option<&Path>, drones: u8) -> anyhow::Result<WorldConfig> {
    let mut cfg = match file {
        Some(path) => {
            let scenario = Scenario::from_file(path).with_context(|| format!("--world {}", path.display()))?;
            WorldConfig::from_scenario(&scenario)
        }
        None => WorldConfig::default(),
    };
    if drones == 0 {
        bail!("--drones: need at least one vehicle");
    }
    cfg.drones = usize::from(drones);
    Ok(cfg)
}

/// Runs `slung-sim serve` until a signal, `quit`, or (lockstep) the end of stdin.
pub fn serve(opts: &ServeOptions) -> anyhow::Result<()> {
    let cfg = world_config(opts.world.as_deref(), opts.drones)?;
    let world = World::new(cfg).context("building the world")?;
    let key = opts
        .signing_key
        .as_deref()
        .map(parse_signing_key)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let mut links: Vec<Box<dyn Link>> = Vec::new();
    let mut symlinks = Vec::new();
    for i in 1..=opts.drones {
        match (opts.udp, &opts.pty_dir) {
            (Some(port), _) => {
                let remote_port = port
                    .checked_add(u16::from(i) - 1)
                    .with_context(|| format!("--udp {port}: port for vehicle {i} is past 65535"))?;
                let link = UdpLink::open(SocketAddr::from((Ipv4Addr::LOCALHOST, remote_port)))
                    .with_context(|| format!("UDP socket for vehicle {i}"))?;
                links.push(Box::new(link));
            }
            (None, Some(dir)) => {
                let link = PtyLink::open().with_context(|| format!("pseudo-terminal for vehicle {i}"))?;
                std::fs::create_dir_all(dir).with_context(|| format!("--pty-dir {}", dir.display()))?;
                let path = dir.join(format!("vehicle{i}"));
                let _ = std::fs::remove_file(&path);
                std::os::unix::fs::symlink(link.slave_path(), &path)
                    .with_context(|| format!("symlink {}", path.display()))?;
                symlinks.push(path);
                links.push(Box::new(link));
            }
            (None, None) => bail!("give --pty-dir DIR or --udp PORT"),
        }
    }
    let mut fleet = Fleet::new(world, links)?;
    for i in 1..=opts.drones {
        if let Some(v) = fleet.vehicle_mut(i) {
            v.set_signing_key(key);
        }
    }
    // Before the vehicle lines: a harness may signal as soon as it has read them.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing the signal handler")?;
    }
    let mut out = std::io::stdout().lock();
    for i in 1..=opts.drones {
        let link = fleet.link(i).map(|l| l.describe()).unwrap_or_default();
        writeln!(out, "{}", serde_json::json!({"vehicle": i, "sysid": i, "link": link}))?;
    }
    out.flush()?;
    drop(out);

    let mut camera = opts
        .camera_udp
        .map(|port| CameraFeed::open(port, opts.drones))
        .transpose()
        .context("--camera-udp: opening the camera socket")?;
    let lines = spawn_stdin_reader();
    let result = if opts.lockstep {
        run_lockstep(&mut fleet, camera.as_mut(), &lines, &stop)
    } else {
        run_realtime(&mut fleet, camera.as_mut(), &lines, &stop)
    };
    for path in symlinks {
        let _ = std::fs::remove_file(path);
    }
    result
}

fn spawn_stdin_reader() -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

enum Control {
    Continue,
    Quit,
}

fn control(
    fleet: &mut Fleet,
    mut camera: Option<&mut CameraFeed>,
    line: &str,
    lockstep: bool,
) -> anyhow::Result<Control> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let answer = match words.as_slice() {
        [] => return Ok(Control::Continue),
        ["quit"] => return Ok(Control::Quit),
        ["time"] => format!("time {}", fleet.time_us()),
        ["step", s] if lockstep => match s.parse::<f64>() {
            Ok(seconds) if seconds.is_finite() && seconds >= 0.0 => {
                let end = fleet.time_us() + (seconds * 1e6).round() as u64;
                while fleet.time_us() < end {
                    fleet.tick();
                    send_markers(fleet, camera.as_deref_mut());
                }
                format!("ok {}", fleet.time_us())
            }
            _ => format!("error step: bad seconds {s:?}"),
        },
        ["truth"] => serde_json::to_string(&Truth::of(fleet))?,
        ["cut", i, s] => match (
            i.parse::<u8>().ok().filter(|i| fleet.vehicle(*i).is_some()),
            s.parse::<f64>().ok().filter(|s| s.is_finite() && *s >= 0.0),
        ) {
            (Some(i), Some(seconds)) => {
                fleet.cut_link(i, seconds);
                "ok".to_string()
            }
            (None, _) => format!("error cut: no vehicle {i:?}"),
            (_, None) => format!("error cut: bad seconds {s:?}"),
        },
        ["step", _] => "error step: only with --lockstep".to_string(),
        ["rc", i, to] => {
            let switch = match *to {
                "posctl" => Some(RcSwitch::Position),
                "offboard" => Some(RcSwitch::Offboard),
                _ => None,
            };
            match (i.parse::<u8>().ok().filter(|i| fleet.vehicle(*i).is_some()), switch) {
                (Some(i), Some(switch)) => {
                    let changed = fleet.rc_switch(i, switch);
                    format!("ok {}", if changed { "changed" } else { "unchanged" })
                }
                (None, _) => format!("error rc: no vehicle {i:?}"),
                (_, None) => format!("error rc: switch position {to:?} is not posctl or offboard"),
            }
        }
        _ => format!("error unknown command {line:?}"),
    };
    let mut out = std::io::stdout().lock();
    writeln!(out, "{answer}")?;
    out.flush()?;
    Ok(Control::Continue)
}

/// Sends the marker observations the world has queued (or drops them without a feed).
fn send_markers(fleet: &mut Fleet, camera: Option<&mut CameraFeed>) {
    let now_us = fleet.time_us();
    let queue = &mut fleet.world_mut().outputs_mut().marker;
    match camera {
        Some(feed) => {
            for obs in queue.drain() {
                feed.send(&obs, now_us);
            }
        }
        None => queue.clear(),
    }
}

fn run_lockstep(
    fleet: &mut Fleet,
    mut camera: Option<&mut CameraFeed>,
    lines: &mpsc::Receiver<String>,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    while !stop.load(Ordering::Relaxed) {
        match lines.recv_timeout(Duration::from_millis(50)) {
            Ok(line) => {
                if let Control::Quit = control(fleet, camera.as_deref_mut(), &line, true)? {
                    break;
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    Ok(())
}

/// Serves `fleet` in real time until `stop` is set (for harnesses that run it in a thread).
pub fn run_realtime_until(fleet: &mut Fleet, stop: &AtomicBool) {
    let start = Instant::now();
    let t0 = fleet.time_us();
    while !stop.load(Ordering::Relaxed) {
        realtime_ticks(fleet, None, start, t0);
        std::thread::sleep(Duration::from_micros(TICK_US / 2));
    }
}

/// Ticks the fleet so simulated time follows the wall clock; sleeps between ticks.
fn run_realtime(
    fleet: &mut Fleet,
    mut camera: Option<&mut CameraFeed>,
    lines: &mpsc::Receiver<String>,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let start = Instant::now();
    let t0 = fleet.time_us();
    while !stop.load(Ordering::Relaxed) {
        while let Ok(line) = lines.try_recv() {
            if let Control::Quit = control(fleet, camera.as_deref_mut(), &line, false)? {
                return Ok(());
            }
        }
        realtime_ticks(fleet, camera.as_deref_mut(), start, t0);
        std::thread::sleep(Duration::from_micros(TICK_US / 2));
    }
    Ok(())
}

/// Runs the ticks that are due by the wall clock. After a stall (e.g. the process was stopped)
/// it catches up at most half a second, so the world never races.
fn realtime_ticks(fleet: &mut Fleet, mut camera: Option<&mut CameraFeed>, start: Instant, t0_us: u64) {
    let wall_us = t0_us + start.elapsed().as_micros() as u64;
    let mut ticks = 0;
    while fleet.time_us() + TICK_US <= wall_us && ticks < 500_000 / TICK_US {
        fleet.tick();
        send_markers(fleet, camera.as_deref_mut());
        ticks += 1;
    }
}

/// A fault to inject into a [`RealtimeSim`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimRequest {
    /// The pilot of `vehicle` flips its RC mode switch.
    Rc { vehicle: u8, to: RcSwitch },
    /// `vehicle`'s link drops everything, both ways, for `seconds`.
    Cut { vehicle: u8, seconds: f64 },
}

/// The fleet flying in real time on its own thread: truth snapshots come out on a channel every
/// `truth_period`, fault requests go in. Dropping it (or [`RealtimeSim::stop`]) stops the thread.
pub struct RealtimeSim {
    requests: mpsc::Sender<SimRequest>,
    truth: mpsc::Receiver<Truth>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Fleet>>,
}

impl RealtimeSim {
    pub fn spawn(mut fleet: Fleet, mut camera: Option<CameraFeed>, truth_period: Duration) -> anyhow::Result<Self> {
        let (req_tx, req_rx) = mpsc::channel::<SimRequest>();
        let (truth_tx, truth_rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let stop_thread = Arc::clone(&stop);
        let period_us = (truth_period.as_micros() as u64).max(TICK_US);
        let thread = std::thread::Builder::new()
            .name("slung-sim".into())
            .spawn(move || {
                let start = Instant::now();
                let t0 = fleet.time_us();
                let mut next_truth_us = t0;
                while !stop_thread.load(Ordering::Relaxed) {
                    while let Ok(r) = req_rx.try_recv() {
                        match r {
                            SimRequest::Rc { vehicle, to } => {
                                fleet.rc_switch(vehicle, to);
                            }
                            SimRequest::Cut { vehicle, seconds } => {
                                fleet.cut_link(vehicle, seconds);
                            }
                        }
                    }
                    realtime_ticks(&mut fleet, camera.as_mut(), start, t0);
                    if fleet.time_us() >= next_truth_us {
                        next_truth_us = fleet.time_us() + period_us;
                        // The harness went away: keep flying until told to stop.
                        let _ = truth_tx.send(Truth::of(&fleet));
                    }
                    std::thread::sleep(Duration::from_micros(TICK_US / 2));
                }
                fleet
            })
            .context("starting the simulator thread")?;
        Ok(Self {
            requests: req_tx,
            truth: truth_rx,
            stop,
            thread: Some(thread),
        })
    }

    /// Queues a fault; it takes effect at the next tick.
    pub fn request(&self, r: SimRequest) {
        // The thread only ends on stop, so the receiver is alive while `self` is.
        let _ = self.requests.send(r);
    }

    /// Truth snapshots, oldest first.
    pub fn truth(&self) -> &mpsc::Receiver<Truth> {
        &self.truth
    }

    /// Stops the thread and hands back the fleet.
    pub fn stop(mut self) -> Option<Fleet> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl Drop for RealtimeSim {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One `serve-bench` result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ServeBenchCase {
    pub name: String,
    pub drones: usize,
    pub lockstep: bool,
    pub sim_s: f64,
    pub wall_s: f64,
    pub cpu_s: f64,
    /// CPU time over wall time: 0.1 is 10 % of one core.
    pub cpu_fraction: f64,
    pub realtime_factor: f64,
}

fn cpu_time_s() -> f64 {
    use nix::sys::resource::{UsageWho, getrusage};
    match getrusage(UsageWho::RUSAGE_SELF) {
        Ok(u) => {
            let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
            t(u.user_time()) + t(u.system_time())
        }
        Err(_) => f64::NAN,
    }
}

/// Each vehicle's client: streams position setpoints at 20 Hz and a heartbeat at 1 Hz, and
/// reads (discards) everything the autopilot sends.
struct BenchClients {
    peers: Vec<crate::px4::MemoryPeer>,
    /// Where each drone is sent: 1.5 m above its start, so the bench flies, load and all.
    targets_ned_m: Vec<[f32; 3]>,
    encoder: crate::px4::frame::Encoder,
    next_us: u64,
    sent: u64,
}

impl BenchClients {
    fn pump(&mut self, now_us: u64) {
        use mavlink::dialects::common::{
            COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavFrame, MavMessage, PositionTargetTypemask,
            SET_POSITION_TARGET_LOCAL_NED_DATA,
        };
        for p in &self.peers {
            p.discard();
        }
        if now_us < self.next_us {
            return;
        }
        self.next_us = now_us + 50_000;
        for (i, p) in self.peers.iter().enumerate() {
            let mut bytes = Vec::new();
            if self.sent.is_multiple_of(20) {
                self.encoder
                    .push(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), None, &mut bytes);
            }
            // After 1.2 s of setpoints: arm, then OFFBOARD (retried each second until it holds).
            if self.sent >= 24 && self.sent % 20 == 4 {
                for (command, param2) in [
                    (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0),
                    (MavCmd::MAV_CMD_DO_SET_MODE, 6.0),
                ] {
                    let param1 = 1.0;
                    let c = COMMAND_LONG_DATA {
                        param1,
                        param2,
                        command,
                        target_system: (i + 1) as u8,
                        target_component: 1,
                        ..COMMAND_LONG_DATA::default()
                    };
                    self.encoder.push(&MavMessage::COMMAND_LONG(c), None, &mut bytes);
                }
            }
            let [x, y, z] = self.targets_ned_m[i];
            let sp = SET_POSITION_TARGET_LOCAL_NED_DATA {
                x,
                y,
                z,
                type_mask: PositionTargetTypemask::from_bits_truncate(2552),
                target_system: (i + 1) as u8,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
            };
            self.encoder
                .push(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp), None, &mut bytes);
            p.write(&bytes);
        }
        self.sent += 1;
    }
}

fn bench_fleet(drones: u8) -> anyhow::Result<(Fleet, BenchClients)> {
    let world = World::new(world_config(None, drones)?).context("building the bench world")?;
    let mut links: Vec<Box<dyn Link>> = Vec::new();
    let mut peers = Vec::new();
    for _ in 0..drones {
        let (link, peer) = memory_pair();
        links.push(Box::new(link));
        peers.push(peer);
    }
    let targets_ned_m = (0..usize::from(drones))
        .map(|i| {
            let p = world.drone(i).pos_ned_m;
            [p.x as f32, p.y as f32, p.z as f32 - 1.5]
        })
        .collect();
    let clients = BenchClients {
        peers,
        targets_ned_m,
        encoder: crate::px4::frame::Encoder::new(255, 190),
        next_us: 0,
        sent: 0,
    };
    Ok((Fleet::new(world, links)?, clients))
}

/// Real time: `drones` vehicles served for `wall_s` seconds, CPU time measured.
pub fn bench_realtime(drones: u8, wall_s: f64) -> anyhow::Result<ServeBenchCase> {
    let (mut fleet, mut clients) = bench_fleet(drones)?;
    let cpu0 = cpu_time_s();
    let start = Instant::now();
    let t0 = fleet.time_us();
    while start.elapsed().as_secs_f64() < wall_s {
        realtime_ticks(&mut fleet, None, start, t0);
        clients.pump(fleet.time_us());
        std::thread::sleep(Duration::from_micros(TICK_US / 2));
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_time_s() - cpu0;
    let sim = (fleet.time_us() - t0) as f64 * 1e-6;
    Ok(ServeBenchCase {
        name: format!("{drones} vehicles, real time"),
        drones: usize::from(drones),
        lockstep: false,
        sim_s: sim,
        wall_s: wall,
        cpu_s: cpu,
        cpu_fraction: cpu / wall,
        realtime_factor: sim / wall,
    })
}

/// Lockstep: `drones` vehicles, `sim_s` simulated seconds as fast as one core runs them.
pub fn bench_lockstep(drones: u8, sim_s: f64) -> anyhow::Result<ServeBenchCase> {
    let (mut fleet, mut clients) = bench_fleet(drones)?;
    let cpu0 = cpu_time_s();
    let start = Instant::now();
    let t0 = fleet.time_us();
    let end = t0 + (sim_s * 1e6) as u64;
    while fleet.time_us() < end {
        clients.pump(fleet.time_us());
        fleet.tick();
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_time_s() - cpu0;
    Ok(ServeBenchCase {
        name: format!("{drones} vehicles, lockstep"),
        drones: usize::from(drones),
        lockstep: true,
        sim_s,
        wall_s: wall,
        cpu_s: cpu,
        cpu_fraction: cpu / wall,
        realtime_factor: sim_s / wall,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_world_file_names_the_file() {
        let dir = std::env::temp_dir().join(format!("slung-serve-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.toml");
        std::fs::write(&path, "[world]\ncable = \"rope\"\n").unwrap();
        let err = format!("{:#}", world_config(Some(&path), 1).unwrap_err());
        assert!(err.contains("bad.toml"), "{err}");
        let missing = format!("{:#}", world_config(Some(&dir.join("none.toml")), 1).unwrap_err());
        assert!(missing.contains("none.toml"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bench_clients_arm_and_fly_every_vehicle_in_offboard() {
        let (mut fleet, mut clients) = bench_fleet(3).unwrap();
        let z0 = fleet.world().drone(0).pos_ned_m.z;
        while fleet.time_us() < 6_000_000 {
            clients.pump(fleet.time_us());
            fleet.tick();
        }
        for id in 1..=3 {
            let c = &fleet.vehicle(id).unwrap().commander;
            assert!(c.armed(), "vehicle {id} armed");
            assert_eq!(
                c.nav_state(),
                slung_proto::msg::VehicleStatus::NAVIGATION_STATE_OFFBOARD
            );
        }
        assert!(fleet.world().drone(0).pos_ned_m.z < z0 - 1.0, "drone 1 climbed");
    }

    #[test]
    fn control_lines_step_time_and_flip_the_rc_switch() {
        let (mut fleet, _clients) = bench_fleet(1).unwrap();
        assert!(matches!(
            control(&mut fleet, None, "step 0.1", true).unwrap(),
            Control::Continue
        ));
        assert_eq!(fleet.time_us(), 100_000);
        // Disarmed, PX4 takes any mode, OFFBOARD without a setpoint stream too.
        control(&mut fleet, None, "rc 1 offboard", true).unwrap();
        assert_eq!(
            fleet.vehicle(1).unwrap().commander.nav_state(),
            slung_proto::msg::VehicleStatus::NAVIGATION_STATE_OFFBOARD
        );
        assert!(matches!(
            control(&mut fleet, None, "quit", true).unwrap(),
            Control::Quit
        ));
    }

    #[test]
    fn cut_line_silences_the_vehicle_for_its_duration() {
        let (mut fleet, clients) = bench_fleet(1).unwrap();
        control(&mut fleet, None, "cut 1 0.5", true).unwrap();
        assert!(fleet.link_cut(1));
        fleet.run_for(0.3);
        // Nothing reached the client while cut.
        assert!(clients.peers[0].take().is_empty());
        fleet.run_for(1.5);
        assert!(!fleet.link_cut(1));
        assert!(!clients.peers[0].take().is_empty(), "streams flow again after the cut");
        // Bad input is answered, not obeyed.
        control(&mut fleet, None, "cut 9 1", true).unwrap();
        control(&mut fleet, None, "cut 1 -1", true).unwrap();
        assert!(!fleet.link_cut(1));
    }
}
