//! `slung-hil demo` (DESIGN.md §6): the whole mission, emulated Pixhawks on pseudo-terminals and
//! one slungd process per drone, with this process as the ground station.
//!
//! 1. [`setup`]: the world and one daemon config per drone, made to agree.
//! 2. The fleet of emulated autopilots flies in real time on its own thread
//!    ([`slung_host_sim::serve::RealtimeSim`]), sending each drone's marker observations to its
//!    daemon's camera socket and truth snapshots back here every 20 ms.
//! 3. [`daemons`]: this executable re-run as `slung-hil daemon --config OUT/daemon<i>.toml`.
//! 4. The ground station ([`gcs`]) on the Zenoh bus: Start, Mission, Land (and Resume after a Hold).
//! 5. [`record`] scores the flight; [`report`] writes `summary.json` and `report.md`, [`plots`]
//!    the PNGs; [`progress`] shows it live.
//!
//! Faults for the failure tests come from `--fault` ([`fault`]). With `--autopilot px4-sitl`
//! ([`px4`]) real PX4 SITL processes fly the world in step 2 instead, and the daemons talk to them.

pub mod daemons;
pub mod fault;
pub mod gcs;
pub mod plots;
pub mod progress;
pub mod px4;
pub mod record;
pub mod report;
pub mod setup;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use slung_firmware::Phase;
use slung_firmware::daemon::run::{MOCAP_SOURCE, MOCAP_TOPIC};
use slung_firmware::daemon::{Bus, Received};
use slung_host_sim::px4::{CameraFeed, Fleet, Link, PtyLink, RcSwitch};
use slung_host_sim::serve::{RealtimeSim, SimRequest};
use slung_host_sim::world::World;
use slung_proto::AnyMessage;
use slung_proto::msg::{GroundCommand as GroundCommandMsg, VehicleOdometry};
use tokio::sync::mpsc;

use daemons::Daemon;
use fault::{Fault, FaultKind};
use gcs::{DroneView, Operator};
use record::Recorder;
use setup::{AutopilotLink, Endpoints, Plan};

/// What `slung-hil demo` was asked for.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub out: PathBuf,
    /// What is flown, the number of drones included.
    pub plan: Plan,
    pub faults: Vec<Fault>,
    /// Give up after this long.
    pub timeout_s: f64,
    /// Show the live progress view (indicatif hides it anyway when stderr is not a terminal).
    pub progress: bool,
    /// The emulated Pixhawks, or real PX4 SITL flying the world.
    pub autopilot: AutopilotKind,
}

/// What flies the drones.
#[derive(Debug, Clone, PartialEq)]
pub enum AutopilotKind {
    /// host-sim's emulated Pixhawks, on pseudo-terminals.
    Emulated,
    /// PX4 v1.15.4 SITL processes, the world as their simulator.
    Px4Sitl(px4::Px4Options),
}

impl AutopilotKind {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Emulated => "emulated",
            Self::Px4Sitl(_) => "px4-sitl",
        }
    }

    /// Simulated seconds per wall second the flight is paced at.
    pub fn speed(&self) -> f64 {
        match self {
            Self::Emulated => 1.0,
            Self::Px4Sitl(o) => o.speed,
        }
    }
}

impl DemoOptions {
    pub fn new(drones: u8, out: PathBuf) -> Self {
        Self {
            out,
            plan: Plan::thesis(drones),
            faults: Vec::new(),
            timeout_s: 240.0,
            progress: true,
            autopilot: AutopilotKind::Emulated,
        }
    }
}

/// How a fault went.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FaultRecord {
    #[serde(flatten)]
    pub fault: Fault,
    /// When it struck and (for cuts and overrides) ended, seconds since the start.
    pub struck_at_s: Option<f64>,
    pub ended_at_s: Option<f64>,
}

