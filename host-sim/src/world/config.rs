//! Scenario files (TOML, DESIGN.md §6) and the world configuration built from them.
//!
//! The scenario schema is a contract shared with `slung-hil`: keys are only ever added, never renamed.
//! Every table rejects unknown keys so a typo is an error that names the key and the file, not a
//! silently ignored setting. [`WorldConfig`] holds everything the world needs, including parameters the
//! schema does not expose (drone, controller, load geometry); tests and tools set those in code.

use std::path::Path;

use serde::Deserialize;

use super::body::V3;
use super::cable::Cables;
use super::controller::ControllerParams;
use super::drone::DroneParams;
use super::ground::Contact;
use super::load::LoadParams;

/// Why a scenario or world file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read { file: String, source: std::io::Error },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        file: String,
        key: &'static str,
        message: String,
    },
}

/// A whole scenario file: `[mission]`, `[world]`, `[effects]`, `[sensors]` and the optional `[sim]`.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub mission: MissionSection,
    pub world: WorldSection,
    pub effects: Effects,
    pub sensors: SensorsSection,
    pub sim: SimSection,
}

/// The trajectories a mission may fly (the world itself does not fly them; `slung-hil` does).
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Trajectory {
    #[default]
    Hover,
    Circle,
    Figure8,
    Line,
    Steps,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    pub drones: u8,
    pub trajectory: Trajectory,
    pub radius_m: f64,
    pub speed_m_s: f64,
    pub duration_s: f64,
}

impl Default for MissionSection {
    fn default() -> Self {
        // The thesis estimator test: circle of 2 m radius at 1.5 m/s.
        Self {
            drones: 3,
            trajectory: Trajectory::Hover,
            radius_m: 2.0,
            speed_m_s: 1.5,
            duration_s: 30.0,
        }
    }
}

/// Cable model selection (DESIGN.md §3).
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum CableModel {
    /// Massless, inextensible, slack-capable: tensions from the constraint (Eq. 3.1-3.4).
    #[default]
    Taut,
    /// Massless unilateral spring-damper.
    Elastic,
    /// Lumped masses joined by elastic, damped, slack-capable segments.
    Chain,
}

impl CableModel {
    pub fn name(self) -> &'static str {
        match self {
            CableModel::Taut => "taut",
            CableModel::Elastic => "elastic",
            CableModel::Chain => "chain",
        }
    }
}

/// Where the world starts.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// Load resting on the ground at the origin, drones landed around it, cables slack, disarmed.
    #[default]
    Ground,
    /// Drones armed and hovering in formation with the load hanging in equilibrium.
    Hover,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct WorldSection {
    pub cable: CableModel,
    pub cable_length_m: f64,
    /// Segments per cable for the `chain` model.
    pub cable_links: u32,
    pub load_mass_kg: f64,
    pub formation_radius_m: f64,
    /// Extension: where the world starts.
    pub start: Start,
    /// Extension: load centre height above ground for `start = "hover"`.
    pub hover_height_m: f64,
    /// Extension: damping ratio of each elastic cable segment.
    pub cable_damping_ratio: f64,
}

impl Default for WorldSection {
    fn default() -> Self {
        Self {
            cable: CableModel::Taut,
            cable_length_m: 1.0,
            cable_links: 15,
            load_mass_kg: 1.62,
            formation_radius_m: 0.6,
            start: Start::Ground,
            hover_height_m: 1.5,
            cable_damping_ratio: 0.05,
        }
    }
}

