//! slung's messages and their encodings.
//!
//! Every message is defined once, in PX4's `.msg` syntax under `proto/msg/`; `build.rs` generates
//! the Rust types from those files. PX4's topics carry the field lists of px4_msgs v1.15.4.
//! Encodings:
//! - XCDR1 little-endian as PX4's uXRCE-DDS bridge serializes it ([`wire::Message::encode_cdr`]);
//! - ULog format definitions and data records ([`wire::Message::ULOG_FIELDS`], [`ulog`]);
//! - MAVLink common counterparts, both ways ([`mavlink_map`]);
//! - the uXRCE-DDS serial framing, as a streaming codec ([`xrce_serial`]).
#![no_std]
#![forbid(unsafe_code)]

#[cfg(any(feature = "std", test))]
extern crate std;

pub mod flight_log;
pub mod mavlink_map;
mod odometry;
pub mod wire;
pub mod xrce_serial;

/// The generated message types, one per `msg/*.msg` file.
// Generated code spells every default out, whether or not a derive could.
#[allow(clippy::derivable_impls)]
pub mod msg {
    include!(concat!(env!("OUT_DIR"), "/messages.rs"));
}

pub use msg::AnyMessage;
pub use wire::{Message, WireError};
pub mod ulog;