/// The outcome the summary is written from.
pub struct Flight {
    pub plan: Plan,
    pub recorder: Recorder,
    pub faults: Vec<FaultRecord>,
    pub duration_s: f64,
    pub timed_out: bool,
    pub usage: Vec<daemons::Usage>,
    pub daemon_exits: Vec<Option<i32>>,
    pub logs: Vec<PathBuf>,
    pub autopilot: &'static str,
    /// How real PX4 ran, with `--autopilot px4-sitl`.
    pub px4: Option<px4::Px4Summary>,
}

/// What flies the world: the emulated autopilots, or PX4 SITL.
enum Simulator {
    Emulated(RealtimeSim),
    Px4(px4::Px4Run),
}

impl Simulator {
    fn truth(&self) -> &std::sync::mpsc::Receiver<slung_host_sim::px4::Truth> {
        match self {
            Self::Emulated(sim) => sim.truth(),
            Self::Px4(run) => run.sim().truth(),
        }
    }

    /// Queues a fault (the emulator's; [`run`] refuses faults with PX4).
    fn request(&self, r: SimRequest) {
        if let Self::Emulated(sim) = self {
            sim.request(r);
        }
    }

    /// Why the flight cannot go on, if the simulator stopped.
    fn failure(&mut self) -> Option<String> {
        match self {
            Self::Emulated(_) => None,
            Self::Px4(run) => run.failure(),
        }
    }
}

/// Interval of the main loop.
const TICK: Duration = Duration::from_millis(20);
/// The lab's motion capture of the load, as the ground station streams it to the drones for
/// their flight logs (what `replay` scores the estimation against).
const MOCAP_PERIOD_S: f64 = 0.1;
/// A drone not heard from for this long is taken as lost by the operator.
const ALIVE_WITHIN_S: f64 = 1.0;
/// After the last drone has landed and disarmed, keep recording this long.
const SETTLE_S: f64 = 1.0;

/// Runs the demo; returns whether the mission completed.
pub fn run(opts: &DemoOptions) -> anyhow::Result<bool> {
    let out = &opts.out;
    let log_dir = out.join("logs");
    std::fs::create_dir_all(&log_dir).with_context(|| format!("creating {}", log_dir.display()))?;
    let log_dir = log_dir
        .canonicalize()
        .with_context(|| format!("resolving {}", log_dir.display()))?;
    let flight = fly(opts, &log_dir)?;
    let summary = report::summary(&flight, out);
    let json = serde_json::to_string_pretty(&summary).context("serializing the summary")?;
    std::fs::write(out.join("summary.json"), json + "\n").with_context(|| format!("writing {}", out.display()))?;
    let plots = plots::draw_all(&flight, out);
    let plot_names: Vec<String> = match &plots {
        Ok(names) => names.clone(),
        Err(e) => {
            eprintln!("slung-hil demo: plots: {e:#}");
            Vec::new()
        }
    };
    std::fs::write(out.join("report.md"), report::markdown(&flight, &summary, &plot_names))
        .with_context(|| format!("writing {}/report.md", out.display()))?;
    let completed = summary.completed;
    println!(
        "slung-hil demo: {} in {:.1} s; formation RMS {} m; outputs in {}: summary.json, report.md, {} plots, logs/",
        if completed {
            "mission completed"
        } else {
            "mission NOT completed"
        },
        flight.duration_s,
        summary.formation_rms_m.map_or("n/a".to_string(), |v| format!("{v:.3}")),
        out.display(),
        plot_names.len(),
    );
    Ok(completed)
}

