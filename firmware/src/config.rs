//! The core's one configuration struct, loadable from TOML by the daemon (serde).
//!
//! Every section has defaults from DESIGN.md and the thesis's real rig, so an empty file is a
//! valid configuration for drone 1 of 3. [`CoreConfig::validate`] names the offending key.

use core::fmt;

use serde::Deserialize;

/// Most drones in one formation; fixes the size of every peer table.
pub const MAX_DRONES: usize = 8;
/// Most waypoints in a waypoint trajectory.
pub const MAX_WAYPOINTS: usize = 16;
/// Most telemetry streams requested from the autopilot with SET_MESSAGE_INTERVAL.
pub const MAX_STREAMS: usize = 12;

/// The streams [`OffboardConfig::default`] requests: (MAVLink message id, Hz; 0 stops it).
pub const DEFAULT_STREAMS: [(u16, f32); 10] = [
    (331, 50.0), // ODOMETRY
    (30, 0.0),   // ATTITUDE: PX4's onboard link sends it at 100 Hz
    (31, 0.0),   // ATTITUDE_QUATERNION
    (32, 0.0),   // LOCAL_POSITION_NED
    (245, 5.0),  // EXTENDED_SYS_STATE
    (147, 1.0),  // BATTERY_STATUS
    (105, 0.0),  // HIGHRES_IMU
    (1, 0.0),    // SYS_STATUS
    (2, 0.0),    // SYSTEM_TIME
    (111, 0.0),  // TIMESYNC
];

/// Whole seconds as configured, to the microseconds the core counts in.
pub(crate) fn secs_to_us(seconds: f32) -> u64 {
    if seconds.is_finite() && seconds > 0.0 {
        (seconds as f64 * 1e6) as u64
    } else {
        0
    }
}

/// The configuration of one drone's core.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoreConfig {
    /// This drone's id, 1..=drones; also its MAVLink system id.
    pub drone_id: u8,
    /// Number of drones in the formation (ids 1..=drones), 3..=MAX_DRONES.
    pub drones: u8,
    pub offboard: OffboardConfig,
    pub formation: FormationConfig,
    pub mission: MissionConfig,
    pub trajectory: TrajectoryConfig,
    pub coordination: CoordinationConfig,
    pub safety: SafetyConfig,
}

impl Default for CoreConfig {
    fn default() -> Self {
        Self {
            drone_id: 1,
            drones: 3,
            offboard: OffboardConfig::default(),
            formation: FormationConfig::default(),
            mission: MissionConfig::default(),
            trajectory: TrajectoryConfig::default(),
            coordination: CoordinationConfig::default(),
            safety: SafetyConfig::default(),
        }
    }
}

/// One telemetry stream to request: MAVLink message id and rate; a rate of 0 stops the stream.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamRequest {
    pub message_id: u16,
    pub rate_hz: f32,
}

/// The session with the autopilot (PX4 over MAVLink or uXRCE-DDS).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OffboardConfig {
    /// Setpoint stream rate; PX4 needs > 2 Hz, the thesis flew at 20 Hz or more.
    pub setpoint_rate_hz: f32,
    /// Our heartbeat to the autopilot.
    pub heartbeat_period_s: f32,
    /// PX4 refuses OFFBOARD until setpoints have streamed for about 1 s.
    pub offboard_warmup_s: f32,
    /// An unacknowledged command is resent after this (MAVLink's 0.5 s), confirmation + 1.
    pub ack_timeout_s: f32,
    /// Sends of one command before giving up on it.
    pub max_attempts: u8,
    /// Wait between re-requesting an arm or a mode change that has not taken effect.
    pub reconcile_interval_s: f32,
    /// The autopilot's timestamps going back by more than this means it rebooted.
    pub reboot_backstep_s: f32,
    /// Our MAVLink component id (MAV_COMP_ID_ONBOARD_COMPUTER).
    pub source_component: u16,
    /// The autopilot's component id.
    pub target_component: u8,
    /// Streams requested on connection and after every autopilot reboot.
    pub streams: heapless::Vec<StreamRequest, MAX_STREAMS>,
}

