//! The demo's autopilots as real PX4 v1.15.4 SITL processes flying the world
//! (`--autopilot px4-sitl`): the world is their simulator over PX4's MAVLink simulator interface
//! (TCP 4560 + i), and each daemon talks to its PX4's offboard link (UDP 14540 + i), as MAVSDK
//! and MAVROS do. PX4 instance i - 1 is vehicle i (MAV_SYS_ID i).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use slung_host_sim::px4::CameraFeed;
use slung_host_sim::sitl::airframe;
use slung_host_sim::sitl::transport::sitl_port;
use slung_host_sim::sitl::{SitlFleet, SitlSim, Timing, accept_instances, listen_for_instances};
use slung_host_sim::world::World;

use super::report::round;
use super::setup::AutopilotLink;
use crate::sitl::{Px4Instance, Px4Runtime, instances};

/// What `--autopilot px4-sitl` was given.
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Options {
    /// `--px4 DIR`; `None`: the prebuilt runtime in `../shared/px4`.
    pub dir: Option<PathBuf>,
    /// Simulated seconds per wall second at most (lockstep).
    pub speed: f64,
}

/// PX4 booting (EKF2 converged, home set) takes about 30 s of its time; connecting, a few.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(60);
/// How long PX4 may take to shut down (it closes its flight log) before it is killed.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);
/// PX4's offboard link of instance 0 sends to this port (+ i for instance i).
const OFFBOARD_PORT: u16 = 14540;

/// Daemon `drone`'s link to its PX4: the offboard link's UDP port, and the local origin PX4's EKF
/// will take (where the drone stands at start: its first GNSS fix).
pub fn autopilot_link(opts: &Px4Options, world: &World, drone: u8) -> AutopilotLink {
    let p = world.drone(usize::from(drone - 1)).pos_ned_m;
    AutopilotLink {
        connection: format!("udpin:127.0.0.1:{}", OFFBOARD_PORT + u16::from(drone) - 1),
        local_origin_ned_m: [p.x, p.y, p.z],
        clock_rate: opts.speed,
    }
}

/// The running PX4 processes and the world they fly.
pub struct Px4Run {
    sim: SitlSim,
    instances: Vec<Px4Instance>,
    /// PX4's working folders (parameters, dataman, logs), removed once the logs are copied.
    _work: tempfile::TempDir,
    _runtime: Px4Runtime,
    runtime_source: String,
    started: Instant,
}

/// One PX4 process, as the summary reports it.
#[derive(Debug, Clone, Serialize)]
pub struct InstanceSummary {
    pub instance: u16,
    pub cpu_percent: f64,
    /// Its flight log and console output, relative to the demo's folder.
    pub ulog: Option<String>,
    pub console: String,
    pub exit_code: Option<i32>,
}

/// How the PX4 run went, for `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Px4Summary {
    pub runtime: String,
    /// Simulated seconds per wall second over the run.
    pub speedup: f64,
    pub sim_s: f64,
    pub wall_s: f64,
    /// CPU of the world and its simulator links, % of a core.
    pub world_cpu_percent: f64,
    pub steps: u64,
    pub answers_missed: u64,
    pub instances: Vec<InstanceSummary>,
}