/// What the world adds beyond the nominal model (DESIGN.md §5, §6). Every effect is off by default.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Effects {
    /// Cable mass per metre; `chain` spreads it over its nodes, `taut`/`elastic` lump half on each end.
    pub cable_linear_density_kg_m: f64,
    /// Axial stiffness EA in newtons. Unset: inextensible for `taut`, Kevlar (1e5 N) for the others.
    pub cable_stiffness_n: Option<f64>,
    /// Drone attachment point below the drone's centre of mass (body +z, FRD), metres.
    pub attachment_offset_m: f64,
    /// Load drag coefficient times reference area, m^2.
    pub load_drag_cd_area_m2: f64,
    /// Rotor drag coefficient per rotor, N per (rad/s * m/s) (PX4's x500 model: 8.06e-5).
    pub drone_drag_coeff: f64,
    /// Mean wind, NED, m/s.
    pub wind_ned_m_s: [f64; 3],
    /// Gust (turbulence) standard deviation per axis, m/s.
    pub gust_std_m_s: f64,
    /// Odometry lags the truth by this much, stamped as if current.
    pub sensor_latency_s: f64,
    /// Real thrust over modelled thrust; 0 means unset (1).
    pub thrust_scale: f64,
    /// Real load mass minus nominal.
    pub load_mass_error_kg: f64,
    /// Real cable length minus nominal.
    pub cable_length_error_m: f64,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraBlackout {
    /// Drone id, 1-based like the vehicle / system id.
    pub drone: u8,
    pub start_s: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsSection {
    /// Odometry position noise (1 sigma), m.
    pub position_noise_m: f64,
    /// Camera corner noise (1 sigma), px.
    pub pixel_noise_px: f64,
    /// Camera observations arrive this late, stamped with their capture time.
    pub measurement_latency_s: f64,
    pub camera: bool,
    pub load_imu: bool,
    pub camera_blackout: Vec<CameraBlackout>,
    /// Extension: load ground-truth (mocap / RTK) position noise, m.
    pub mocap_noise_m: f64,
    /// Extension: probability that a camera frame is lost.
    pub camera_dropout_prob: f64,
}

impl Default for SensorsSection {
    fn default() -> Self {
        Self {
            position_noise_m: 0.0,
            pixel_noise_px: 0.0,
            measurement_latency_s: 0.0,
            camera: true,
            load_imu: false,
            camera_blackout: Vec::new(),
            mocap_noise_m: 0.0,
            camera_dropout_prob: 0.0,
        }
    }
}

/// Extension: integration settings.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    pub dt_s: f64,
    pub seed: u64,
}

