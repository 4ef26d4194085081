//! The JSON summary of `slung-hil replay` (DESIGN.md §6): format, duration, topics and the
//! core's re-run differences.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use serde::Serialize;
use slung_proto::ulog::file::UlogFile;

use super::rerun::Differences;
use super::score::EstimatorScore;
use super::{LogFormat, musls_stream};
use crate::logs::{musls, tlog};

#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub struct TopicCount {
    pub name: String,
    pub multi_id: u32,
    pub count: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct ReplaySummary {
    /// `ulog`, `tlog` or `musls`.
    pub format: &'static str,
    pub duration_s: f64,
    pub topics: Vec<TopicCount>,
    /// Filled by [`super::replay`] for a slungd log; `{}` otherwise.
    pub differences: Differences,
    /// The estimation re-run against the log's truth, where it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimator: Option<EstimatorScore>,
}

fn count<'a>(keys: impl Iterator<Item = (&'a str, u32)>) -> Vec<TopicCount> {
    let mut counts: BTreeMap<(&str, u32), usize> = BTreeMap::new();
    for key in keys {
        *counts.entry(key).or_default() += 1;
    }
    counts
        .into_iter()
        .map(|((name, multi_id), count)| TopicCount {
            name: name.to_string(),
            multi_id,
            count,
        })
        .collect()
}

/// Reads a log by its extension and summarises it; errors name the file.
pub fn summarize(path: &Path) -> Result<ReplaySummary> {
    let format = LogFormat::of(path)?;
    match format {
        LogFormat::Ulog => {
            let file = UlogFile::open(path)?;
            let topics = file
                .datasets
                .iter()
                .map(|d| TopicCount {
                    name: d.name.clone(),
                    multi_id: u32::from(d.multi_id),
                    count: d.len(),
                })
                .collect();
            let duration_s = file.last_timestamp_us.saturating_sub(file.start_timestamp_us) as f64 * 1e-6;
            Ok(ReplaySummary {
                format: format.name(),
                duration_s,
                topics,
                differences: Differences::default(),
                estimator: None,
            })
        }
        LogFormat::Tlog => {
            let log = tlog::read(path)?;
            let topics = count(log.records.iter().map(|r| (r.name(), u32::from(r.system_id))));
            Ok(ReplaySummary {
                format: format.name(),
                duration_s: log.duration_s(),
                topics,
                differences: Differences::default(),
                estimator: None,
            })
        }
        LogFormat::Musls => {
            let log = musls::read(path)?;
            let stream = musls_stream::stream(&log);
            let topics = count(stream.iter().map(|m| (m.topic, u32::from(m.multi_id))));
            Ok(ReplaySummary {
                format: format.name(),
                duration_s: log.duration_s(),
                topics,
                differences: Differences::default(),
                estimator: None,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_extension_is_named() {
        let err = summarize(Path::new("flight.csv")).unwrap_err();
        assert!(err.to_string().contains("flight.csv: unknown log format"), "{err}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = summarize(Path::new("/nonexistent/x.ulg")).unwrap_err();
        assert!(err.to_string().starts_with("/nonexistent/x.ulg: "), "{err}");
    }
}
