//! `slung-hil replay`: a field log as a time-ordered stream of proto messages, its summary and its
//! export.

pub mod bench;
pub mod csv;
pub mod musls_stream;
pub mod plots;
pub mod rerun;
pub mod score;
pub mod stream;
pub mod summary;

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use slung_proto::ulog::file::UlogFile;

pub use summary::{ReplaySummary, TopicCount, summarize};

use crate::logs::{musls, tlog};

/// The log formats replay reads, told by the file's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    /// `.ulg`: ours and PX4's.
    Ulog,
    /// `.tlog`: MAVLink frames, each after an 8-byte big-endian timestamp.
    Tlog,
    /// `.txt`: the musls slung-load logger.
    Musls,
}

impl LogFormat {
    /// The format of `path`; an unknown extension is an error that names the file.
    pub fn of(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
            "ulg" => Ok(Self::Ulog),
            "tlog" => Ok(Self::Tlog),
            "txt" => Ok(Self::Musls),
            _ => bail!(
                "{}: unknown log format (expected .ulg, .tlog or a musls .txt)",
                path.display()
            ),
        }
    }

    /// The name the replay JSON gives it (`format`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Ulog => "ulog",
            Self::Tlog => "tlog",
            Self::Musls => "musls",
        }
    }
}

/// `slung-hil replay LOG`: the log's summary and, for a slungd log, the firmware core re-run on
/// it in log time, as fast as possible or, with `realtime`, at the pace it was flown.
pub fn replay(path: &Path, realtime: bool) -> Result<ReplaySummary> {
    let mut summary = summarize(path)?;
    if summary.format == LogFormat::Ulog.name() {
        let mut start: Option<(std::time::Instant, u64)> = None;
        let mut pace = |t_us: u64| {
            if !realtime {
                return;
            }
            let (wall, log) = *start.get_or_insert((std::time::Instant::now(), t_us));
            let due = wall + std::time::Duration::from_micros(t_us.saturating_sub(log));
            std::thread::sleep(due.saturating_duration_since(std::time::Instant::now()));
        };
        let rerun = rerun::rerun_file(path, &mut pace)?;
        summary.differences = rerun.differences;
        summary.estimator = rerun.estimator;
    }
    Ok(summary)
}

/// Any supported log as a ULog: ours and PX4's as they are, a tlog or a musls log through its
/// proto stream. Errors name the file.
pub fn load_as_ulog(path: &Path) -> Result<UlogFile> {
    let source = path.display().to_string();
    match LogFormat::of(path)? {
        LogFormat::Ulog => Ok(UlogFile::open(path)?),
        LogFormat::Tlog => stream::to_ulog(&stream::tlog_stream(&tlog::read(path)?), &source),
        LogFormat::Musls => stream::to_ulog(&musls_stream::stream(&musls::read(path)?), &source),
    }
}

/// `--csv DIR`: the log's topics as CSV files (see [`csv`]), with a progress bar on stderr when
/// it is a terminal.
pub fn export_csv(path: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    let file = load_as_ulog(path)?;
    let bar = progress_bar("csv", csv::rows(&file), "rows");
    let files = csv::write(&file, dir, file_prefix(path), &|n| bar.inc(n))?;
    bar.finish_and_clear();
    Ok(files)
}

/// `--plots DIR`: a PNG per topic instance (see [`plots`]), with a progress bar as `--csv`.
pub fn export_plots(path: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    let file = load_as_ulog(path)?;
    let bar = progress_bar("plots", file.datasets.len() as u64, "topics");
    let files = plots::write(&file, dir, file_prefix(path), &|n| bar.inc(n))?;
    bar.finish_and_clear();
    Ok(files)
}

/// Exported files are named after the log.
fn file_prefix(path: &Path) -> &str {
    path.file_stem().and_then(|s| s.to_str()).unwrap_or("log")
}

/// A bar on stderr (hidden when it is not a terminal).
fn progress_bar(message: &'static str, len: u64, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!("{{msg}} [{{bar:30}}] {{pos}}/{{len}} {unit}"))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(message);
    bar
}