impl Px4Run {
    /// Starts one PX4 per drone, waits for each to connect, and flies the world with them.
    pub fn start(opts: &Px4Options, world: World, camera: CameraFeed, truth_period: Duration) -> anyhow::Result<Self> {
        let n = u16::try_from(world.drone_count()).context("drone count")?;
        let runtime = Px4Runtime::resolve(opts.dir.as_deref())?;
        eprintln!(
            "slung-hil demo: starting {n} PX4 SITL instances (each is ready to arm a few simulated seconds after it connects)"
        );
        let params = airframe::px4_params(&world.config().drone, world.config().gravity_m_s2);
        let listeners = listen_for_instances(0, n).context("the simulator ports PX4 connects to")?;
        let work = tempfile::Builder::new()
            .prefix("slung-px4-run-")
            .tempdir()
            .context("creating PX4's working folders")?;
        let mut instances = instances::start(&runtime, 0, n, &params, work.path())?;
        for i in &instances {
            eprintln!(
                "slung-hil demo: PX4 instance {}: pid {}, simulator TCP 127.0.0.1:{}, offboard UDP {}",
                i.instance,
                i.pid(),
                sitl_port(i.instance).unwrap_or(0),
                OFFBOARD_PORT + i.instance
            );
        }
        let autopilots = match accept_instances(listeners, CONNECT_TIMEOUT) {
            Ok(a) => a,
            Err(e) => {
                let exited: Vec<String> = instances.iter_mut().filter_map(exit_note).collect();
                return Err(anyhow::anyhow!(
                    "{e}{}",
                    if exited.is_empty() {
                        String::new()
                    } else {
                        format!("; {}", exited.join("; "))
                    }
                ));
            }
        };
        let fleet = SitlFleet::new(world, autopilots, Timing::lockstep(Some(opts.speed)))?;
        let sim = SitlSim::spawn(fleet, Some(camera), truth_period)?;
        Ok(Self {
            sim,
            instances,
            _work: work,
            runtime_source: opts.dir.as_ref().map_or_else(
                || crate::sitl::runtime::ARCHIVE.to_string(),
                |d| d.display().to_string(),
            ),
            _runtime: runtime,
            started: Instant::now(),
        })
    }

    pub fn sim(&self) -> &SitlSim {
        &self.sim
    }

    /// Why the run cannot go on: the simulator stopped on an error, or a PX4 exited.
    pub fn failure(&mut self) -> Option<String> {
        if let Some(e) = self.sim.error() {
            return Some(e);
        }
        self.instances.iter_mut().find_map(exit_note)
    }

    /// Stops the world and PX4, and keeps PX4's logs in `out/px4/`.
    pub fn finish(mut self, out: &Path) -> anyhow::Result<Px4Summary> {
        let wall_s = self.started.elapsed().as_secs_f64();
        let cpu: Vec<Option<f64>> = self.instances.iter().map(Px4Instance::cpu_s).collect();
        // PX4 shuts down on its lockstep clock: the world keeps stepping until it has.
        self.sim.autopilots_stopping();
        instances::stop_all(&mut self.instances, SHUTDOWN_GRACE);
        let stats = self.sim.stop();
        let dir = out.join("px4");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut summaries = Vec::new();
        for (inst, cpu_s) in self.instances.iter().zip(cpu) {
            let console = dir.join(format!("px4-{}.log", inst.instance));
            std::fs::copy(&inst.console, &console).with_context(|| format!("copying {}", inst.console.display()))?;
            let ulog = match inst.flight_logs().last() {
                Some(log) => {
                    let to = dir.join(format!("px4-{}.ulg", inst.instance));
                    std::fs::copy(log, &to).with_context(|| format!("copying {}", log.display()))?;
                    Some(relative(&to, out))
                }
                None => None,
            };
            summaries.push(InstanceSummary {
                instance: inst.instance,
                cpu_percent: round(cpu_s.unwrap_or(0.0) / wall_s.max(1e-9) * 100.0, 2),
                ulog,
                console: relative(&console, out),
                exit_code: inst.exit.and_then(|s| s.code()),
            });
        }
        let stats = stats.context("the simulator thread panicked")?;
        Ok(Px4Summary {
            runtime: self.runtime_source.clone(),
            speedup: round(stats.speedup(), 3),
            sim_s: round(stats.sim_s, 2),
            wall_s: round(stats.wall_s, 2),
            world_cpu_percent: round(stats.cpu_s / stats.wall_s.max(1e-9) * 100.0, 2),
            steps: stats.steps.steps,
            answers_missed: stats.steps.answers_missed,
            instances: summaries,
        })
    }
}

fn relative(p: &Path, base: &Path) -> String {
    p.strip_prefix(base).unwrap_or(p).display().to_string()
}

/// What to say of an instance that has exited; `None` while it runs.
fn exit_note(i: &mut Px4Instance) -> Option<String> {
    if i.running() {
        return None;
    }
    let status = i.exit.map_or("unknown status".to_string(), |s| s.to_string());
    Some(format!(
        "PX4 instance {} exited ({status}); its console: {}",
        i.instance,
        i.console.display()
    ))
}
