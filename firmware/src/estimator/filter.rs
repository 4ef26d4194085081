//! The estimator: an error-state Kalman filter on the load's pose, fed by the load IMU or the
//! cable model, updated by every drone's marker observations by their capture time.

use core::fmt;

use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3, Vector4};

use super::cable::{LoadModel, MAX_DRONES};
use super::history::{History, Snapshot, Step};
use super::predict::{CableJacobian, MAX_STEP_S, PredictInput, ProcessNoise, Steps, predict_cable, predict_imu};
use super::state::{ATT, Cov, LoadState, POS, RATE, VEL};
use super::update::{Gate, update_pose};
use crate::vision::{
    AmbiguityConfig, Camera, ChoiceBasis, DronePose, IppeError, LoadPoseMeasurement, MarkerMount, MeasurementNoise,
    choose_solution, expected_cam_from_marker, ippe_square, load_pose_from_marker,
};

/// History length by default: 48 steps cover 150 ms of measurement latency at 300 Hz.
pub const DEFAULT_HISTORY: usize = 48;

/// One drone's camera and its place in the formation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DroneSetup {
    pub camera: Camera,
    /// The drone's position in the load frame in formation (T_L^di of Eq. 4.7).
    pub formation_pos_load_frd_m: Vector3<f64>,
    /// Rotates the drone's FRD vectors into the load frame in formation (R_L^di).
    pub formation_load_from_drone: UnitQuaternion<f64>,
}

/// Everything the estimator needs to know up front.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorConfig {
    pub drones: [DroneSetup; MAX_DRONES],
    pub drone_count: usize,
    pub marker: MarkerMount,
    pub load: LoadModel,
    pub measurement: MeasurementNoise,
    pub process: ProcessNoise,
    pub ambiguity: AmbiguityConfig,
    /// Gate on the 6-dof squared Mahalanobis distance (22.46: chi-square 99.9 %).
    pub gate_chi2: f64,
    /// Without an accepted measurement for this long the estimate is invalid.
    pub max_coast_us: u64,
    /// This many rejections in a row mean the filter lost the load: re-initialize.
    pub max_rejections_in_row: u32,
    /// A camera's previous choice older than this no longer counts for temporal consistency.
    pub temporal_window_us: u64,
    /// Initial 1-sigma of velocity and angular velocity after initialization.
    pub init_vel_sigma_m_s: f64,
    pub init_rate_sigma_rad_s: f64,
    /// 1-sigma reported with the quasi-static fallback.
    pub quasi_static_pos_sigma_m: f64,
    pub quasi_static_att_sigma_rad: f64,
}

impl EstimatorConfig {
    /// A configuration for this rig and these noises, with the filter's default settings: a
    /// 99.9 % gate, 1 s of coasting, re-initialization after 30 rejections, a 0.5 s temporal
    /// window, and the initial and fallback uncertainties.
    pub fn new(
        drones: [DroneSetup; MAX_DRONES],
        drone_count: usize,
        marker: MarkerMount,
        load: LoadModel,
        measurement: MeasurementNoise,
        process: ProcessNoise,
    ) -> Self {
        Self {
            drones,
            drone_count,
            marker,
            load,
            measurement,
            process,
            ambiguity: AmbiguityConfig::default(),
            gate_chi2: 22.46,
            max_coast_us: 1_000_000,
            max_rejections_in_row: 30,
            temporal_window_us: 500_000,
            init_vel_sigma_m_s: 2.0,
            init_rate_sigma_rad_s: 1.0,
            quasi_static_pos_sigma_m: 0.3,
            quasi_static_att_sigma_rad: 0.2,
        }
    }
}

/// One camera's detection of the marker, with the drone's pose at capture time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerObservation {
    /// Capture time, not arrival time.
    pub timestamp_us: u64,
    pub drone: usize,
    /// Corner pixels in OpenCV's IPPE_SQUARE order.
    pub corners_px: [[f64; 2]; 4],
    pub drone_pose: DronePose,
}

/// What happened to one observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UpdateOutcome {
    /// The filter was (re)started from this observation, solution chosen by the formation prior.
    Initialized,
    Accepted {
        mahalanobis_sq: f64,
        basis: ChoiceBasis,
        /// Which IPPE solution was taken (0: lower reprojection error).
        solution: usize,
    },
    Gated {
        mahalanobis_sq: f64,
    },
    /// Captured before the oldest step in the history.
    TooLate,
}