impl Default for SimSection {
    fn default() -> Self {
        Self { dt_s: 0.001, seed: 1 }
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        scenario.validate(file)?;
        Ok(scenario)
    }

    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |key: &'static str, message: &str| {
            Err(ConfigError::Invalid {
                file: file.to_string(),
                key,
                message: message.to_string(),
            })
        };
        let w = &self.world;
        let e = &self.effects;
        let s = &self.sensors;
        if self.mission.drones == 0 || usize::from(self.mission.drones) > super::MAX_DRONES {
            return bad("mission.drones", "must be 1 to 16");
        }
        if !(w.cable_length_m.is_finite() && w.cable_length_m > 0.05) {
            return bad("world.cable_length_m", "must be a length above 0.05 m");
        }
        if w.cable_links == 0 || w.cable_links as usize > super::MAX_LINKS {
            return bad("world.cable_links", "must be 1 to 64");
        }
        if !(w.load_mass_kg.is_finite() && w.load_mass_kg > 0.0) {
            return bad("world.load_mass_kg", "must be positive");
        }
        if !(w.formation_radius_m.is_finite() && w.formation_radius_m >= 0.0) {
            return bad("world.formation_radius_m", "must be non-negative");
        }
        if !(w.cable_damping_ratio.is_finite() && w.cable_damping_ratio >= 0.0) {
            return bad("world.cable_damping_ratio", "must be non-negative");
        }
        if !(w.hover_height_m.is_finite() && w.hover_height_m > 0.0) {
            return bad("world.hover_height_m", "must be positive");
        }
        if !(e.cable_linear_density_kg_m.is_finite() && e.cable_linear_density_kg_m >= 0.0) {
            return bad("effects.cable_linear_density_kg_m", "must be non-negative");
        }
        if let Some(k) = e.cable_stiffness_n
            && !(k.is_finite() && k > 0.0)
        {
            return bad("effects.cable_stiffness_n", "must be positive");
        }
        for (key, v) in [
            ("effects.attachment_offset_m", e.attachment_offset_m),
            ("effects.load_mass_error_kg", e.load_mass_error_kg),
            ("effects.cable_length_error_m", e.cable_length_error_m),
        ] {
            if !v.is_finite() {
                return bad(key, "must be finite");
            }
        }
        for (key, v) in [
            ("effects.load_drag_cd_area_m2", e.load_drag_cd_area_m2),
            ("effects.drone_drag_coeff", e.drone_drag_coeff),
            ("effects.gust_std_m_s", e.gust_std_m_s),
            ("effects.sensor_latency_s", e.sensor_latency_s),
            ("effects.thrust_scale", e.thrust_scale),
            ("sensors.position_noise_m", s.position_noise_m),
            ("sensors.pixel_noise_px", s.pixel_noise_px),
            ("sensors.measurement_latency_s", s.measurement_latency_s),
            ("sensors.mocap_noise_m", s.mocap_noise_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, "must be finite and non-negative");
            }
        }
        if e.sensor_latency_s > 1.0 || s.measurement_latency_s > 1.0 {
            return bad("sensors.measurement_latency_s", "latencies above 1 s are not supported");
        }
        if !e.wind_ned_m_s.iter().all(|v| v.is_finite()) {
            return bad("effects.wind_ned_m_s", "must be finite");
        }
        if w.load_mass_kg + e.load_mass_error_kg <= 0.0 {
            return bad("effects.load_mass_error_kg", "makes the load mass non-positive");
        }
        if w.cable_length_m + e.cable_length_error_m <= 0.05 {
            return bad("effects.cable_length_error_m", "makes the cable shorter than 0.05 m");
        }
        if !(0.0..=1.0).contains(&s.camera_dropout_prob) {
            return bad("sensors.camera_dropout_prob", "must be within 0 and 1");
        }
        for b in &s.camera_blackout {
            if b.drone == 0 || b.drone > self.mission.drones {
                return bad("sensors.camera_blackout.drone", "must name a drone 1..=mission.drones");
            }
            if !(b.start_s.is_finite() && b.duration_s.is_finite() && b.duration_s >= 0.0) {
                return bad(
                    "sensors.camera_blackout.start_s",
                    "times must be finite, duration non-negative",
                );
            }
        }
        if !(self.sim.dt_s.is_finite() && self.sim.dt_s >= 1e-5 && self.sim.dt_s <= 0.01) {
            return bad("sim.dt_s", "must be within 1e-5 and 0.01 s");
        }
        if (self.sim.dt_s * 1e6 - (self.sim.dt_s * 1e6).round()).abs() > 1e-6 {
            return bad("sim.dt_s", "must be a whole number of microseconds");
        }
        let limit = WorldConfig::from_scenario(self).step_limit_s();
        if !within_step_limit(self.sim.dt_s, limit) {
            return bad("sim.dt_s", &step_limit_message(limit));
        }
        Ok(())
    }
}

/// Whether a step fits the world's [`WorldConfig::step_limit_s`] (a step of exactly the rate loop's
/// period, as parsed from a file, counts).
fn within_step_limit(dt_s: f64, limit_s: f64) -> bool {
    dt_s <= limit_s * (1.0 + 1e-9)
}

fn step_limit_message(limit_s: f64) -> String {
    format!(
        "must be at most {:.6} s: the rate loop runs once a step at most, and ground contact is \
         stable only below that",
        limit_s
    )
}

/// Cable parameters as the world uses them (effects already applied).
#[derive(Debug, Clone, PartialEq)]
pub struct CableConfig {
    pub model: CableModel,
    pub length_m: f64,
    /// Segments per cable (`chain` only; the others have one).
    pub links: usize,
    pub linear_density_kg_m: f64,
    /// EA in newtons; `None` is inextensible.
    pub stiffness_n: Option<f64>,
    pub damping_ratio: f64,
    /// Diameter and drag coefficient for the per-node drag of a chain.
    pub diameter_m: f64,
    pub drag_cd: f64,
}

