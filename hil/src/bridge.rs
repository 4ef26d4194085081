//! `slung-hil bridge --serial DEV`: the world drives a real Pixhawk in PX4's HITL mode
//! (`SYS_HITL` = 1) over its USB, through the same simulator interface PX4 SITL uses
//! ([`slung_host_sim::sitl`]): HIL_SENSOR and HIL_GPS out, HIL_ACTUATOR_CONTROLS in. The Pixhawk
//! runs on its own clock, so the bridge paces the world to the wall clock; everything else the
//! Pixhawk says on that link (its telemetry) is forwarded, frame by frame, to a ground station
//! (QGroundControl on UDP 14550 by default), and what the ground station sends comes back.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use slung_host_sim::sitl::{Autopilot, Forward, SitlFleet, Timing, Transport};
use slung_host_sim::world::{Scenario, World, WorldConfig};

/// What `slung-hil bridge` was given.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    pub serial: PathBuf,
    pub baud: u32,
    /// Which of the world's drones the Pixhawk flies (1-based); the others stay on the ground.
    pub drone: u8,
    pub scenario: Option<PathBuf>,
    /// Where the Pixhawk's other traffic goes; `None`: nowhere.
    pub forward: Option<SocketAddr>,
    /// Stop after this many seconds (default: until Ctrl-C).
    pub duration_s: Option<f64>,
}

/// One line of the bridge's progress on stdout, once a second.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    pub t_s: f64,
    pub armed: bool,
    pub position_ned_m: [f64; 3],
    pub motors: [f64; 4],
    pub load_position_ned_m: [f64; 3],
    pub answers: u64,
}

/// A drone with a light load an X500 lifts alone, on the ground: the default HITL world.
const DEFAULT_SCENARIO: &str = "[mission]\ndrones = 1\n[world]\nload_mass_kg = 0.2\nstart = \"ground\"\n";

fn world(opts: &BridgeOptions) -> anyhow::Result<World> {
    let scenario = match &opts.scenario {
        Some(path) => Scenario::from_file(path).with_context(|| format!("--scenario {}", path.display()))?,
        None => Scenario::from_toml_str(DEFAULT_SCENARIO, "<bridge default>")?,
    };
    let world = World::new(WorldConfig::from_scenario(&scenario)).context("building the world")?;
    let n = world.drone_count();
    if opts.drone == 0 || usize::from(opts.drone) > n {
        anyhow::bail!("--drone {}: the world has drones 1 to {n}", opts.drone);
    }
    Ok(world)
}

/// Runs the bridge until `stop` says so, the duration is up, or the Pixhawk goes silent.
pub fn run(opts: &BridgeOptions, stop: &dyn Fn() -> bool, mut status: impl FnMut(&Status)) -> anyhow::Result<()> {
    let world = world(opts)?;
    let transport = Transport::open_serial(&opts.serial, opts.baud)
        .with_context(|| format!("--serial {}: opening the Pixhawk's port", opts.serial.display()))?;
    let mut autopilot = Autopilot::new(
        format!("the Pixhawk on {}", opts.serial.display()),
        usize::from(opts.drone - 1),
        transport,
    );
    if let Some(to) = opts.forward {
        autopilot = autopilot.with_forward(Forward::to(to).context("opening the ground-station forward")?);
    }
    let mut fleet = SitlFleet::new(world, vec![autopilot], Timing::realtime())?;
    let i = usize::from(opts.drone - 1);
    let end_us = opts.duration_s.map(|s| (s * 1e6) as u64);
    let mut next_status_us = 0;
    while !stop() && end_us.is_none_or(|end| fleet.time_us() < end) {
        fleet
            .step()
            .context("is the Pixhawk in HITL mode (SYS_HITL = 1, then reboot) and its USB link free?")?;
        if fleet.time_us() >= next_status_us {
            next_status_us = fleet.time_us() + 1_000_000;
            let w = fleet.world();
            let p = w.drone(i).pos_ned_m;
            let l = w.load().pos_ned_m;
            let ap = &fleet.autopilots()[0];
            status(&Status {
                t_s: fleet.time_us() as f64 * 1e-6,
                armed: ap.armed(),
                position_ned_m: [p.x, p.y, p.z],
                motors: ap.controls(),
                load_position_ned_m: [l.x, l.y, l.z],
                answers: fleet.stats().answers,
            });
        }
    }
    Ok(())
}

/// Parses `udpout:IP:PORT` (the form slungd's `[gcs] forward` takes) or a bare `IP:PORT`.
pub fn parse_forward(s: &str) -> anyhow::Result<SocketAddr> {
    let addr = s.strip_prefix("udpout:").unwrap_or(s);
    addr.parse()
        .with_context(|| format!("--forward {s}: expected udpout:IP:PORT, e.g. udpout:127.0.0.1:14550"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> BridgeOptions {
        BridgeOptions {
            serial: PathBuf::from("/nonexistent/ttyACM9"),
            baud: 921_600,
            drone: 1,
            scenario: None,
            forward: None,
            duration_s: Some(1.0),
        }
    }

    #[test]
    fn a_missing_serial_device_is_named() {
        let e = run(&opts(), &|| false, |_| {}).unwrap_err();
        assert!(format!("{e:#}").contains("--serial /nonexistent/ttyACM9"), "{e:#}");
    }

    #[test]
    fn a_drone_the_world_lacks_is_refused() {
        let e = run(&BridgeOptions { drone: 2, ..opts() }, &|| false, |_| {}).unwrap_err();
        assert!(
            format!("{e:#}").contains("--drone 2: the world has drones 1 to 1"),
            "{e:#}"
        );
    }

    #[test]
    fn forward_takes_slungds_form() {
        assert_eq!(parse_forward("udpout:127.0.0.1:14550").unwrap().port(), 14550);
        assert!(parse_forward("tcp:1.2.3.4").is_err());
    }
}