/// Why an input was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimatorError {
    /// The observation names a drone the configuration does not have.
    UnknownDrone { drone: usize },
    /// The marker corners gave no pose.
    Ippe { drone: usize, error: IppeError },
    /// A prediction input does not advance time.
    NotAfter { timestamp_us: u64, now_us: u64 },
}

impl fmt::Display for EstimatorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnknownDrone { drone } => {
                write!(f, "marker observation from unknown drone {drone}")
            }
            Self::Ippe { drone, error } => write!(f, "drone {drone}: {error}"),
            Self::NotAfter { timestamp_us, now_us } => write!(
                f,
                "prediction input at {timestamp_us} us does not follow the filter time {now_us} us"
            ),
        }
    }
}

/// Where an estimate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimateSource {
    /// Nothing known yet.
    None,
    Filter,
    /// The formation centre, from the drones' poses.
    QuasiStatic,
}

/// The published estimate (maps to proto LoadPoseEstimate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadPoseEstimate {
    pub timestamp_us: u64,
    pub source: EstimateSource,
    pub pos_ned_m: Vector3<f64>,
    pub q_ned_frd: UnitQuaternion<f64>,
    pub vel_ned_m_s: Vector3<f64>,
    pub ang_vel_frd_rad_s: Vector3<f64>,
    /// Over (position NED, attitude error as a rotation vector in the load frame).
    pub pose_covariance: Matrix6<f64>,
    /// Over (velocity NED, angular velocity FRD).
    pub velocity_covariance: Matrix6<f64>,
}

impl LoadPoseEstimate {
    /// q as (w, x, y, z).
    pub fn q_wxyz(&self) -> [f64; 4] {
        let c: Vector4<f64> = self.q_ned_frd.into_inner().coords;
        [c.w, c.x, c.y, c.z]
    }

    /// Upper triangle, row-major, as the proto message carries it.
    pub fn upper_triangle(m: &Matrix6<f64>) -> [f32; 21] {
        let mut out = [0.0; 21];
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                out[k] = m[(i, j)] as f32;
                k += 1;
            }
        }
        out
    }
}

/// Counters for diagnosis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EstimatorStats {
    pub initialized: u32,
    pub accepted: u32,
    pub gated: u32,
    pub too_late: u32,
    /// Accepted with IPPE's second solution: the reprojection error alone would have flipped.
    pub second_solution: u32,
}

/// The load pose estimator. `H` is the history length (steps) for late measurements.
#[derive(Clone, Debug)]
pub struct Estimator<const H: usize = DEFAULT_HISTORY> {
    config: EstimatorConfig,
    x: LoadState,
    p: Cov,
    time_us: Option<u64>,
    initialized: bool,
    last_accepted_us: u64,
    rejections_in_row: u32,
    history: History<H>,
    cable_jacobian: CableJacobian,
    drone_poses: [Option<(u64, DronePose)>; MAX_DRONES],
    last_choice: [Option<(u64, Rotation3<f64>)>; MAX_DRONES],
    stats: EstimatorStats,
}

impl<const H: usize> Estimator<H> {
    pub fn new(config: EstimatorConfig) -> Self {
        Self {
            config,
            x: LoadState {
                pos_ned_m: Vector3::zeros(),
                vel_ned_m_s: Vector3::zeros(),
                q_ned_frd: UnitQuaternion::identity(),
                ang_vel_frd_rad_s: Vector3::zeros(),
            },
            p: Cov::identity(),
            time_us: None,
            initialized: false,
            last_accepted_us: 0,
            rejections_in_row: 0,
            history: History::default(),
            cable_jacobian: CableJacobian::default(),
            drone_poses: [None; MAX_DRONES],
            last_choice: [None; MAX_DRONES],
            stats: EstimatorStats::default(),
        }
    }

    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// The filter state and covariance (meaningful only while `is_valid`).
    pub fn state(&self) -> (&LoadState, &Cov) {
        (&self.x, &self.p)
    }