/// Air: density, drag and wind.
#[derive(Debug, Clone, PartialEq)]
pub struct AirConfig {
    pub density_kg_m3: f64,
    pub wind_ned_m_s: [f64; 3],
    pub gust_std_m_s: f64,
    /// Turbulence length scale (Dryden, low altitude), m.
    pub gust_length_m: f64,
    pub load_drag_cd_area_m2: f64,
    pub rotor_drag_coeff: f64,
}

/// Ground contact (penalty springs at contact points, regularised Coulomb friction).
#[derive(Debug, Clone, PartialEq)]
pub struct GroundConfig {
    pub enabled: bool,
    /// Static compression under the body's own weight, m; sets the contact stiffness.
    pub compression_m: f64,
    pub damping_ratio: f64,
    pub friction: f64,
}

/// Camera intrinsics and mounting.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    pub enabled: bool,
    pub rate_hz: f64,
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    /// Tilt of the optical axis from straight down towards the drone's front.
    pub tilt_deg: f64,
    /// Camera position in the drone body frame (FRD), m.
    pub position_frd_m: [f64; 3],
    pub pixel_noise_px: f64,
    pub latency_s: f64,
    pub dropout_prob: f64,
    /// A cable closer than this to a line of sight hides the corner.
    pub occlusion_radius_m: f64,
    /// (drone index 0-based, start, end) in seconds.
    pub blackouts: Vec<(usize, f64, f64)>,
}

/// Sensor rates and noise.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    pub odometry_rate_hz: f64,
    pub position_noise_m: f64,
    pub velocity_noise_m_s: f64,
    pub attitude_noise_rad: f64,
    pub odometry_latency_s: f64,
    pub load_imu: bool,
    pub imu_rate_hz: f64,
    pub accel_noise_m_s2: f64,
    pub gyro_noise_rad_s: f64,
    pub load_truth_rate_hz: f64,
    pub mocap_noise_m: f64,
    pub camera: CameraConfig,
}

/// Everything the world needs. Build it from a [`Scenario`] or in code.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    pub dt_s: f64,
    pub seed: u64,
    pub drones: usize,
    pub start: Start,
    pub hover_height_m: f64,
    pub formation_radius_m: f64,
    pub cable: CableConfig,
    pub drone: DroneParams,
    pub controller: ControllerParams,
    pub load: LoadParams,
    /// Drone cable attachment in the drone body frame (FRD), m.
    pub drone_attach_frd_m: [f64; 3],
    pub air: AirConfig,
    pub ground: GroundConfig,
    pub sensors: SensorConfig,
    pub thrust_scale: f64,
    /// Gauss-Newton iterations of the cable constraint solve per step.
    pub solver_iterations: usize,
    /// Gravity, m/s^2 (NED +z).
    pub gravity_m_s2: f64,
}

/// Kevlar cable axial stiffness used when elasticity is asked for but not given (DESIGN.md §3).
pub const KEVLAR_EA_N: f64 = 1e5;

/// Lightest chain node the solver converges for (with a load of about a kilogram and more).
pub const MIN_CHAIN_NODE_KG: f64 = 1e-4;

/// Linear density of a `chain` cable when `cable_linear_density_kg_m` is not set (a 3 mm rope).
pub const DEFAULT_CHAIN_DENSITY_KG_M: f64 = 0.01;

impl Default for WorldConfig {
    fn default() -> Self {
        Self::from_scenario(&Scenario::default())
    }
}

