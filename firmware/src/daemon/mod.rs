//! slungd: the Linux daemon shell around the portable core (std only).
//!
//! The shell only moves bytes and time: MAVLink to and from the autopilot, Zenoh to and from the
//! peers and the ground station, marker observations from the camera process, a ULog of every
//! topic. Every decision is the core's ([`crate::Core::step`]).
//!
//! Camera socket format: see [`camera`].

pub mod autopilot;
pub mod bus;
pub mod camera;
pub mod config;
pub mod gcs;
pub mod link;
pub mod run;
pub mod stats;
pub mod ulog_sink;

pub use bus::{Bus, Received};
pub use config::{BusConfig, ConfigFileError, DaemonConfig};
pub use run::{run, run_file};