    /// Whether the filter has a current estimate.
    pub fn is_valid(&self) -> bool {
        match self.time_us {
            Some(now) if self.initialized => now.saturating_sub(self.last_accepted_us) <= self.config.max_coast_us,
            _ => false,
        }
    }

    /// Records a drone's pose, for the quasi-static fallback.
    pub fn observe_drone_pose(&mut self, drone: usize, timestamp_us: u64, pose: DronePose) {
        if let Some(slot) = self.drone_poses.get_mut(drone)
            && slot.is_none_or(|(t, _)| t <= timestamp_us)
        {
            *slot = Some((timestamp_us, pose));
        }
    }

    /// Advances the filter to the input's timestamp.
    pub fn predict(&mut self, input: &PredictInput) -> Result<(), EstimatorError> {
        let t = input.timestamp_us();
        if let PredictInput::Cable(sample) = input {
            for (i, d) in sample.drones.iter().take(sample.count).enumerate() {
                if let Some(Some((_, pose))) = self.drone_poses.get(i) {
                    let pose = DronePose {
                        pos_ned_m: d.pos_ned_m,
                        q_ned_frd: pose.q_ned_frd,
                    };
                    self.observe_drone_pose(i, t, pose);
                }
            }
        }
        let Some(now) = self.time_us else {
            self.time_us = Some(t);
            return Ok(());
        };
        if t <= now {
            return Err(EstimatorError::NotAfter {
                timestamp_us: t,
                now_us: now,
            });
        }
        if self.initialized {
            self.history.push(Step {
                before: Snapshot {
                    time_us: now,
                    x: self.x,
                    p: self.p,
                },
                input: *input,
            });
            propagate(
                &self.config,
                &mut self.x,
                &mut self.p,
                now,
                input,
                &mut self.cable_jacobian,
            );
        }
        self.time_us = Some(t);
        Ok(())
    }

    /// Fuses one marker observation at its capture time.
    pub fn update_marker(&mut self, obs: &MarkerObservation) -> Result<UpdateOutcome, EstimatorError> {
        let drone = obs.drone;
        if drone >= self.config.drone_count.min(MAX_DRONES) {
            return Err(EstimatorError::UnknownDrone { drone });
        }
        let setup = self.config.drones[drone];
        let solutions = ippe_square(&obs.corners_px, self.config.marker.side_m, &setup.camera.intrinsics)
            .map_err(|error| EstimatorError::Ippe { drone, error })?;
        self.observe_drone_pose(drone, obs.timestamp_us, obs.drone_pose);
        let now = *self.time_us.get_or_insert(obs.timestamp_us);

        if !self.is_valid() {
            // Eq. 4.7/4.8: the formation says where the load should be relative to this drone.
            let q_load = obs.drone_pose.q_ned_frd * setup.formation_load_from_drone.inverse();
            let expected = expected_cam_from_marker(&obs.drone_pose, &setup.camera, &self.config.marker, &q_load);
            let choice = choose_solution(&solutions, Some(&expected), None, &self.config.ambiguity);
            let meas = self.compose(&choice.pose, obs, &setup.camera);
            self.initialize(&meas, now, obs.timestamp_us);
            self.last_choice[drone] = Some((obs.timestamp_us, choice.pose.cam_from_marker));
            self.stats.initialized += 1;
            return Ok(UpdateOutcome::Initialized);
        }

        let boundary = if obs.timestamp_us >= now {
            self.history.len()
        } else {
            match self.history.nearest_boundary(obs.timestamp_us) {
                Some(i) => i,
                None => {
                    self.stats.too_late += 1;
                    return Ok(UpdateOutcome::TooLate);
                }
            }
        };
        let (mut x, mut p, boundary_us) = match self.history.get(boundary) {
            Some(step) => (step.before.x, step.before.p, step.before.time_us),
            None => (self.x, self.p, now),
        };

        let expected = expected_cam_from_marker(&obs.drone_pose, &setup.camera, &self.config.marker, &x.q_ned_frd);
        let previous = self.last_choice[drone]
            .filter(|(t, _)| obs.timestamp_us.abs_diff(*t) <= self.config.temporal_window_us)
            .map(|(_, r)| r);
        let choice = choose_solution(&solutions, Some(&expected), previous.as_ref(), &self.config.ambiguity);
        let mut meas = self.compose(&choice.pose, obs, &setup.camera);
        // Step boundaries are up to half a step from the capture time: carry the measurement
        // there with the estimated motion (the error left is second order in the offset).
        let offset_s = (boundary_us as f64 - obs.timestamp_us as f64) * 1e-6;
        meas.pos_ned_m += x.vel_ned_m_s * offset_s;
        meas.q_ned_frd *= UnitQuaternion::from_scaled_axis(x.ang_vel_frd_rad_s * offset_s);

        match update_pose(&mut x, &mut p, &meas, self.config.gate_chi2) {
            Gate::Rejected { mahalanobis_sq } => {
                self.stats.gated += 1;
                self.rejections_in_row += 1;
                if self.rejections_in_row >= self.config.max_rejections_in_row {
                    // Persistent disagreement: the filter, not the cameras, is wrong.
                    self.initialized = false;
                }
                Ok(UpdateOutcome::Gated { mahalanobis_sq })
            }
            Gate::Accepted { mahalanobis_sq } => {
                self.replay_from(boundary, x, p);
                self.rejections_in_row = 0;
                self.last_accepted_us = self.last_accepted_us.max(obs.timestamp_us);
                self.last_choice[drone] = Some((obs.timestamp_us, choice.pose.cam_from_marker));
                self.stats.accepted += 1;
                if choice.index == 1 {
                    self.stats.second_solution += 1;
                }
                Ok(UpdateOutcome::Accepted {
                    mahalanobis_sq,
                    basis: choice.basis,
                    solution: choice.index,
                })
            }
        }
    }