impl Default for OffboardConfig {
    fn default() -> Self {
        let mut streams = heapless::Vec::new();
        // ODOMETRY, EXTENDED_SYS_STATE, BATTERY_STATUS. ODOMETRY is the EKF's whole state (position,
        // velocity, attitude, rates) from one sample, so ATTITUDE_QUATERNION and LOCAL_POSITION_NED,
        // which split it over two messages PX4 sends at different instants, are stopped. So is what
        // nothing here reads: HIGHRES_IMU, SYS_STATUS, SYSTEM_TIME and TIMESYNC (PX4's requests
        // to sync the companion's clock, which only matters for timestamps sent to it). Each
        // message wakes the daemon.
        for (message_id, rate_hz) in DEFAULT_STREAMS {
            // DEFAULT_STREAMS always fits MAX_STREAMS.
            let _ = streams.push(StreamRequest { message_id, rate_hz });
        }
        Self {
            setpoint_rate_hz: 30.0,
            heartbeat_period_s: 1.0,
            offboard_warmup_s: 1.2,
            ack_timeout_s: 0.5,
            max_attempts: 5,
            reconcile_interval_s: 1.0,
            reboot_backstep_s: 0.5,
            source_component: 191,
            target_component: 1,
            streams,
        }
    }
}

/// The virtual structure (Eq. 3.5); defaults are the real rig of the thesis.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FormationConfig {
    /// Radius of the drones' circle around the load centre.
    pub radius_m: f32,
    pub cable_length_m: f32,
    /// Radius of the cable attachment points on the load.
    pub attach_radius_m: f32,
    /// Height of the load's attachment points in the load frame (FRD: negative is above the centre).
    pub load_attach_z_m: f32,
    /// How far below its centre a drone's cable is attached.
    pub drone_attach_z_m: f32,
    /// Angle of drone slot 0 about the load's z axis; slots follow every 2 pi / n.
    pub slot0_angle_rad: f32,
    /// The load reference stops when two drones come closer than this...
    pub min_distance_m: f32,
    /// ... or farther apart than this.
    pub max_distance_m: f32,
    /// No drone setpoint below this height above the ground (z = 0).
    pub min_height_m: f32,
    /// Mass of the load, for the cable-pull feed-forward.
    pub load_mass_kg: f32,
    /// Mass of one drone, for the cable-pull feed-forward.
    pub drone_mass_kg: f32,
    /// Feed the cable's nominal horizontal pull forward as an acceleration setpoint, so that the
    /// autopilot's velocity integrator, which holds it in fixed world axes, need not follow it
    /// round when the formation turns (without it a turning formation shrinks and the load lags).
    pub cable_feedforward: bool,
}

impl Default for FormationConfig {
    fn default() -> Self {
        Self {
            radius_m: 1.25,
            cable_length_m: 2.2,
            attach_radius_m: 0.095,
            load_attach_z_m: 0.0,
            drone_attach_z_m: 0.0,
            slot0_angle_rad: 0.0,
            min_distance_m: 0.7,
            max_distance_m: 4.0,
            min_height_m: 1.0,
            load_mass_kg: 1.62,
            drone_mass_kg: 2.0,
            cable_feedforward: true,
        }
    }
}

/// The flight's phases: take-off, tensioning, lowering.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionConfig {
    /// This drone's local NED origin (its EKF origin) in the shared world frame.
    pub local_origin_ned_m: [f32; 3],
    /// World z of the load's centre when it rests on the ground (NED: negative is up).
    pub load_rest_z_m: f32,
    /// Where the load starts, in the world frame; without it, the centroid of the drones.
    pub load_start_ned_m: Option<[f32; 2]>,
    /// Load yaw at the start; without it, slot 0 faces the drone with the lowest id.
    pub load_start_yaw_rad: Option<f32>,
    /// Height the load is lifted to by Tensioning.
    pub takeoff_height_m: f32,
    /// Rate at which Tensioning raises, and Lowering lowers, the load reference.
    pub tension_rate_m_s: f32,
    /// TakeoffPreTension holds the formation this much lower, cables slack.
    pub takeoff_lowering_m: f32,
    /// A drone is "at height" within this distance of its setpoint.
    pub at_height_tolerance_m: f32,
    /// Leave Setup without a ground-station Start command.
    pub auto_start: bool,
}

impl Default for MissionConfig {
    fn default() -> Self {
        Self {
            local_origin_ned_m: [0.0; 3],
            load_rest_z_m: -0.1,
            load_start_ned_m: None,
            load_start_yaw_rad: None,
            takeoff_height_m: 1.0,
            tension_rate_m_s: 0.05,
            takeoff_lowering_m: 0.3,
            at_height_tolerance_m: 0.15,
            auto_start: false,
        }
    }
}

