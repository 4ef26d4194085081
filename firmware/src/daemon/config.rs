//! The daemon's TOML configuration: `[core]` (the core's own config) plus the shell's links.
//!
//! Every table refuses unknown keys; errors name the file and the dotted key
//! (`autopilot.connection`). [`DaemonConfig::from_file`] also runs `CoreConfig::validate`.

use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use nalgebra::Vector3;

pub use crate::config::EstimatorTuning;
use crate::config::{CoreConfig, DEFAULT_STREAMS};
use crate::estimation::MarkerCamera;
use crate::vision::{Camera, CameraMount, Intrinsics};

/// Everything slungd reads from its configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    #[serde(default)]
    pub core: CoreConfig,
    pub autopilot: AutopilotConfig,
    #[serde(default)]
    pub bus: BusConfig,
    pub gcs: Option<GcsConfig>,
    pub camera: Option<CameraConfig>,
    #[serde(default)]
    pub estimator: EstimatorTuning,
    #[serde(default)]
    pub log: LogConfig,
    #[serde(default)]
    pub logging: LoggingConfig,
    #[serde(default)]
    pub shutdown: ShutdownConfig,
    #[serde(default)]
    pub clock: ClockConfig,
}

/// `[clock]`: how fast the daemon's clock runs against the system's monotonic clock. On a drone it
/// is 1; a simulator that runs real PX4 in lockstep N times faster than real time gives its
/// daemons N, so the phases, the trajectory and the timeouts keep PX4's time.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClockConfig {
    pub rate: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self { rate: 1.0 }
    }
}

/// The clock rates `[clock] rate` accepts.
pub const CLOCK_RATES: std::ops::RangeInclusive<f64> = 0.1..=20.0;

/// `[autopilot]`: the MAVLink link to the Pixhawk (system id = `core.drone_id`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutopilotConfig {
    pub connection: Connection,
}

/// A MAVLink connection string as rust-mavlink and MAVSDK spell them.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub enum Connection {
    /// `serial:PATH:BAUD`
    Serial { path: String, baud: u32 },
    /// `udpin:IP:PORT`: bind here, answer whoever sent last.
    UdpIn(SocketAddr),
    /// `udpout:IP:PORT`: send there from an ephemeral port.
    UdpOut(SocketAddr),
    /// `tcpin:IP:PORT`: listen, serve one client at a time.
    TcpIn(SocketAddr),
    /// `tcpout:IP:PORT`: connect there.
    TcpOut(SocketAddr),
}

impl TryFrom<String> for Connection {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl std::str::FromStr for Connection {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (scheme, rest) = s.split_once(':').ok_or_else(|| {
            format!("`{s}` is not SCHEME:ADDRESS (serial:PATH:BAUD, udpin:IP:PORT, udpout, tcpin, tcpout)")
        })?;
        let addr = || {
            rest.parse::<SocketAddr>()
                .map_err(|e| format!("`{s}`: `{rest}` is not IP:PORT ({e})"))
        };
        match scheme {
            "serial" => {
                let (path, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| format!("`{s}` is not serial:PATH:BAUD"))?;
                let baud = baud
                    .parse::<u32>()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| format!("`{s}`: baud rate `{baud}` is not a positive integer"))?;
                if path.is_empty() {
                    return Err(format!("`{s}`: empty serial device path"));
                }
                Ok(Self::Serial {
                    path: path.to_string(),
                    baud,
                })
            }
            "udpin" => addr().map(Self::UdpIn),
            "udpout" => addr().map(Self::UdpOut),
            "tcpin" => addr().map(Self::TcpIn),
            "tcpout" => addr().map(Self::TcpOut),
            other => Err(format!(
                "`{s}`: unknown scheme `{other}` (serial, udpin, udpout, tcpin, tcpout)"
            )),
        }
    }
}

impl fmt::Display for Connection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
            Self::UdpIn(a) => write!(f, "udpin:{a}"),
            Self::UdpOut(a) => write!(f, "udpout:{a}"),
            Self::TcpIn(a) => write!(f, "tcpin:{a}"),
            Self::TcpOut(a) => write!(f, "tcpout:{a}"),
        }
    }
}