    /// The current estimate: the filter's while valid, else the formation centre.
    pub fn estimate(&self) -> LoadPoseEstimate {
        let timestamp_us = self.time_us.unwrap_or(0);
        if self.is_valid() {
            let mut pose_covariance = Matrix6::zeros();
            let mut velocity_covariance = Matrix6::zeros();
            for (a, ia) in [(0, POS), (3, ATT)] {
                for (b, ib) in [(0, POS), (3, ATT)] {
                    pose_covariance
                        .fixed_view_mut::<3, 3>(a, b)
                        .copy_from(&self.p.fixed_view::<3, 3>(ia, ib));
                }
            }
            for (a, ia) in [(0, VEL), (3, RATE)] {
                for (b, ib) in [(0, VEL), (3, RATE)] {
                    velocity_covariance
                        .fixed_view_mut::<3, 3>(a, b)
                        .copy_from(&self.p.fixed_view::<3, 3>(ia, ib));
                }
            }
            return LoadPoseEstimate {
                timestamp_us,
                source: EstimateSource::Filter,
                pos_ned_m: self.x.pos_ned_m,
                q_ned_frd: self.x.q_ned_frd,
                vel_ned_m_s: self.x.vel_ned_m_s,
                ang_vel_frd_rad_s: self.x.ang_vel_frd_rad_s,
                pose_covariance,
                velocity_covariance,
            };
        }
        self.quasi_static(timestamp_us)
    }