/// The flight itself: world, daemons, ground station, until landed, failed or timed out.
fn fly(opts: &DemoOptions, log_dir: &Path) -> anyhow::Result<Flight> {
    let plan = &opts.plan;
    let n = plan.drones;
    if !opts.faults.is_empty() && opts.autopilot != AutopilotKind::Emulated {
        anyhow::bail!("--fault needs the emulated autopilots (--autopilot emulated)");
    }
    let world = World::new(plan.world()?).context("building the demo world")?;
    let endpoints = Endpoints::allocate(n)?;

    let mut ptys: Vec<Box<dyn Link>> = Vec::new();
    let mut configs = Vec::new();
    let mut origins = Vec::new();
    for i in 1..=n {
        let link = match &opts.autopilot {
            AutopilotKind::Emulated => {
                let pty = PtyLink::open().with_context(|| format!("pseudo-terminal for vehicle {i}"))?;
                let link = AutopilotLink::pty(pty.slave_path());
                ptys.push(Box::new(pty));
                link
            }
            AutopilotKind::Px4Sitl(px4_opts) => px4::autopilot_link(px4_opts, &world, i),
        };
        let text = setup::daemon_toml(plan, &world, i, &link, &endpoints, log_dir);
        origins.push(link.local_origin_ned_m);
        let path = opts.out.join(format!("daemon{i}.toml"));
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        configs.push(path);
    }
    let camera = CameraFeed::to(endpoints.camera_destinations()).context("opening the camera feed socket")?;
    let mut sim = match &opts.autopilot {
        AutopilotKind::Emulated => {
            Simulator::Emulated(RealtimeSim::spawn(Fleet::new(world, ptys)?, Some(camera), TICK)?)
        }
        AutopilotKind::Px4Sitl(px4_opts) => Simulator::Px4(px4::Px4Run::start(px4_opts, world, camera, TICK)?),
    };

    let exe = std::env::current_exe().context("finding this executable to re-run as the daemons")?;
    let mut daemons = Vec::new();
    for (k, config) in configs.iter().enumerate() {
        let drone = (k + 1) as u8;
        let log = log_dir.join(format!("daemon{drone}.log"));
        daemons.push(Daemon::spawn(&exe, drone, config, &log)?);
    }

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let result = runtime.block_on(ground_station(opts, &endpoints, &origins, &mut sim, &mut daemons));
    for d in daemons.iter_mut() {
        d.stop(Duration::from_secs(5));
    }
    let px4 = match sim {
        Simulator::Emulated(sim) => {
            drop(sim);
            None
        }
        Simulator::Px4(run) => Some(run.finish(&opts.out)?),
    };
    let (recorder, faults, duration_s, timed_out) = result?;
    let usage = daemons.iter().map(Daemon::usage).collect();
    let daemon_exits = daemons.iter().map(|d| d.exit.and_then(|s| s.code())).collect();
    let mut logs: Vec<PathBuf> = std::fs::read_dir(log_dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "ulg"))
                .collect()
        })
        .unwrap_or_default();
    logs.sort();
    Ok(Flight {
        plan: plan.clone(),
        recorder,
        faults,
        duration_s,
        timed_out,
        usage,
        daemon_exits,
        logs,
        autopilot: opts.autopilot.name(),
        px4,
    })
}

struct Subscriptions {
    status: mpsc::Receiver<Received>,
    phase: mpsc::Receiver<Received>,
    setpoint: mpsc::Receiver<Received>,
    estimate: mpsc::Receiver<Received>,
}

async fn subscribe(bus: &Bus) -> anyhow::Result<Subscriptions> {
    Ok(Subscriptions {
        status: bus.subscribe("*", "peer_status").await?,
        phase: bus.subscribe("*", "flight_phase").await?,
        setpoint: bus.subscribe("*", "trajectory_setpoint").await?,
        estimate: bus.subscribe("*", "load_pose_estimate").await?,
    })
}

fn source_drone(r: &Received) -> Option<u8> {
    r.source.parse().ok()
}

fn drain(subs: &mut Subscriptions, rec: &mut Recorder, t_s: f64) {
    while let Ok(r) = subs.status.try_recv() {
        if let (Some(d), AnyMessage::PeerStatus(s)) = (source_drone(&r), &r.message) {
            rec.status(t_s, d, s.phase);
        }
    }
    while let Ok(r) = subs.phase.try_recv() {
        if let (Some(d), AnyMessage::FlightPhase(p)) = (source_drone(&r), &r.message) {
            rec.phase_report(t_s, d, p.phase);
        }
    }
    while let Ok(r) = subs.setpoint.try_recv() {
        if let (Some(d), AnyMessage::TrajectorySetpoint(sp)) = (source_drone(&r), &r.message) {
            rec.setpoint(t_s, d, sp.position);
        }
    }
    while let Ok(r) = subs.estimate.try_recv() {
        if let AnyMessage::LoadPoseEstimate(e) = &r.message {
            rec.estimate(t_s, e);
        }
    }
}