/// `[bus]`: the Zenoh session.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BusConfig {
    pub mode: BusMode,
    /// Zenoh endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (peers or a router).
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    pub key_prefix: String,
    /// A full Zenoh configuration file (TLS, authentication); the keys above override it.
    pub zenoh_config: Option<PathBuf>,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            mode: BusMode::Peer,
            listen: vec!["tcp/0.0.0.0:7447".to_string()],
            connect: Vec::new(),
            multicast_scouting: true,
            key_prefix: "slung".to_string(),
            zenoh_config: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BusMode {
    Peer,
    /// Through a Zenoh router.
    Client,
}

/// What QGroundControl needs that the default streams stop: (message id, PX4's Onboard rate, Hz).
const GCS_STREAMS: [(u16, f32); 2] = [(1, 5.0), (2, 1.0)];

/// `[gcs]`: forward the autopilot's MAVLink to QGroundControl and back.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GcsConfig {
    /// `udpout:IP:PORT` (QGC listens on 14550) or `udpin:IP:PORT`.
    pub forward: Connection,
}

/// `[camera]`: where marker observations arrive and the camera that made them.
///
/// Every drone of the formation is taken to carry the same camera on the same mount.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// `udp:IP:PORT`
    pub listen: UdpEndpoint,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub width_px: f64,
    pub height_px: f64,
    /// Optical axis tilt from straight down towards the nose.
    pub tilt_deg: f64,
    /// The camera's optical centre in the body (FRD) frame.
    pub position_frd_m: [f64; 3],
    /// Side length of the square marker on the load.
    pub marker_size_m: f64,
}

impl CameraConfig {
    /// The camera and marker as the portable estimation takes them.
    pub fn marker_camera(&self) -> MarkerCamera {
        MarkerCamera {
            camera: Camera {
                intrinsics: Intrinsics {
                    fx_px: self.fx_px,
                    fy_px: self.fy_px,
                    cx_px: self.cx_px,
                    cy_px: self.cy_px,
                    width_px: self.width_px,
                    height_px: self.height_px,
                },
                mount: CameraMount::tilted_forward(self.tilt_deg.to_radians(), Vector3::from(self.position_frd_m)),
            },
            marker_side_m: self.marker_size_m,
        }
    }
}

/// `udp:IP:PORT`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub struct UdpEndpoint(pub SocketAddr);

impl TryFrom<String> for UdpEndpoint {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        let rest = s
            .strip_prefix("udp:")
            .ok_or_else(|| format!("`{s}` is not udp:IP:PORT"))?;
        rest.parse()
            .map(Self)
            .map_err(|e| format!("`{s}`: `{rest}` is not IP:PORT ({e})"))
    }
}

/// `[log]`: the per-flight ULog files.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    pub dir: PathBuf,
    /// Sync period: the file is written up to here (after a SIGKILL it reads up to the last
    /// sync) and fsynced in the background.
    pub sync_interval_s: f64,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            dir: PathBuf::from("/var/lib/slungd/logs"),
            sync_interval_s: 1.0,
        }
    }
}

/// `[logging]`: tracing output.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoggingConfig {
    pub target: LogTarget,
    /// tracing EnvFilter syntax; RUST_LOG overrides it.
    pub filter: String,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            target: LogTarget::Stderr,
            filter: "info".to_string(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogTarget {
    Stderr,
    Journald,
}

/// `[shutdown]`: what SIGTERM does while airborne.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShutdownConfig {
    pub airborne: AirborneShutdown,
    /// Longest wait for landing before exiting anyway.
    pub timeout_s: f64,
}