    /// The formation centre: each drone's pose composed with its formation offset, averaged.
    fn quasi_static(&self, timestamp_us: u64) -> LoadPoseEstimate {
        let mut pos_sum = Vector3::zeros();
        let mut q_sum = Vector4::zeros();
        let mut count = 0.0;
        let mut reference: Option<Vector4<f64>> = None;
        for (setup, pose) in self
            .config
            .drones
            .iter()
            .zip(&self.drone_poses)
            .take(self.config.drone_count)
        {
            let Some((_, pose)) = pose else { continue };
            let q_load = pose.q_ned_frd * setup.formation_load_from_drone.inverse();
            pos_sum += pose.pos_ned_m - q_load * setup.formation_pos_load_frd_m;
            let c = q_load.into_inner().coords;
            // q and -q are the same rotation: align signs before averaging.
            let r = *reference.get_or_insert(c);
            q_sum += if c.dot(&r) < 0.0 { -c } else { c };
            count += 1.0;
        }
        let pos_var = self.config.quasi_static_pos_sigma_m * self.config.quasi_static_pos_sigma_m;
        let att_var = self.config.quasi_static_att_sigma_rad * self.config.quasi_static_att_sigma_rad;
        let mut pose_covariance = Matrix6::zeros();
        pose_covariance
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * pos_var));
        pose_covariance
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * att_var));
        let (source, pos_ned_m, q_ned_frd) = if count > 0.0 && q_sum.norm() > 1e-9 {
            let q = nalgebra::Quaternion::from(q_sum / count);
            (
                EstimateSource::QuasiStatic,
                pos_sum / count,
                UnitQuaternion::from_quaternion(q),
            )
        } else {
            (EstimateSource::None, Vector3::zeros(), UnitQuaternion::identity())
        };
        LoadPoseEstimate {
            timestamp_us,
            source,
            pos_ned_m,
            q_ned_frd,
            vel_ned_m_s: Vector3::zeros(),
            ang_vel_frd_rad_s: Vector3::zeros(),
            pose_covariance,
            velocity_covariance: Matrix6::identity() * pos_var,
        }
    }

    fn compose(
        &self,
        pose: &crate::vision::MarkerPose,
        obs: &MarkerObservation,
        camera: &Camera,
    ) -> LoadPoseMeasurement {
        load_pose_from_marker(
            pose,
            &obs.drone_pose,
            camera,
            &self.config.marker,
            &self.config.measurement,
        )
    }

    fn initialize(&mut self, meas: &LoadPoseMeasurement, now_us: u64, capture_us: u64) {
        self.x = LoadState {
            pos_ned_m: meas.pos_ned_m,
            vel_ned_m_s: Vector3::zeros(),
            q_ned_frd: meas.q_ned_frd,
            ang_vel_frd_rad_s: Vector3::zeros(),
        };
        let mut p = Cov::zeros();
        p.fixed_view_mut::<3, 3>(POS, POS)
            .copy_from(&meas.covariance.fixed_view::<3, 3>(0, 0));
        p.fixed_view_mut::<3, 3>(POS, ATT)
            .copy_from(&meas.covariance.fixed_view::<3, 3>(0, 3));
        p.fixed_view_mut::<3, 3>(ATT, POS)
            .copy_from(&meas.covariance.fixed_view::<3, 3>(3, 0));
        p.fixed_view_mut::<3, 3>(ATT, ATT)
            .copy_from(&meas.covariance.fixed_view::<3, 3>(3, 3));
        let v = self.config.init_vel_sigma_m_s * self.config.init_vel_sigma_m_s;
        let w = self.config.init_rate_sigma_rad_s * self.config.init_rate_sigma_rad_s;
        for k in 0..3 {
            p[(VEL + k, VEL + k)] = v;
            p[(RATE + k, RATE + k)] = w;
        }
        self.p = p;
        self.history.clear();
        self.cable_jacobian.clear();
        self.initialized = true;
        self.rejections_in_row = 0;
        self.last_accepted_us = capture_us.max(now_us.saturating_sub(self.config.max_coast_us / 2));
    }

    /// Puts the corrected state at step `first` (or the present) and replays the steps after it.
    fn replay_from(&mut self, first: usize, mut x: LoadState, mut p: Cov) {
        for i in first..self.history.len() {
            let Some(step) = self.history.get_mut(i) else {
                break;
            };
            step.before.x = x;
            step.before.p = p;
            let (from, input) = (step.before.time_us, step.input);
            propagate(&self.config, &mut x, &mut p, from, &input, &mut self.cable_jacobian);
        }
        self.x = x;
        self.p = p;
    }
}

/// Integrates one input from `from_us` to its timestamp in steps of at most `MAX_STEP_S`.
fn propagate(
    config: &EstimatorConfig,
    x: &mut LoadState,
    p: &mut Cov,
    from_us: u64,
    input: &PredictInput,
    jacobian: &mut CableJacobian,
) {
    let total_s = input.timestamp_us().saturating_sub(from_us) as f64 * 1e-6;
    let steps = libm::ceil(total_s / MAX_STEP_S).max(1.0);
    let dt_s = total_s / steps;
    let steps = steps as u32;
    match input {
        PredictInput::Imu(imu) => {
            for _ in 0..steps {
                predict_imu(x, p, imu, dt_s, &config.process);
            }
        }
        PredictInput::Cable(sample) => {
            let steps = Steps {
                from_us,
                dt_s,
                count: steps,
            };
            predict_cable(x, p, sample, steps, &config.load, &config.process, jacobian);
        }
    }
}