type GroundResult = (Recorder, Vec<FaultRecord>, f64, bool);

async fn ground_station(
    opts: &DemoOptions,
    endpoints: &Endpoints,
    local_origins_ned_m: &[[f64; 3]],
    sim: &mut Simulator,
    daemons: &mut [Daemon],
) -> anyhow::Result<GroundResult> {
    let n = opts.plan.drones;
    let bus = Bus::open(&endpoints.gcs_bus())
        .await
        .context("opening the ground station's Zenoh session")?;
    let mut subs = subscribe(&bus).await?;
    let mut rec = Recorder::new(n);
    rec.local_origins_ned_m = local_origins_ned_m.to_vec();
    let mut operator = Operator::new();
    let mut faults: Vec<FaultRecord> = opts
        .faults
        .iter()
        .map(|f| FaultRecord {
            fault: *f,
            struck_at_s: None,
            ended_at_s: None,
        })
        .collect();
    let mut view = progress::Progress::new(n, opts.progress);
    let start = Instant::now();
    let rate = opts.autopilot.speed();
    let mut interval = tokio::time::interval(TICK);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut next_sample_s = 0.0;
    let mut next_mocap_s = 0.0;
    let mut next_view_s = 0.0;
    let mut done_since: Option<f64> = None;
    let mut timed_out = false;
    loop {
        interval.tick().await;
        // The flight's time, which the daemons' clocks and the autopilots' keep too.
        let t_s = start.elapsed().as_secs_f64() * rate;
        while let Ok(truth) = sim.truth().try_recv() {
            rec.truth(t_s, truth);
        }
        if let Some(why) = sim.failure() {
            view.finish();
            bus.close().await?;
            anyhow::bail!("the flight stopped at {t_s:.1} s: {why}");
        }
        if interrupted() {
            eprintln!("slung-hil demo: interrupted; stopping the daemons and autopilots");
            timed_out = true;
            break;
        }
        drain(&mut subs, &mut rec, t_s);
        if t_s >= next_mocap_s {
            next_mocap_s = t_s + MOCAP_PERIOD_S;
            if let Some((_, truth)) = rec.truth.last() {
                bus.publish_on(MOCAP_SOURCE, MOCAP_TOPIC, &body_mocap(&truth.load, 0))
                    .await
                    .context("publishing the load's motion-capture pose")?;
            }
        }
        inject_faults(&mut faults, &rec, t_s, sim, daemons);

        let views: Vec<DroneView> = (1..=n)
            .map(|d| DroneView {
                phase: rec.phase(d),
                alive: rec.alive(t_s, d, ALIVE_WITHIN_S),
            })
            .collect();
        if let Some(command) = operator.poll(t_s, &views) {
            let msg = GroundCommandMsg {
                timestamp: (t_s * 1e6) as u64,
                target_drone: 0,
                command: command.code(),
            };
            bus.publish("gcs", &msg).await.context("publishing a ground command")?;
            view.command(t_s, command);
        }
        if t_s >= next_sample_s {
            next_sample_s = t_s + 1.0;
            for d in daemons.iter_mut() {
                d.sample();
            }
        }
        if t_s >= next_view_s {
            next_view_s = t_s + 0.1;
            view.update(t_s, &rec);
        }
        if finished(&rec, &operator, daemons) {
            let since = *done_since.get_or_insert(t_s);
            if t_s - since >= SETTLE_S {
                break;
            }
        } else {
            done_since = None;
        }
        if t_s > opts.timeout_s {
            timed_out = true;
            break;
        }
    }
    view.finish();
    let duration_s = start.elapsed().as_secs_f64() * rate;
    bus.close().await?;
    Ok((rec, faults, duration_s, timed_out))
}