impl Default for ShutdownConfig {
    fn default() -> Self {
        Self {
            airborne: AirborneShutdown::Land,
            timeout_s: 60.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AirborneShutdown {
    Hold,
    Land,
}

/// A configuration file that cannot be used: which file, which key, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigFileError {
    pub file: PathBuf,
    /// Dotted TOML key (`autopilot.connection`); empty when the file as a whole is the problem.
    pub key: String,
    pub problem: String,
}

impl fmt::Display for ConfigFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.file.display(), self.problem)
        } else {
            write!(f, "{}: key `{}`: {}", self.file.display(), self.key, self.problem)
        }
    }
}

impl std::error::Error for ConfigFileError {}

impl DaemonConfig {
    /// Reads and validates a configuration file.
    pub fn from_file(path: &Path) -> Result<DaemonConfig, ConfigFileError> {
        Self::read(path).map(|(config, _)| config)
    }

    /// Reads and validates a configuration file; also returns its text (the flight log keeps it).
    pub fn read(path: &Path) -> Result<(DaemonConfig, String), ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigFileError {
            file: path.to_path_buf(),
            key: String::new(),
            problem: format!("cannot read: {e}"),
        })?;
        let config = Self::from_toml(&text).map_err(|(key, problem)| ConfigFileError {
            file: path.to_path_buf(),
            key,
            problem,
        })?;
        Ok((config, text))
    }

    /// Parses and validates TOML text; the error is (dotted key, problem).
    pub fn from_toml(text: &str) -> Result<DaemonConfig, (String, String)> {
        let de = toml::Deserializer::parse(text).map_err(|e| (String::new(), e.message().to_string()))?;
        let config: DaemonConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let inner = e.into_inner();
            let mut problem = inner.message().to_string();
            if let Some(span) = inner.span() {
                let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                problem = format!("{problem} (line {line})");
            }
            // serde_path_to_error writes "." for the root.
            (if key == "." { String::new() } else { key }, problem)
        })?;
        let config = config.with_gcs_streams();
        config.validate()?;
        Ok(config)
    }

    /// With `[gcs]` forwarding and the default streams, SYS_STATUS (health and battery) and
    /// SYSTEM_TIME go on at PX4's Onboard rates, for QGroundControl to show: the default stops
    /// them, as nothing else reads them. A stream list of the user's own stays as it is.
    fn with_gcs_streams(mut self) -> Self {
        let streams = &mut self.core.offboard.streams;
        let default = streams.iter().map(|s| (s.message_id, s.rate_hz)).eq(DEFAULT_STREAMS);
        if self.gcs.is_some() && default {
            for s in streams.iter_mut() {
                if let Some((_, hz)) = GCS_STREAMS.iter().find(|(id, _)| *id == s.message_id) {
                    s.rate_hz = *hz;
                }
            }
        }
        self
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let fail = |key: &str, problem: &str| Err((key.to_string(), problem.to_string()));
        if let Err(e) = self.core.validate() {
            return fail(&format!("core.{}", e.key), e.problem);
        }
        if self.bus.key_prefix.is_empty() || self.bus.key_prefix.contains(['*', '$', '?', '#']) {
            return fail("bus.key_prefix", "must be a non-empty key expression without wildcards");
        }
        if self.bus.mode == BusMode::Client && self.bus.connect.is_empty() {
            return fail("bus.connect", "client mode needs the router's endpoint");
        }
        if let Some(gcs) = &self.gcs
            && !matches!(gcs.forward, Connection::UdpIn(_) | Connection::UdpOut(_))
        {
            return fail("gcs.forward", "must be udpout:IP:PORT or udpin:IP:PORT");
        }
        if let Some(c) = &self.camera {
            for (key, v) in [
                ("camera.fx_px", c.fx_px),
                ("camera.fy_px", c.fy_px),
                ("camera.width_px", c.width_px),
                ("camera.height_px", c.height_px),
                ("camera.marker_size_m", c.marker_size_m),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return fail(key, "must be a finite number > 0");
                }
            }
            if !(c.cx_px.is_finite() && c.cy_px.is_finite() && c.position_frd_m.iter().all(|v| v.is_finite())) {
                return fail("camera", "cx_px, cy_px and position_frd_m must be finite");
            }
            if !(c.tilt_deg.is_finite() && (-90.0..=90.0).contains(&c.tilt_deg)) {
                return fail("camera.tilt_deg", "must be -90..=90");
            }
        }
        let e = &self.estimator;
        for (key, v) in [
            ("estimator.publish_rate_hz", e.publish_rate_hz),
            // Unset means the filter's default: nothing to check.
            ("estimator.gate_chi2", e.gate_chi2.unwrap_or(1.0)),
            ("estimator.max_coast_s", e.max_coast_s.unwrap_or(1.0)),
            (
                "estimator.load_inertia_kg_m2",
                e.load_inertia_kg_m2.iter().copied().fold(f64::INFINITY, f64::min),
            ),
            ("estimator.pixel_sigma_px", e.pixel_sigma_px),
            ("estimator.drone_pos_sigma_m", e.drone_pos_sigma_m),
            ("estimator.drone_att_sigma_rad", e.drone_att_sigma_rad),
            ("estimator.cable_accel_m_s2_rt_hz", e.cable_accel_m_s2_rt_hz),
            ("estimator.cable_ang_accel_rad_s2_rt_hz", e.cable_ang_accel_rad_s2_rt_hz),
            ("log.sync_interval_s", self.log.sync_interval_s),
            ("shutdown.timeout_s", self.shutdown.timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return fail(key, "must be a finite number > 0");
            }
        }
        if !e.marker_height_m.is_finite() {
            return fail("estimator.marker_height_m", "must be finite");
        }
        if !(self.clock.rate.is_finite() && CLOCK_RATES.contains(&self.clock.rate)) {
            return fail("clock.rate", "must be between 0.1 and 20 (1 on a drone)");
        }
        if self.log.dir.as_os_str().is_empty() {
            return fail("log.dir", "must not be empty");
        }
        if let Err(err) = tracing_subscriber::EnvFilter::try_new(&self.logging.filter) {
            return fail("logging.filter", &format!("not an EnvFilter: {err}"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[core]
drone_id = 2
drones = 3

[autopilot]
connection = "serial:/dev/ttyAMA0:921600"

[bus]
listen = ["tcp/127.0.0.1:7447"]
connect = ["tcp/127.0.0.1:7448"]
multicast_scouting = false

[gcs]
forward = "udpout:127.0.0.1:14550"

[camera]
listen = "udp:127.0.0.1:14600"
fx_px = 600.0
fy_px = 600.0
cx_px = 320.0
cy_px = 240.0
width_px = 640.0
height_px = 480.0
tilt_deg = 30.0
position_frd_m = [0.1, 0.0, 0.05]
marker_size_m = 0.2

[log]
dir = "/tmp/slungd-logs"
sync_interval_s = 0.5

[logging]
target = "journald"
filter = "info,slung_firmware=debug"

[shutdown]
airborne = "hold"
timeout_s = 30.0
"#;

    fn key_of_error(text: &str) -> String {
        DaemonConfig::from_toml(text).expect_err("the text is invalid").0
    }

    #[test]
    fn good_file_parses_every_table() {
        let c = DaemonConfig::from_toml(GOOD).expect("valid config");
        assert_eq!(c.core.drone_id, 2);
        assert_eq!(
            c.autopilot.connection,
            Connection::Serial {
                path: "/dev/ttyAMA0".into(),
                baud: 921_600
            }
        );
        assert!(!c.bus.multicast_scouting);
        assert_eq!(
            c.gcs.map(|g| g.forward),
            Some(Connection::UdpOut("127.0.0.1:14550".parse().unwrap()))
        );
        assert_eq!(c.camera.map(|c| c.listen.0.port()), Some(14600));
        assert_eq!(c.logging.target, LogTarget::Journald);
        assert_eq!(c.shutdown.airborne, AirborneShutdown::Hold);
    }

    #[test]
    fn clock_rate_defaults_to_one_and_is_range_checked() {
        assert_eq!(DaemonConfig::from_toml(GOOD).expect("valid config").clock.rate, 1.0);
        let at = |rate: &str| format!("{GOOD}\n[clock]\nrate = {rate}\n");
        assert_eq!(
            DaemonConfig::from_toml(&at("2.0")).expect("valid config").clock.rate,
            2.0
        );
        for bad in ["0.0", "0.05", "25.0", "nan", "inf"] {
            assert_eq!(key_of_error(&at(bad)), "clock.rate", "rate = {bad}");
        }
    }

    #[test]
    fn a_gcs_forward_keeps_the_streams_qgroundcontrol_shows() {
        let rate = |c: &DaemonConfig, id: u16| {
            c.core
                .offboard
                .streams
                .iter()
                .find(|s| s.message_id == id)
                .map(|s| s.rate_hz)
        };
        let with_gcs = DaemonConfig::from_toml(GOOD).expect("valid config");
        let without = DaemonConfig::from_toml(&GOOD.replace("[gcs]\nforward = \"udpout:127.0.0.1:14550\"", ""))
            .expect("valid config");
        assert!(without.gcs.is_none());
        for (id, gcs_hz) in [(1, Some(5.0)), (2, Some(1.0)), (111, Some(0.0)), (331, Some(50.0))] {
            assert_eq!(rate(&with_gcs, id), gcs_hz, "message {id} with [gcs]");
        }
        for id in [1, 2, 111] {
            assert_eq!(rate(&without, id), Some(0.0), "message {id} stopped without [gcs]");
        }
        // A list of the user's own is what they asked for.
        let own = GOOD.replace(
            "[autopilot]",
            "[[core.offboard.streams]]\nmessage_id = 331\nrate_hz = 30.0\n\n[autopilot]",
        );
        let own = DaemonConfig::from_toml(&own).expect("valid config");
        assert_eq!(own.core.offboard.streams.len(), 1);
        assert_eq!(rate(&own, 1), None);
    }

    #[test]
    fn unknown_key_is_named_with_its_path() {
        let text = GOOD.replace("sync_interval_s = 0.5", "sync_interval_s = 0.5\nsync_every = 2");
        let (key, problem) = DaemonConfig::from_toml(&text).expect_err("unknown key");
        assert_eq!(key, "log.sync_every");
        assert!(problem.contains("sync_every"), "{problem}");
    }

    #[test]
    fn bad_connection_string_names_the_key() {
        for bad in [
            "serial:/dev/ttyAMA0",
            "udpin:localhost",
            "carrier-pigeon:1",
            "serial:/dev/x:fast",
        ] {
            let text = GOOD.replace("serial:/dev/ttyAMA0:921600", bad);
            assert_eq!(key_of_error(&text), "autopilot.connection", "{bad}");
        }
    }

    #[test]
    fn bad_enum_values_name_the_key() {
        assert_eq!(
            key_of_error(&GOOD.replace("\"hold\"", "\"panic\"")),
            "shutdown.airborne"
        );
        assert_eq!(
            key_of_error(&GOOD.replace("\"journald\"", "\"syslog\"")),
            "logging.target"
        );
    }

    #[test]
    fn core_validation_is_reported_under_core() {
        assert_eq!(
            key_of_error(&GOOD.replace("drone_id = 2", "drone_id = 7")),
            "core.drone_id"
        );
    }

    #[test]
    fn all_connection_schemes_parse_and_print_back() {
        for s in [
            "serial:/dev/ttyUSB0:57600",
            "udpin:0.0.0.0:14540",
            "udpout:127.0.0.1:14550",
            "tcpin:0.0.0.0:5760",
            "tcpout:127.0.0.1:5760",
        ] {
            let c: Connection = s.parse().expect("valid connection string");
            assert_eq!(c.to_string(), s);
        }
    }

    #[test]
    fn missing_autopilot_table_is_an_error() {
        let (key, problem) = DaemonConfig::from_toml("[core]\ndrone_id = 1\n").expect_err("no [autopilot]");
        assert!(key.is_empty(), "{key}");
        assert!(problem.contains("autopilot"), "{problem}");
    }
}
