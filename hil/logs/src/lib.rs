//! Readers of field logs: PX4 ULog (through `slung_proto::ulog`), MAVLink telemetry logs, and the
//! musls slung-load logger's text files. Each reader names the file and the byte offset or line of
//! any problem, and never panics on bad input.

pub mod frames;
pub mod musls;
pub mod tlog;