impl WorldConfig {
    /// The world a scenario describes (it has been validated by [`Scenario::from_toml_str`]).
    pub fn from_scenario(s: &Scenario) -> Self {
        let w = &s.world;
        let e = &s.effects;
        let sen = &s.sensors;
        let stiffness_n = match w.cable {
            CableModel::Taut => None,
            _ => Some(e.cable_stiffness_n.unwrap_or(KEVLAR_EA_N)),
        };
        let links = match w.cable {
            CableModel::Chain => w.cable_links.max(1) as usize,
            _ => 1,
        };
        let mut load = LoadParams::thesis();
        load.set_mass(w.load_mass_kg + e.load_mass_error_kg);
        load.drag_cd_area_m2 = e.load_drag_cd_area_m2;
        let blackouts = sen
            .camera_blackout
            .iter()
            .map(|b| (usize::from(b.drone) - 1, b.start_s, b.start_s + b.duration_s))
            .collect();
        Self {
            dt_s: s.sim.dt_s,
            seed: s.sim.seed,
            drones: usize::from(s.mission.drones),
            start: w.start,
            hover_height_m: w.hover_height_m,
            formation_radius_m: w.formation_radius_m,
            cable: CableConfig {
                model: w.cable,
                length_m: w.cable_length_m + e.cable_length_error_m,
                links,
                // A chain needs mass at its nodes; without the effect it gets a light rope's.
                linear_density_kg_m: if w.cable == CableModel::Chain && e.cable_linear_density_kg_m == 0.0 {
                    DEFAULT_CHAIN_DENSITY_KG_M
                } else {
                    e.cable_linear_density_kg_m
                },
                stiffness_n,
                damping_ratio: w.cable_damping_ratio,
                diameter_m: 0.002,
                drag_cd: 1.2,
            },
            drone: DroneParams::x500(),
            controller: ControllerParams::px4_default(),
            load,
            drone_attach_frd_m: [0.0, 0.0, e.attachment_offset_m],
            air: AirConfig {
                density_kg_m3: 1.225,
                wind_ned_m_s: e.wind_ned_m_s,
                gust_std_m_s: e.gust_std_m_s,
                gust_length_m: 15.0,
                load_drag_cd_area_m2: e.load_drag_cd_area_m2,
                rotor_drag_coeff: e.drone_drag_coeff,
            },
            ground: GroundConfig {
                enabled: true,
                compression_m: 0.002,
                damping_ratio: 0.7,
                friction: 0.6,
            },
            sensors: SensorConfig {
                odometry_rate_hz: 100.0,
                position_noise_m: sen.position_noise_m,
                velocity_noise_m_s: sen.position_noise_m,
                attitude_noise_rad: 0.0,
                odometry_latency_s: e.sensor_latency_s,
                load_imu: sen.load_imu,
                imu_rate_hz: 250.0,
                accel_noise_m_s2: 0.0,
                gyro_noise_rad_s: 0.0,
                load_truth_rate_hz: 100.0,
                mocap_noise_m: sen.mocap_noise_m,
                camera: CameraConfig {
                    enabled: sen.camera,
                    rate_hz: 30.0,
                    width_px: 640,
                    height_px: 480,
                    fx_px: 500.0,
                    fy_px: 500.0,
                    cx_px: 320.0,
                    cy_px: 240.0,
                    tilt_deg: 30.0,
                    position_frd_m: [0.1, 0.0, 0.05],
                    pixel_noise_px: sen.pixel_noise_px,
                    latency_s: sen.measurement_latency_s,
                    dropout_prob: sen.camera_dropout_prob,
                    occlusion_radius_m: 0.004,
                    blackouts,
                },
            },
            thrust_scale: if e.thrust_scale > 0.0 { e.thrust_scale } else { 1.0 },
            // One segment per cable: the first solve is exact but for second-order terms, which the
            // next step absorbs. Chains need a few to settle which segments are slack.
            solver_iterations: if w.cable == CableModel::Chain { 2 } else { 1 },
            gravity_m_s2: 9.81,
        }
    }

    /// The longest step the world takes faithfully: no longer than the period of its fastest loop
    /// (the rate loop runs at most once a step, so a longer one would slow it) and within the
    /// stability limit of its stiffest explicit part, ground contact (see
    /// [`super::ground::Contact::step_limit_s`]). The cables need no limit: their constraints and
    /// elasticity are solved implicitly, and chain nodes' drag is semi-implicit.
    pub fn step_limit_s(&self) -> f64 {
        let mut limit = 1.0 / self.controller.rate_loop_hz;
        if self.ground.enabled {
            let feet = self.drone.feet_frd_m.map(V3::from);
            let drone = self
                .drone_contact()
                .step_limit_s(&V3::from(self.drone.inertia_kg_m2), &feet);
            let load = self
                .load_contact()
                .step_limit_s(&V3::from(self.load.inertia_kg_m2), &self.load.corners_frd());
            limit = limit.min(drone).min(load);
        }
        limit
    }

