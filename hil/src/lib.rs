//! hil: closes the loop between the firmware core, the emulated autopilots and logs.

pub mod bridge;
pub mod demo;
pub mod diagnose;
pub mod fly;
pub mod plot;
pub mod process;
/// The field-log readers (their own crate, for the fuzz targets).
pub use slung_logs as logs;
pub mod replay;
pub mod sitl;
