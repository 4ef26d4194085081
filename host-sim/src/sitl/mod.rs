//! The world as PX4's simulator: real PX4 (SITL, or a Pixhawk in HITL) flies the world's drones
//! through PX4's MAVLink simulator interface, the one Gazebo Classic and jMAVSim use.
//!
//! - [`sensors`]: HIL_SENSOR (IMU, magnetometer, barometer), HIL_GPS and HIL_STATE_QUATERNION
//!   from each drone's true state, at PX4's rates and units.
//! - [`airframe`]: the PX4 parameters that make PX4's mixer drive the world's X500.
//! - [`transport`]: TCP (PX4 SITL connects to 4560 + instance) and serial (a Pixhawk's USB).
//! - [`fleet`]: the world and its autopilots, stepped in lockstep with PX4's clock or in real time;
//!   HIL_ACTUATOR_CONTROLS drive the motors ([`crate::world::World::set_actuators`]), so PX4's EKF2
//!   and controllers replace the world's built-in cascade, while cables, load, wind and every
//!   `[effects]` key act as they do for the emulator.
//! - [`runner`]: the fleet on a thread for harnesses (truth out, marker observations to daemons).

pub mod airframe;
pub mod fleet;
pub mod runner;
pub mod sensors;
pub mod transport;

pub use fleet::{Autopilot, Forward, SitlError, SitlFleet, SitlStats, Timing, accept_instances, listen_for_instances};
pub use runner::{RunStats, SitlSim};
pub use transport::Transport;