    /// A drone's mass as the world moves it: the airframe and its cable's lumped end.
    pub fn drone_body_mass_kg(&self) -> f64 {
        self.drone.mass_kg + Cables::end_mass_kg(&self.cable)
    }

    /// The load's mass as the world moves it: the load and every cable's lumped end.
    pub fn load_body_mass_kg(&self) -> f64 {
        self.load.mass_kg + self.drones as f64 * Cables::end_mass_kg(&self.cable)
    }

    /// Ground contact of a drone on its four feet.
    pub(crate) fn drone_contact(&self) -> Contact {
        let feet = self.drone.feet_frd_m.map(V3::from);
        Contact::new(&self.ground, self.drone_body_mass_kg(), feet.len(), self.gravity_m_s2).reaching(&feet)
    }

    /// Ground contact of the load on the four corners of its bottom face.
    pub(crate) fn load_contact(&self) -> Contact {
        let corners = self.load.corners_frd();
        Contact::new(
            &self.ground,
            self.load_body_mass_kg(),
            corners.len() / 2,
            self.gravity_m_s2,
        )
        .reaching(&corners)
    }

    /// Checks values that code (not a file) may have set badly.
    pub fn check(&self) -> Result<(), ConfigError> {
        let bad = |key: &'static str, message: &str| {
            Err(ConfigError::Invalid {
                file: "<WorldConfig>".to_string(),
                key,
                message: message.to_string(),
            })
        };
        if self.drones == 0 || self.drones > super::MAX_DRONES {
            return bad("drones", "must be 1 to 16");
        }
        if self.cable.links == 0 || self.cable.links > super::MAX_LINKS {
            return bad("cable.links", "must be 1 to 64");
        }
        if !(self.dt_s > 0.0 && self.dt_s <= 0.01) {
            return bad("dt_s", "must be within 0 and 0.01 s");
        }
        let limit = self.step_limit_s();
        if !within_step_limit(self.dt_s, limit) {
            return bad("dt_s", &step_limit_message(limit));
        }
        if self.cable.length_m.is_nan() || self.cable.length_m <= 0.05 {
            return bad("cable.length_m", "must be above 0.05 m");
        }
        if self.cable.model != CableModel::Chain && self.cable.links != 1 {
            return bad("cable.links", "only the chain model has more than one segment");
        }
        if self.cable.model == CableModel::Chain {
            let node_kg = self.cable.linear_density_kg_m * self.cable.length_m / self.cable.links as f64;
            if node_kg < MIN_CHAIN_NODE_KG {
                return bad(
                    "cable.linear_density_kg_m",
                    "chain nodes lighter than 0.1 g (density x length / links) do not converge",
                );
            }
        }
        if self.solver_iterations == 0 {
            return bad("solver_iterations", "must be at least 1");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_scenario_parses_with_every_documented_key() {
        let text = r#"
[mission]
drones = 3
trajectory = "circle"
radius_m = 2.0
speed_m_s = 1.5
duration_s = 20.0
[world]
cable = "chain"
cable_length_m = 1.0
cable_links = 15
load_mass_kg = 1.62
formation_radius_m = 0.6
[effects]
cable_linear_density_kg_m = 0.01
cable_stiffness_n = 1e5
attachment_offset_m = 0.05
load_drag_cd_area_m2 = 0.09
drone_drag_coeff = 8.06e-5
wind_ned_m_s = [1.0, 0.0, 0.0]
gust_std_m_s = 0.5
sensor_latency_s = 0.02
thrust_scale = 0.95
load_mass_error_kg = 0.1
cable_length_error_m = 0.02
[sensors]
position_noise_m = 0.01
pixel_noise_px = 0.5
measurement_latency_s = 0.05
camera = true
load_imu = true
camera_blackout = [{ drone = 2, start_s = 5.0, duration_s = 1.0 }]
"#;
        let s = Scenario::from_toml_str(text, "full.toml").unwrap();
        assert_eq!(s.world.cable, CableModel::Chain);
        assert_eq!(s.sensors.camera_blackout.len(), 1);
        let cfg = WorldConfig::from_scenario(&s);
        assert_eq!(cfg.cable.links, 15);
        assert!((cfg.cable.length_m - 1.02).abs() < 1e-12);
        assert!((cfg.load.mass_kg - 1.72).abs() < 1e-12);
        assert_eq!(cfg.sensors.camera.blackouts, vec![(1, 5.0, 6.0)]);
        cfg.check().unwrap();
    }

    #[test]
    fn unknown_key_is_an_error_naming_key_and_file() {
        let err = Scenario::from_toml_str("[effects]\nwind_speed = 3.0\n", "bad.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("bad.toml"), "{msg}");
        assert!(msg.contains("wind_speed"), "{msg}");
    }

    #[test]
    fn out_of_range_value_names_its_key() {
        let err = Scenario::from_toml_str("[world]\ncable_length_m = -1.0\n", "neg.toml").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("neg.toml") && msg.contains("world.cable_length_m"),
            "{msg}"
        );
    }

    #[test]
    fn wrong_type_names_its_key() {
        let err = Scenario::from_toml_str("[sensors]\ncamera = 3\n", "type.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("type.toml") && msg.contains("camera"), "{msg}");
    }

    #[test]
    fn every_effect_is_off_by_default() {
        let e = Effects::default();
        assert_eq!(e.cable_linear_density_kg_m, 0.0);
        assert_eq!(e.cable_stiffness_n, None);
        assert_eq!(e.attachment_offset_m, 0.0);
        assert_eq!(e.load_drag_cd_area_m2, 0.0);
        assert_eq!(e.drone_drag_coeff, 0.0);
        assert_eq!(e.wind_ned_m_s, [0.0; 3]);
        assert_eq!(e.gust_std_m_s, 0.0);
        assert_eq!(e.sensor_latency_s, 0.0);
        assert_eq!(WorldConfig::default().thrust_scale, 1.0);
        assert_eq!(e.load_mass_error_kg, 0.0);
        assert_eq!(e.cable_length_error_m, 0.0);
    }

    #[test]
    fn chain_too_light_to_converge_is_rejected() {
        let mut cfg =
            WorldConfig::from_scenario(&Scenario::from_toml_str("[world]\ncable = \"chain\"\n", "c.toml").unwrap());
        cfg.check().unwrap();
        cfg.cable.linear_density_kg_m = 1e-4;
        let msg = cfg.check().unwrap_err().to_string();
        assert!(msg.contains("cable.linear_density_kg_m"), "{msg}");
    }

    #[test]
    fn blackout_for_missing_drone_is_rejected() {
        let text = "[sensors]\ncamera_blackout = [{ drone = 9, start_s = 1.0, duration_s = 1.0 }]\n";
        let msg = Scenario::from_toml_str(text, "b.toml").unwrap_err().to_string();
        assert!(msg.contains("camera_blackout"), "{msg}");
    }

    #[test]
    fn a_step_beyond_the_step_limit_is_rejected_naming_sim_dt_s() {
        // The rate loop's period (500 Hz) is the limit; ground contact allows 5 ms.
        assert_eq!(WorldConfig::default().step_limit_s(), 0.002);
        Scenario::from_toml_str("[sim]\ndt_s = 0.002\n", "ok.toml").unwrap();
        let msg = Scenario::from_toml_str("[sim]\ndt_s = 0.0025\n", "long.toml")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("long.toml") && msg.contains("sim.dt_s") && msg.contains("0.002"),
            "{msg}"
        );
        // A slower rate loop moves the limit to ground contact's, which code can also overstep.
        let mut cfg = WorldConfig::default();
        cfg.controller.rate_loop_hz = 100.0;
        let contact = cfg.step_limit_s();
        assert!(contact > 0.004 && contact < 0.006, "{contact}");
        cfg.dt_s = 0.008;
        let msg = cfg.check().unwrap_err().to_string();
        assert!(msg.contains("dt_s"), "{msg}");
    }
}
