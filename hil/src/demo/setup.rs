//! The demo's world and the daemons' configs, made to agree: the world's formation (radius, cable,
//! attachments, load) is what every core flies, each drone starts on the ground where its
//! formation slot puts it (`World::formation_offset` and `Formation::drone_in_load` place slot i
//! at 2 pi i / n, facing the load), and each daemon's `[camera]` is the world's camera.

use std::fmt::Write as _;
use std::net::{Ipv4Addr, SocketAddr, TcpListener, UdpSocket};
use std::path::Path;

use anyhow::Context;
use slung_firmware::daemon::BusConfig;
use slung_firmware::daemon::config::BusMode;
use slung_host_sim::world::config::Trajectory;
use slung_host_sim::world::{Scenario, World, WorldConfig};

/// What the demo flies.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub drones: u8,
    /// What the Mission phase flies (the demo: the circle).
    pub trajectory: Trajectory,
    /// Load lift above its resting height by Tensioning.
    pub takeoff_height_m: f64,
    /// Tensioning and Lowering rate.
    pub tension_rate_m_s: f64,
    /// The trajectory's radius (circle, figure-eight; line amplitude, steps side).
    pub circle_radius_m: f64,
    /// The trajectory's speed (circle; peak or cruise speed of the others).
    pub circle_speed_m_s: f64,
    /// How long the Mission trajectory flies, in laps of that circle (a scenario's other
    /// trajectories fly for the same time: [`Plan::mission_duration_s`]).
    pub laps: f64,
    /// What SIGTERM makes a daemon do while airborne, and the peer-loss wait before landing.
    pub peer_lost_land_after_s: f64,
}

impl Plan {
    /// The thesis circle: 2 m radius at 1.5 m/s, one lap, lifting the load 1.2 m at 0.05 m/s.
    pub fn thesis(drones: u8) -> Self {
        Self {
            drones,
            trajectory: Trajectory::Circle,
            takeoff_height_m: 1.2,
            tension_rate_m_s: 0.05,
            circle_radius_m: 2.0,
            circle_speed_m_s: 1.5,
            laps: 1.0,
            peer_lost_land_after_s: 5.0,
        }
    }

    /// A scenario's mission (`[mission]`) with the thesis's take-off and tensioning.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        let m = &scenario.mission;
        Self {
            trajectory: m.trajectory,
            circle_radius_m: m.radius_m,
            circle_speed_m_s: m.speed_m_s,
            laps: m.duration_s * m.speed_m_s / (std::f64::consts::TAU * m.radius_m),
            ..Self::thesis(m.drones)
        }
    }

    /// Seconds of Mission trajectory for the configured laps.
    pub fn mission_duration_s(&self) -> f64 {
        self.laps * std::f64::consts::TAU * self.circle_radius_m / self.circle_speed_m_s
    }

    /// The daemons' `[core.trajectory]` table.
    fn trajectory_toml(&self) -> String {
        let (r, v, d) = (
            self.circle_radius_m as f32,
            self.circle_speed_m_s as f32,
            self.mission_duration_s() as f32,
        );
        let kind = match self.trajectory {
            Trajectory::Hover => "hover",
            Trajectory::Circle => "circle",
            Trajectory::Figure8 => "figure8",
            Trajectory::Line => "line",
            Trajectory::Steps => "waypoints",
        };
        let mut s =
            format!("[core.trajectory]\nkind = \"{kind}\"\nradius_m = {r:?}\nspeed_m_s = {v:?}\nduration_s = {d:?}\n");
        if self.trajectory == Trajectory::Steps {
            // Steps round a square of side `radius_m` and back, one leg per waypoint.
            let _ = writeln!(
                s,
                "waypoints_ned_m = [[{r:?}, 0.0, 0.0], [{r:?}, {r:?}, 0.0], [0.0, {r:?}, 0.0], [0.0, 0.0, 0.0]]"
            );
        }
        s
    }

    /// The world: the thesis simulation set-up (2.19 m taut cables, 1.0 m formation radius, the
    /// 1.62 kg box), starting on the ground, cameras on with half a pixel of noise.
    pub fn world(&self) -> anyhow::Result<WorldConfig> {
        let text = format!(
            "[mission]\ndrones = {}\ntrajectory = \"circle\"\nradius_m = {:?}\nspeed_m_s = {:?}\nduration_s = {:?}\n\
             [world]\ncable = \"taut\"\ncable_length_m = 2.19\nload_mass_kg = 1.62\nformation_radius_m = 1.0\n\
             start = \"ground\"\n[sensors]\ncamera = true\npixel_noise_px = 0.5\n",
            self.drones,
            self.circle_radius_m,
            self.circle_speed_m_s,
            self.mission_duration_s()
        );
        let scenario = Scenario::from_toml_str(&text, "<demo scenario>").context("the demo scenario")?;
        Ok(WorldConfig::from_scenario(&scenario))
    }
}

