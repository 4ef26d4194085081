//! Load pose estimator (thesis Ch. 4, DESIGN.md Sec. 2 "Estimator").
//!
//! An error-state Kalman filter on the load's position, velocity, attitude (quaternion with a
//! 3-dof error) and angular velocity. Prediction comes from the load IMU when there is one,
//! else from the cable model (Eq. 4.23, 4.24). Each drone's marker observation goes through
//! IPPE-square and the prior-based choice (`crate::vision`) and updates the filter at its
//! capture time: late observations are applied in a short history and the steps after them
//! replayed. Updates are Mahalanobis-gated; without a valid estimate the output falls back to
//! the quasi-static formation centre. f64 throughout (see `crate::vision`).

pub mod cable;
pub mod filter;
pub mod history;
pub mod predict;
pub mod state;
pub mod update;

pub use cable::{CableDynamics, DroneMotion, GRAVITY_M_S2, LoadModel, MAX_DRONES, cable_dynamics};
pub use filter::{
    DEFAULT_HISTORY, DroneSetup, EstimateSource, Estimator, EstimatorConfig, EstimatorError, EstimatorStats,
    LoadPoseEstimate, MarkerObservation, UpdateOutcome,
};
pub use predict::{CableSample, ImuSample, PredictInput, ProcessNoise};
pub use state::LoadState;

#[cfg(test)]
mod scenario_tests;
#[cfg(test)]
mod testsim;