/// The load trajectories of the Mission phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum TrajectoryKind {
    Hover,
    Circle,
    #[serde(rename = "figure8")]
    FigureEight,
    Line,
    #[serde(alias = "steps")]
    Waypoints,
}

/// The Mission trajectory, relative to where the load is when the mission starts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    pub kind: TrajectoryKind,
    /// Circle and figure-eight radius; line amplitude.
    pub radius_m: f32,
    /// Circle speed, figure-eight and line peak speed, waypoint cruise speed.
    pub speed_m_s: f32,
    /// Length of a periodic trajectory before it winds down and the mission is done.
    pub duration_s: f32,
    /// Line direction (normalised by the core).
    pub line_direction_ned: [f32; 3],
    /// Waypoints relative to the mission start.
    pub waypoints_ned_m: heapless::Vec<[f32; 3], MAX_WAYPOINTS>,
    /// Limits the commanded speed.
    pub max_speed_m_s: f32,
    /// Limits acceleration: start and stop ramps, centripetal, waypoint braking.
    pub max_accel_m_s2: f32,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            kind: TrajectoryKind::Circle,
            radius_m: 2.0,
            speed_m_s: 0.5,
            duration_s: 60.0,
            line_direction_ned: [1.0, 0.0, 0.0],
            waypoints_ned_m: heapless::Vec::new(),
            max_speed_m_s: 2.0,
            max_accel_m_s2: 2.0,
        }
    }
}

/// The PeerStatus exchange.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoordinationConfig {
    /// How often this drone publishes its PeerStatus (and on every phase change).
    pub status_period_s: f32,
    /// A peer silent for this long is lost.
    pub peer_timeout_s: f32,
}

impl Default for CoordinationConfig {
    fn default() -> Self {
        Self {
            status_period_s: 0.1,
            peer_timeout_s: 0.5,
        }
    }
}

/// Failsafe times and thresholds (DESIGN.md §2).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// No message from the autopilot for this long: link lost, Hold.
    pub autopilot_link_timeout_s: f32,
    /// After this long in Hold with a peer still lost, lower the load and land.
    pub peer_lost_land_after_s: f32,
    /// No valid load estimate for this long: fall back to the quasi-static estimate.
    pub estimator_timeout_s: f32,
    /// Battery fraction below which the formation lands.
    pub battery_low_fraction: f32,
    /// The battery must stay low this long (voltage sag under load is not a reason to land).
    pub battery_low_hold_s: f32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            autopilot_link_timeout_s: 1.0,
            peer_lost_land_after_s: 5.0,
            estimator_timeout_s: 0.5,
            battery_low_fraction: 0.2,
            battery_low_hold_s: 2.0,
        }
    }
}

/// A configuration value the core cannot work with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ConfigError {
    /// The TOML key, as `section.key`.
    pub key: &'static str,
    pub problem: &'static str,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "config key `{}`: {}", self.key, self.problem)
    }
}

fn positive(key: &'static str, value: f32) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError {
            key,
            problem: "must be a finite number > 0",
        })
    }
}

fn non_negative(key: &'static str, value: f32) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError {
            key,
            problem: "must be a finite number >= 0",
        })
    }
}

fn finite(key: &'static str, values: &[f32]) -> Result<(), ConfigError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ConfigError {
            key,
            problem: "must be finite",
        })
    }
}