/// Where one daemon talks.
#[derive(Debug, Clone, PartialEq)]
pub struct Endpoints {
    /// Zenoh listen port of each daemon (index i - 1).
    pub bus_ports: Vec<u16>,
    /// Camera UDP port of each daemon.
    pub camera_ports: Vec<u16>,
    /// The demo's own ground-station Zenoh port.
    pub gcs_port: u16,
}

impl Endpoints {
    /// Free loopback ports (asked of the kernel, so parallel demos do not collide).
    pub fn allocate(drones: u8) -> anyhow::Result<Self> {
        // Hold every listener until all are chosen so no port is handed out twice.
        let mut held_tcp = Vec::new();
        let mut held_udp = Vec::new();
        let mut bus_ports = Vec::new();
        let mut camera_ports = Vec::new();
        for _ in 0..=drones {
            let l = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).context("finding a free TCP port")?;
            bus_ports.push(l.local_addr()?.port());
            held_tcp.push(l);
        }
        for _ in 0..drones {
            let s = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).context("finding a free UDP port")?;
            camera_ports.push(s.local_addr()?.port());
            held_udp.push(s);
        }
        let gcs_port = bus_ports.pop().context("one port per drone and the GCS were bound")?;
        Ok(Self {
            bus_ports,
            camera_ports,
            gcs_port,
        })
    }

    pub fn camera_destinations(&self) -> Vec<SocketAddr> {
        self.camera_ports
            .iter()
            .map(|p| SocketAddr::from((Ipv4Addr::LOCALHOST, *p)))
            .collect()
    }

    /// The ground station's Zenoh session: its own port, connected to every daemon.
    pub fn gcs_bus(&self) -> BusConfig {
        loopback_peer(self.gcs_port, self.bus_ports.iter().copied())
    }

    /// Daemon `drone`'s Zenoh session: its own port, connected to the other daemons (the ground
    /// station connects to it).
    pub fn daemon_bus(&self, drone: u8) -> BusConfig {
        let i = usize::from(drone - 1);
        let others = self
            .bus_ports
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != i)
            .map(|(_, p)| *p);
        loopback_peer(self.bus_ports[i], others)
    }
}

/// A Zenoh peer on loopback, without multicast scouting (parallel demos must not find each other).
fn loopback_peer(listen_port: u16, connect_ports: impl Iterator<Item = u16>) -> BusConfig {
    let endpoint = |port: u16| format!("tcp/127.0.0.1:{port}");
    BusConfig {
        mode: BusMode::Peer,
        listen: vec![endpoint(listen_port)],
        connect: connect_ports.map(endpoint).collect(),
        multicast_scouting: false,
        key_prefix: "slung".to_string(),
        zenoh_config: None,
    }
}

/// The `[bus]` table of a daemon file (without `zenoh_config`: the demo's sessions need no file).
fn bus_toml(bus: &BusConfig) -> String {
    let mode = match bus.mode {
        BusMode::Peer => "peer",
        BusMode::Client => "client",
    };
    format!(
        "[bus]\nmode = \"{mode}\"\nlisten = {}\nconnect = {}\nmulticast_scouting = {}\nkey_prefix = {:?}\n",
        toml_strings(&bus.listen),
        toml_strings(&bus.connect),
        bus.multicast_scouting,
        bus.key_prefix
    )
}

fn toml_strings(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(", "))
}

fn toml_f64s(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
    format!("[{}]", items.join(", "))
}

/// How a daemon reaches its autopilot, and where that autopilot's local frame lies.
#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotLink {
    /// `[autopilot] connection`.
    pub connection: String,
    /// `core.mission.local_origin_ned_m`: the emulator reports the shared frame itself; real
    /// PX4's EKF puts its origin where the drone stood when it first had a GNSS fix.
    pub local_origin_ned_m: [f64; 3],
    /// `[clock] rate`: the autopilot's simulated seconds per wall second.
    pub clock_rate: f64,
}

impl AutopilotLink {
    /// An emulated Pixhawk on a pseudo-terminal.
    pub fn pty(path: &Path) -> Self {
        Self {
            connection: format!("serial:{}:921600", path.display()),
            local_origin_ned_m: [0.0; 3],
            clock_rate: 1.0,
        }
    }
}

