//! `slung-hil bench-read FILE..`: the readers' throughput, one JSON line per file. Each file is
//! read whole (file to parsed records, as `replay` reads it) `repeat` times and the best time is
//! kept; the first read also warms the page cache. `scripts/bench-read.sh` runs it beside
//! pyulog and pymavlink on the same files.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use serde::Serialize;
use slung_proto::ulog::file::UlogFile;

use super::LogFormat;
use crate::logs::{musls, tlog};

#[derive(Debug, Clone, Serialize)]
pub struct ReadThroughput {
    pub file: String,
    pub format: &'static str,
    pub bytes: u64,
    /// Records read: ULog data messages, tlog frames, musls samples.
    pub messages: usize,
    pub best_s: f64,
    pub mb_per_s: f64,
}

/// Reads `path` `repeat` times (at least once); errors name the file.
pub fn read_throughput(path: &Path, repeat: usize) -> Result<ReadThroughput> {
    let format = LogFormat::of(path)?;
    let bytes = std::fs::metadata(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        .len();
    let mut best_s = f64::INFINITY;
    let mut messages = 0;
    for _ in 0..repeat.max(1) {
        let start = Instant::now();
        messages = match format {
            LogFormat::Ulog => UlogFile::open(path)?.datasets.iter().map(|d| d.len()).sum(),
            LogFormat::Tlog => tlog::read(path)?.records.len(),
            LogFormat::Musls => musls::read(path)?.samples.len(),
        };
        best_s = best_s.min(start.elapsed().as_secs_f64());
    }
    Ok(ReadThroughput {
        file: path.display().to_string(),
        format: format.name(),
        bytes,
        messages,
        best_s,
        mb_per_s: bytes as f64 / 1e6 / best_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_what_the_reader_reads_and_names_a_missing_file() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/px4-ulog/sample_log_small.ulg");
        let r = read_throughput(&data, 2).expect("PX4's log reads");
        let file = UlogFile::open(&data).expect("reads");
        assert_eq!(r.messages, file.datasets.iter().map(|d| d.len()).sum::<usize>());
        assert!(r.messages > 1000 && r.best_s > 0.0 && r.mb_per_s.is_finite());
        let e = read_throughput(Path::new("/nonexistent/x.tlog"), 1).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/x.tlog: "), "{e}");
    }
}