impl CoreConfig {
    /// Checks every value the core relies on; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(3..=MAX_DRONES as u8).contains(&self.drones) {
            return Err(ConfigError {
                key: "drones",
                problem: "must be 3..=8 (three cables fix the load's pose)",
            });
        }
        if self.drone_id == 0 || self.drone_id > self.drones {
            return Err(ConfigError {
                key: "drone_id",
                problem: "must be 1..=drones",
            });
        }
        let o = &self.offboard;
        if !(o.setpoint_rate_hz.is_finite() && o.setpoint_rate_hz >= 20.0 && o.setpoint_rate_hz <= 1000.0) {
            return Err(ConfigError {
                key: "offboard.setpoint_rate_hz",
                problem: "must be 20..=1000",
            });
        }
        positive("offboard.heartbeat_period_s", o.heartbeat_period_s)?;
        if !(o.offboard_warmup_s.is_finite() && o.offboard_warmup_s >= 1.0) {
            return Err(ConfigError {
                key: "offboard.offboard_warmup_s",
                problem: "must be >= 1.0 (PX4 needs about 1 s)",
            });
        }
        positive("offboard.ack_timeout_s", o.ack_timeout_s)?;
        if o.source_component > 255 {
            return Err(ConfigError {
                key: "offboard.source_component",
                problem: "must be a MAVLink component id, 0..=255",
            });
        }
        if o.max_attempts == 0 {
            return Err(ConfigError {
                key: "offboard.max_attempts",
                problem: "must be >= 1",
            });
        }
        positive("offboard.reconcile_interval_s", o.reconcile_interval_s)?;
        positive("offboard.reboot_backstep_s", o.reboot_backstep_s)?;
        for s in &o.streams {
            // 0 stops the stream.
            non_negative("offboard.streams.rate_hz", s.rate_hz)?;
        }
        let f = &self.formation;
        positive("formation.radius_m", f.radius_m)?;
        positive("formation.cable_length_m", f.cable_length_m)?;
        finite("formation.attach_radius_m", &[f.attach_radius_m])?;
        if !(f.attach_radius_m >= 0.0 && f.attach_radius_m < f.radius_m) {
            return Err(ConfigError {
                key: "formation.attach_radius_m",
                problem: "must be 0 <= attach radius < radius_m",
            });
        }
        if f.cable_length_m <= f.radius_m - f.attach_radius_m {
            return Err(ConfigError {
                key: "formation.cable_length_m",
                problem: "must exceed radius_m - attach_radius_m (the cable could not reach)",
            });
        }
        finite("formation.load_attach_z_m", &[f.load_attach_z_m])?;
        finite("formation.drone_attach_z_m", &[f.drone_attach_z_m])?;
        finite("formation.slot0_angle_rad", &[f.slot0_angle_rad])?;
        positive("formation.min_distance_m", f.min_distance_m)?;
        if !(f.max_distance_m.is_finite() && f.max_distance_m > f.min_distance_m) {
            return Err(ConfigError {
                key: "formation.max_distance_m",
                problem: "must be finite and > min_distance_m",
            });
        }
        finite("formation.min_height_m", &[f.min_height_m])?;
        positive("formation.load_mass_kg", f.load_mass_kg)?;
        positive("formation.drone_mass_kg", f.drone_mass_kg)?;
        let m = &self.mission;
        finite("mission.local_origin_ned_m", &m.local_origin_ned_m)?;
        finite("mission.load_rest_z_m", &[m.load_rest_z_m])?;
        if let Some(p) = m.load_start_ned_m {
            finite("mission.load_start_ned_m", &p)?;
        }
        if let Some(y) = m.load_start_yaw_rad {
            finite("mission.load_start_yaw_rad", &[y])?;
        }
        positive("mission.takeoff_height_m", m.takeoff_height_m)?;
        positive("mission.tension_rate_m_s", m.tension_rate_m_s)?;
        finite("mission.takeoff_lowering_m", &[m.takeoff_lowering_m])?;
        if m.takeoff_lowering_m < 0.0 {
            return Err(ConfigError {
                key: "mission.takeoff_lowering_m",
                problem: "must be >= 0",
            });
        }
        positive("mission.at_height_tolerance_m", m.at_height_tolerance_m)?;
        let t = &self.trajectory;
        positive("trajectory.radius_m", t.radius_m)?;
        positive("trajectory.speed_m_s", t.speed_m_s)?;
        positive("trajectory.duration_s", t.duration_s)?;
        positive("trajectory.max_speed_m_s", t.max_speed_m_s)?;
        positive("trajectory.max_accel_m_s2", t.max_accel_m_s2)?;
        finite("trajectory.line_direction_ned", &t.line_direction_ned)?;
        let [x, y, z] = t.line_direction_ned;
        if x * x + y * y + z * z < 1e-6 {
            return Err(ConfigError {
                key: "trajectory.line_direction_ned",
                problem: "must not be zero",
            });
        }
        for w in &t.waypoints_ned_m {
            finite("trajectory.waypoints_ned_m", w)?;
        }
        if t.kind == TrajectoryKind::Waypoints && t.waypoints_ned_m.is_empty() {
            return Err(ConfigError {
                key: "trajectory.waypoints_ned_m",
                problem: "a waypoint trajectory needs a waypoint",
            });
        }
        let c = &self.coordination;
        positive("coordination.status_period_s", c.status_period_s)?;
        if !(c.peer_timeout_s.is_finite() && c.peer_timeout_s > c.status_period_s) {
            return Err(ConfigError {
                key: "coordination.peer_timeout_s",
                problem: "must exceed status_period_s",
            });
        }
        let s = &self.safety;
        positive("safety.autopilot_link_timeout_s", s.autopilot_link_timeout_s)?;
        positive("safety.peer_lost_land_after_s", s.peer_lost_land_after_s)?;
        positive("safety.estimator_timeout_s", s.estimator_timeout_s)?;
        if !(s.battery_low_fraction.is_finite() && (0.0..1.0).contains(&s.battery_low_fraction)) {
            return Err(ConfigError {
                key: "safety.battery_low_fraction",
                problem: "must be in [0, 1)",
            });
        }
        finite("safety.battery_low_hold_s", &[s.battery_low_hold_s])?;
        Ok(())
    }
}

