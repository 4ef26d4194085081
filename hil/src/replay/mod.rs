//! `slung-hil replay`: a field log as a time-ordered stream of proto messages, and its summary.

pub mod musls_stream;
pub mod summary;

pub use summary::{ReplaySummary, TopicCount, summarize};
