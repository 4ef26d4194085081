//! Emulated Pixhawk 6X autopilots running PX4, over MAVLink 2 (DESIGN.md §3 "Emulated Pixhawk").
//!
//! - [`commander`]: PX4's modes (user intention and failsafe fallbacks), arming and pre-arm checks,
//!   offboard signal and loss failsafe, stick input (MANUAL_CONTROL) and its loss, land detector and
//!   auto-disarm, flight termination, the RC mode switch.
//! - [`params`]: the modelled parameters (COM_OF_LOSS_T, COM_OBL_RC_ACT, MPC_*, ...).
//! - [`streams`]: Onboard-mode message rates, SET_MESSAGE_INTERVAL.
//! - [`frame`]: MAVLink 1/2 frame decoding and encoding with signing.
//! - [`server`]: one autopilot's MAVLink server (commands and acks, params, time sync, setpoints).
//! - [`links`]: pseudo-terminal, UDP and in-memory links.
//! - [`fleet`]: N autopilots flying one shared [`crate::world::World`], ticked in real time or lockstep.
//! - [`truth`]: the world's true state for harnesses that score a flight.
//! - [`camera_feed`]: each drone's marker observations as UDP datagrams to its daemon.
//!
//! The state kept is PX4's uORB messages (`slung_proto::msg`), and the MAVLink mapping is
//! `slung_proto::mavlink_map`; only messages without a proto counterpart (SYS_STATUS,
//! HIGHRES_IMU, SYSTEM_TIME, TIMESYNC, PARAM_*, SET_ATTITUDE_TARGET, COMMAND_INT) are built here.

pub mod camera_feed;
pub mod commander;
pub mod fleet;
pub mod frame;
pub mod links;
pub mod params;
pub mod server;
pub mod streams;
pub mod truth;

pub use camera_feed::CameraFeed;
pub use commander::{Commander, RcSwitch, VehicleState};
pub use fleet::{Fleet, FleetError, TICK_US};
pub use links::{Link, MemoryLink, MemoryPeer, PtyLink, UdpLink, memory_pair};
pub use server::{Snapshot, Vehicle};
pub use truth::{BodyTruth, DroneTruth, Truth};