/// The flight is over when every drone whose daemon runs has landed (after a landing began),
/// is disarmed and on the ground, and its daemon is back in Setup. A drone whose daemon died is
/// left to its autopilot's failsafe and not waited for.
fn finished(rec: &Recorder, operator: &Operator, daemons: &mut [Daemon]) -> bool {
    if !operator.landing() {
        return false;
    }
    let Some((_, truth)) = rec.truth.last() else {
        return false;
    };
    let mut any_running = false;
    for d in daemons.iter_mut() {
        if !d.running() {
            continue;
        }
        any_running = true;
        let down = truth
            .drones
            .iter()
            .find(|t| t.vehicle == d.drone)
            .is_some_and(|t| !t.armed && t.landed);
        let phase = rec.phase(d.drone);
        if !down || !matches!(phase, Some(Phase::Setup) | Some(Phase::Kill)) {
            return false;
        }
    }
    any_running
}

/// Ctrl-C or SIGTERM arrived: the flight ends, and everything it started is stopped.
fn interrupted() -> bool {
    static FLAG: std::sync::OnceLock<std::sync::Arc<std::sync::atomic::AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Without the handler a signal ends the demo as before, and PX4 dies with it (pdeathsig).
            let _ = signal_hook::flag::register(signal, std::sync::Arc::clone(&flag));
        }
        flag
    })
    .load(std::sync::atomic::Ordering::Relaxed)
}

fn inject_faults(faults: &mut [FaultRecord], rec: &Recorder, t_s: f64, sim: &Simulator, daemons: &mut [Daemon]) {
    for f in faults.iter_mut() {
        let Some(t_phase) = rec.first_reached(f.fault.after_phase) else {
            continue;
        };
        let drone = f.fault.drone;
        if f.struck_at_s.is_none() && t_s >= t_phase + f.fault.delay_s {
            f.struck_at_s = Some(t_s);
            match f.fault.kind {
                FaultKind::KillDaemon => {
                    if let Some(d) = daemons.iter_mut().find(|d| d.drone == drone) {
                        d.kill();
                    }
                    f.ended_at_s = Some(t_s);
                }
                FaultKind::CutLink => sim.request(SimRequest::Cut {
                    vehicle: drone,
                    seconds: f.fault.duration_s,
                }),
                FaultKind::Rc => sim.request(SimRequest::Rc {
                    vehicle: drone,
                    to: RcSwitch::Position,
                }),
            }
        }
        if let (Some(struck), None) = (f.struck_at_s, f.ended_at_s)
            && t_s >= struck + f.fault.duration_s
        {
            f.ended_at_s = Some(t_s);
            if f.fault.kind == FaultKind::Rc {
                sim.request(SimRequest::Rc {
                    vehicle: drone,
                    to: RcSwitch::Offboard,
                });
            }
        }
    }
}

/// A body's true pose as a motion-capture system reports it (noise-free), stamped `timestamp_us`.
pub(crate) fn body_mocap(body: &slung_host_sim::px4::truth::BodyTruth, timestamp_us: u64) -> VehicleOdometry {
    let f = |v: [f64; 3]| v.map(|x| x as f32);
    mocap_odometry(
        timestamp_us,
        f(body.position_ned_m),
        body.q_wxyz.map(|x| x as f32),
        f(body.velocity_ned_m_s),
    )
}

/// A pose and velocity in NED as a motion-capture system streams them: no rates, no variances.
pub(crate) fn mocap_odometry(
    timestamp_us: u64,
    position: [f32; 3],
    q: [f32; 4],
    velocity: [f32; 3],
) -> VehicleOdometry {
    VehicleOdometry {
        timestamp: timestamp_us,
        timestamp_sample: timestamp_us,
        pose_frame: VehicleOdometry::POSE_FRAME_NED,
        position,
        q,
        velocity_frame: VehicleOdometry::VELOCITY_FRAME_NED,
        velocity,
        angular_velocity: [f32::NAN; 3],
        position_variance: [f32::NAN; 3],
        orientation_variance: [f32::NAN; 3],
        velocity_variance: [f32::NAN; 3],
        ..VehicleOdometry::default()
    }
}
