//! hil: closes the loop between the firmware core, the emulated autopilots and logs.

pub mod demo;
pub mod diagnose;
pub mod logs;
pub mod replay;
