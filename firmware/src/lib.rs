//! slung's portable flight core.
//!
//! Sans-I/O: the core takes inputs and the time, and returns outputs. It is
//! `no_std` and heap-free so the same code runs in the `slungd` daemon, on a
//! microcontroller, in lockstep simulation and in log replay.
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

pub use slung_proto as proto;
pub mod cadence;
pub mod config;
pub mod coordination;
pub mod core;
#[cfg(feature = "std")]
pub mod daemon;
pub mod estimation;
pub mod estimator;
pub mod formation;
pub mod log;
pub mod offboard;
pub mod phase;
pub mod safety;
pub mod trajectory;
pub mod vision;

pub use crate::config::CoreConfig;
pub use crate::core::{Core, GroundCommand, Inputs, Outputs};
pub use crate::phase::Phase;