/// Daemon `drone`'s TOML (interfaces7.md): the core flies the world's formation, the autopilot
/// is on `autopilot`, Zenoh stays on loopback, and the load rests where the built `world` placed
/// it.
pub fn daemon_toml(
    plan: &Plan,
    world: &World,
    drone: u8,
    autopilot: &AutopilotLink,
    endpoints: &Endpoints,
    log_dir: &Path,
) -> String {
    let i = usize::from(drone - 1);
    let start = world.load();
    let (_, _, start_yaw) = start.att.euler_angles();
    let world = world.config();
    let load = &world.load;
    let cam = &world.sensors.camera;
    let mut s = String::new();
    // `write!` into a String cannot fail.
    let _ = write!(
        s,
        "# slung-hil demo: drone {drone} of {n}\n\
         [core]\ndrone_id = {drone}\ndrones = {n}\n\n\
         [core.formation]\nradius_m = {r:?}\ncable_length_m = {l:?}\nattach_radius_m = {ra:?}\nload_attach_z_m = {az:?}\n\
         drone_attach_z_m = {dz:?}\nload_mass_kg = {mass:?}\ndrone_mass_kg = {drone_mass:?}\n\n\
         [core.mission]\nlocal_origin_ned_m = {origin}\nload_rest_z_m = {rest_z:?}\nload_start_ned_m = [{x0:?}, {y0:?}]\n\
         load_start_yaw_rad = {yaw0:?}\ntakeoff_height_m = {th:?}\ntension_rate_m_s = {rate:?}\n\n\
         {trajectory}\n\
         [core.safety]\npeer_lost_land_after_s = {pl:?}\n\n\
         [autopilot]\nconnection = {connection:?}\n\n\
         {bus}\n\
         [camera]\nlisten = \"udp:127.0.0.1:{cport}\"\nfx_px = {fx:?}\nfy_px = {fy:?}\ncx_px = {cx:?}\ncy_px = {cy:?}\n\
         width_px = {w:?}\nheight_px = {h:?}\ntilt_deg = {tilt:?}\nposition_frd_m = {cpos}\nmarker_size_m = {ms:?}\n\n\
         [estimator]\nload_inertia_kg_m2 = {inertia}\nmarker_height_m = {marker_h:?}\n\n\
         [log]\ndir = {log:?}\nsync_interval_s = 1.0\n\n\
         [logging]\ntarget = \"stderr\"\nfilter = \"info\"\n\n\
         [shutdown]\nairborne = \"land\"\ntimeout_s = 30.0\n{clock}",
        n = plan.drones,
        r = world.formation_radius_m as f32,
        l = world.cable.length_m as f32,
        ra = load.attach_radius_m as f32,
        az = load.attach_z_m as f32,
        dz = world.drone_attach_frd_m[2] as f32,
        rest_z = start.pos_ned_m.z as f32,
        x0 = start.pos_ned_m.x as f32,
        y0 = start.pos_ned_m.y as f32,
        yaw0 = start_yaw as f32,
        th = plan.takeoff_height_m as f32,
        rate = plan.tension_rate_m_s as f32,
        trajectory = plan.trajectory_toml(),
        pl = plan.peer_lost_land_after_s as f32,
        origin = toml_f64s(&autopilot.local_origin_ned_m),
        connection = autopilot.connection,
        clock = if autopilot.clock_rate == 1.0 {
            String::new()
        } else {
            format!("\n[clock]\nrate = {:?}\n", autopilot.clock_rate)
        },
        bus = bus_toml(&endpoints.daemon_bus(drone)),
        cport = endpoints.camera_ports[i],
        fx = cam.fx_px,
        fy = cam.fy_px,
        cx = cam.cx_px,
        cy = cam.cy_px,
        w = f64::from(cam.width_px),
        h = f64::from(cam.height_px),
        tilt = cam.tilt_deg,
        cpos = toml_f64s(&cam.position_frd_m),
        ms = load.marker_side_m,
        mass = load.mass_kg as f32,
        drone_mass = world.drone.mass_kg as f32,
        inertia = toml_f64s(&load.inertia_kg_m2),
        // The world's marker lies on the load's top face.
        marker_h = load.size_m[2] / 2.0,
        log = log_dir.display().to_string(),
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_firmware::daemon::DaemonConfig;
    use slung_firmware::formation::Formation;

    fn configs() -> (Plan, World, Endpoints, Vec<DaemonConfig>) {
        let plan = Plan::thesis(3);
        let world = World::new(plan.world().unwrap()).unwrap();
        let endpoints = Endpoints::allocate(3).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let daemons = (1..=3)
            .map(|d| {
                let text = daemon_toml(
                    &plan,
                    &world,
                    d,
                    &AutopilotLink::pty(Path::new("/dev/pts/9")),
                    &endpoints,
                    dir.path(),
                );
                let path = dir.path().join(format!("daemon{d}.toml"));
                std::fs::write(&path, text).unwrap();
                DaemonConfig::from_file(&path).unwrap_or_else(|e| panic!("{e}"))
            })
            .collect();
        (plan, world, endpoints, daemons)
    }

    #[test]
    fn generated_configs_validate_and_put_each_drone_in_its_slot() {
        let (_, world, _, daemons) = configs();
        for (k, d) in daemons.iter().enumerate() {
            assert_eq!(usize::from(d.core.drone_id), k + 1);
            let f = Formation::new(&d.core.formation, d.core.drones);
            let (off, yaw) = world.formation_offset(k);
            let slot = f.drone_in_load(k as u8);
            let t = slot.translation.vector;
            // Same place in the load frame and the same heading as the world's start.
            assert!((f64::from(t.x) - off.x).abs() < 1e-5 && (f64::from(t.y) - off.y).abs() < 1e-5);
            assert!((f64::from(t.z) - off.z).abs() < 1e-5, "{} vs {}", t.z, off.z);
            let (_, _, slot_yaw) = slot.rotation.euler_angles();
            let dyaw = slung_firmware::formation::wrap_pi(slot_yaw - yaw as f32);
            assert!(dyaw.abs() < 1e-5);
            // The drone stands where the core expects its slot: straight under it.
            let p = world.drone(k).pos_ned_m;
            assert!((p.x - off.x).abs() < 1e-9 && (p.y - off.y).abs() < 1e-9);
            // The load rests where the core expects it: on the ground, under the formation.
            let m = &d.core.mission;
            let load = world.load().pos_ned_m;
            assert_eq!(m.load_rest_z_m, load.z as f32);
            assert_eq!(m.load_start_ned_m, Some([load.x as f32, load.y as f32]));
            assert_eq!(m.load_start_yaw_rad.map(f32::abs), Some(0.0));
        }
        let cfg = world.config();
        let resting = -cfg.load.size_m[2] / 2.0 + cfg.ground.compression_m;
        assert!((world.load().pos_ned_m.z - resting).abs() < 1e-12);
    }

    #[test]
    fn daemon_camera_is_the_worlds_camera() {
        let (_, world, _, daemons) = configs();
        let world = world.config();
        let cam = &world.sensors.camera;
        for d in &daemons {
            let c = d.camera.as_ref().expect("every demo daemon has a camera");
            assert_eq!(
                (c.fx_px, c.fy_px, c.cx_px, c.cy_px),
                (cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px)
            );
            assert_eq!(
                (c.width_px, c.height_px),
                (f64::from(cam.width_px), f64::from(cam.height_px))
            );
            assert_eq!((c.tilt_deg, c.position_frd_m), (cam.tilt_deg, cam.position_frd_m));
            assert_eq!(c.marker_size_m, world.load.marker_side_m);
        }
    }

    #[test]
    fn daemon_load_model_is_the_worlds_load() {
        let (_, world, _, daemons) = configs();
        let world = world.config();
        let marker = world.load.marker_corners_frd();
        for d in &daemons {
            assert_eq!(
                f64::from(d.core.formation.load_mass_kg),
                f64::from(world.load.mass_kg as f32)
            );
            assert_eq!(
                f64::from(d.core.formation.drone_mass_kg),
                f64::from(world.drone.mass_kg as f32)
            );
            assert_eq!(d.estimator.load_inertia_kg_m2, world.load.inertia_kg_m2);
            // FRD: the marker's plane sits marker_height_m above the load's centre.
            assert!(marker.iter().all(|c| (c.z + d.estimator.marker_height_m).abs() < 1e-12));
        }
    }

    #[test]
    fn each_daemon_listens_on_its_own_port_and_connects_to_the_others() {
        let (_, _, endpoints, daemons) = configs();
        for (k, d) in daemons.iter().enumerate() {
            assert_eq!(d.bus.listen.len(), 1);
            assert_eq!(d.bus.connect.len(), 2);
            assert!(!d.bus.multicast_scouting);
            for (j, other) in daemons.iter().enumerate() {
                assert_eq!(d.bus.connect.contains(&other.bus.listen[0]), j != k);
            }
            // The written table reads back as the session the demo meant.
            assert_eq!(d.bus, endpoints.daemon_bus(d.core.drone_id));
        }
    }

    #[test]
    fn ground_station_listens_on_its_own_port_and_connects_to_every_daemon() {
        let (_, _, endpoints, daemons) = configs();
        let gcs = endpoints.gcs_bus();
        assert_eq!(gcs.mode, BusMode::Peer);
        assert_eq!(gcs.listen, [format!("tcp/127.0.0.1:{}", endpoints.gcs_port)]);
        assert!(!gcs.multicast_scouting);
        assert_eq!(gcs.key_prefix, daemons[0].bus.key_prefix);
        assert_eq!(gcs.connect.len(), daemons.len());
        for d in &daemons {
            assert!(gcs.connect.contains(&d.bus.listen[0]));
            assert!(!d.bus.listen.contains(&gcs.listen[0]));
        }
    }
}