/// `[estimator]`: optional tuning on top of `EstimatorConfig::new`'s defaults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorTuning {
    /// How often load_pose_estimate is computed and published.
    pub publish_rate_hz: f64,
    /// Mahalanobis gate (chi-square, 6 dof); unset: the filter's default (99.9 %).
    pub gate_chi2: Option<f64>,
    /// Without an accepted observation for this long the estimate is invalid; unset: the
    /// filter's default (1 s).
    pub max_coast_s: Option<f64>,
    /// Principal moments of inertia of the load (FRD axes); its mass is `core.formation.load_mass_kg`.
    pub load_inertia_kg_m2: [f64; 3],
    /// Height of the marker's centre above the load's centre.
    pub marker_height_m: f64,
    /// Corner detection noise (1 sigma per axis).
    pub pixel_sigma_px: f64,
    /// The drones' own position error (1 sigma per axis).
    pub drone_pos_sigma_m: f64,
    /// The drones' own attitude error (1 sigma per axis), peers' included (their PeerStatus
    /// attitude is up to 100 ms old).
    pub drone_att_sigma_rad: f64,
    /// Error of the cable model's acceleration, m/s^2/sqrt(Hz).
    pub cable_accel_m_s2_rt_hz: f64,
    /// Error of the cable model's angular acceleration, rad/s^2/sqrt(Hz).
    pub cable_ang_accel_rad_s2_rt_hz: f64,
}

impl Default for EstimatorTuning {
    fn default() -> Self {
        Self {
            publish_rate_hz: 10.0,
            gate_chi2: None,
            max_coast_s: None,
            // The thesis load (the formation's default mass): a solid 1.62 kg box of
            // 0.3 x 0.3 x 0.2 m with the marker on its top face.
            load_inertia_kg_m2: [0.017_55, 0.017_55, 0.0243],
            marker_height_m: 0.1,
            pixel_sigma_px: 1.0,
            drone_pos_sigma_m: 0.05,
            drone_att_sigma_rad: 0.03,
            cable_accel_m_s2_rt_hz: 1.0,
            cable_ang_accel_rad_s2_rt_hz: 3.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_design() {
        let c = CoreConfig::default();
        assert_eq!(c.validate(), Ok(()));
        assert!(c.offboard.setpoint_rate_hz >= 20.0);
        assert_eq!(c.mission.tension_rate_m_s, 0.05);
        assert_eq!(c.mission.takeoff_lowering_m, 0.3);
        assert_eq!(c.formation.radius_m, 1.25);
        assert_eq!(c.formation.cable_length_m, 2.2);
        assert_eq!(c.formation.attach_radius_m, 0.095);
    }

    #[test]
    fn validation_names_the_key() {
        let mut c = CoreConfig::default();
        c.offboard.setpoint_rate_hz = 5.0;
        assert_eq!(c.validate().map_err(|e| e.key), Err("offboard.setpoint_rate_hz"));
        let mut c = CoreConfig::default();
        c.offboard.source_component = 256;
        assert_eq!(c.validate().map_err(|e| e.key), Err("offboard.source_component"));
        let c = CoreConfig {
            drone_id: 4,
            ..CoreConfig::default()
        };
        assert_eq!(c.validate().map_err(|e| e.key), Err("drone_id"));
        let mut c = CoreConfig::default();
        c.formation.cable_length_m = 1.0;
        assert_eq!(c.validate().map_err(|e| e.key), Err("formation.cable_length_m"));
        let mut c = CoreConfig::default();
        c.trajectory.speed_m_s = f32::NAN;
        assert_eq!(c.validate().map_err(|e| e.key), Err("trajectory.speed_m_s"));
    }

    #[test]
    fn secs_to_us_rejects_negative_and_nan() {
        assert_eq!(secs_to_us(0.5), 500_000);
        assert_eq!(secs_to_us(-1.0), 0);
        assert_eq!(secs_to_us(f32::NAN), 0);
    }
}
