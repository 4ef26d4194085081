//! The flight log: one ULog file per daemon run (start to stop), with every proto topic that goes
//! in or out of the core, readable by pyulog.
//!
//! One file per run rather than per arming: a daemon is started for a flight (systemd starts it
//! on boot, the operator's mission is one power cycle), and the moments before arming and after
//! disarming are the ones worth having when something went wrong. Records are buffered in memory
//! and written whole at every sync (`[log].sync_interval_s`), then fsynced: the file only ever
//! ends on a message boundary, so after a SIGKILL it reads up to the last sync.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use anyhow::Context;
use slung_proto::AnyMessage;
use slung_proto::flight_log::FlightLog;
use slung_proto::ulog::InfoValue;
use slung_proto::ulog::writer::ByteSink;

/// The bytes logged since the last sync, shared between the ULog writer and the file writer.
#[derive(Clone, Default)]
struct Pending(Arc<Mutex<Vec<u8>>>);

impl ByteSink for Pending {
    type Error = std::convert::Infallible;
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Self::Error> {
        // A poisoned lock only means a panic elsewhere mid-append; the bytes are still ours.
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .extend_from_slice(bytes);
        Ok(())
    }
}

/// Messages between syncs: a `Vec` the file receives whole.
pub struct UlogSink {
    log: FlightLog<Pending>,
    pending: Pending,
    file: File,
    path: PathBuf,
    failed: bool,
}

impl UlogSink {
    /// Creates `<dir>/slungd-<drone>-<UTC time>.ulg` (the directory too).
    pub fn create(dir: &Path, drone_id: u8, start_us: u64) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating log.dir {}", dir.display()))?;
        let path = dir.join(format!("slungd-{drone_id}-{}.ulg", utc_stamp()));
        let file = File::create(&path).with_context(|| format!("creating flight log {}", path.display()))?;
        let pending = Pending::default();
        let mut log = FlightLog::new(pending.clone(), start_us).map_err(|e| anyhow::anyhow!("ULog header: {e}"))?;
        let info = |log: &mut FlightLog<Pending>, key: &str, value: &str| {
            log.info(key, InfoValue::Chars(value.as_bytes()))
                .map_err(|e| anyhow::anyhow!("ULog info {key}: {e}"))
        };
        info(&mut log, "sys_name", "slungd")?;
        info(&mut log, "ver_sw", env!("CARGO_PKG_VERSION"))?;
        info(&mut log, "sys_uuid", &format!("slung-drone-{drone_id}"))?;
        let mut sink = Self {
            log,
            pending,
            file,
            path,
            failed: false,
        };
        sink.sync()?;
        tracing::info!(path = %sink.path.display(), "flight log opened");
        Ok(sink)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Logs one message; `multi_id` tells instances apart (the drone id for peers' messages).
    pub fn log(&mut self, message: &AnyMessage, multi_id: u8) {
        if let Err(e) = self.log.log_any(message, multi_id) {
            self.fail(&format!("{e}"));
        }
    }

    /// A text line (level as syslog: 6 info, 4 warning, 3 error).
    pub fn text(&mut self, level: u8, timestamp_us: u64, text: &str) {
        if let Err(e) = self.log.text(level, timestamp_us, text) {
            self.fail(&format!("{e}"));
        }
    }

    /// Writes what was logged since the last sync and fsyncs the file.
    pub fn sync(&mut self) -> anyhow::Result<()> {
        let bytes = std::mem::take(&mut *self.pending.0.lock().unwrap_or_else(PoisonError::into_inner));
        if bytes.is_empty() {
            return Ok(());
        }
        self.file
            .write_all(&bytes)
            .and_then(|()| self.file.sync_data())
            .with_context(|| format!("writing flight log {}", self.path.display()))
    }

    fn fail(&mut self, error: &str) {
        if !self.failed {
            tracing::error!(path = %self.path.display(), error, "flight log record dropped");
            self.failed = true;
        }
    }
}

/// `YYYY-MM-DDTHH-MM-SSZ` from the system clock (no `:` in file names).
fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}-{:02}-{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_proto::msg::FlightPhase;
    use slung_proto::ulog::file::UlogFile;

    #[test]
    fn civil_dates_match_known_days() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_782), (2024, 2, 29));
        assert_eq!(civil_from_days(20_801), (2026, 12, 14));
    }

    #[test]
    fn synced_records_are_in_the_file_and_it_parses() {
        let dir = std::env::temp_dir().join(format!("slungd-ulog-test-{}", std::process::id()));
        let mut sink = UlogSink::create(&dir, 2, 1_000).expect("log created");
        for i in 0..5u64 {
            let phase = FlightPhase {
                timestamp: 2_000 + i,
                drone_id: 2,
                phase: FlightPhase::PHASE_HOVER,
                ..FlightPhase::default()
            };
            sink.log(&AnyMessage::FlightPhase(phase), 0);
            sink.sync().expect("sync");
        }
        let bytes = std::fs::read(sink.path()).expect("read back");
        let file = UlogFile::parse(&bytes).expect("a valid ULog");
        let phases = file
            .datasets
            .iter()
            .find(|d| d.name == "flight_phase")
            .expect("flight_phase logged");
        assert_eq!(phases.len(), 5);
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
