//! The flight log: one ULog file per daemon run (start to stop), with every proto topic that goes
//! in or out of the core, readable by pyulog.
//!
//! One file per run rather than per arming: a daemon is started for a flight (systemd starts it
//! on boot, the operator's mission is one power cycle), and the moments before arming and after
//! disarming are the ones worth having when something went wrong. Records are buffered in memory
//! and written whole at every sync (`[log].sync_interval_s`): the file only ever ends on a message
//! boundary, so after a SIGKILL it reads up to the last sync. The fsync that makes a sync survive
//! a power cut runs on a thread of its own: on an SD card it can take hundreds of milliseconds,
//! which the control loop must not wait for.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::thread::JoinHandle;

use anyhow::Context;
use slung_proto::AnyMessage;
use slung_proto::flight_log::FlightLog;
use slung_proto::ulog::InfoValue;

/// The info key that holds the daemon's configuration file, verbatim: a replay of the log builds
/// the same core from it.
pub const CONFIG_INFO_KEY: &str = "slungd_config";

/// Messages between syncs: a `Vec` the file receives whole.
pub struct UlogSink {
    log: FlightLog<Vec<u8>>,
    file: File,
    path: PathBuf,
    failed: bool,
    fsync: Fsync,
}

/// The thread that fsyncs the file when asked; one request waits at most (more add nothing).
struct Fsync {
    request: Option<SyncSender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl Fsync {
    fn start(file: &File, path: &Path) -> anyhow::Result<Self> {
        let file = file
            .try_clone()
            .with_context(|| format!("opening flight log {} for fsync", path.display()))?;
        let path = path.to_path_buf();
        let (request, requests) = std::sync::mpsc::sync_channel::<()>(1);
        let thread = std::thread::Builder::new()
            .name("slungd-fsync".into())
            .spawn(move || {
                for () in requests {
                    if let Err(e) = file.sync_data() {
                        tracing::error!(path = %path.display(), error = %e, "flight log fsync failed");
                    }
                }
            })
            .context("starting the flight log's fsync thread")?;
        Ok(Self {
            request: Some(request),
            thread: Some(thread),
        })
    }

    fn request(&self) {
        if let Some(r) = &self.request
            && let Err(TrySendError::Disconnected(())) = r.try_send(())
        {
            tracing::error!("flight log fsync thread gone");
        }
    }

    /// Lets the thread finish what it was asked and end.
    fn stop(&mut self) {
        self.request = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for UlogSink {
    fn drop(&mut self) {
        self.fsync.stop();
    }
}

impl UlogSink {
    /// Creates `<dir>/slungd-<drone>-<UTC time>.ulg` (the directory too), holding `config_toml`.
    pub fn create(dir: &Path, drone_id: u8, config_toml: &str, start_us: u64) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating log.dir {}", dir.display()))?;
        let path = dir.join(format!("slungd-{drone_id}-{}.ulg", utc_stamp()));
        let file = File::create(&path).with_context(|| format!("creating flight log {}", path.display()))?;
        let mut log = FlightLog::new(Vec::new(), start_us).map_err(|e| anyhow::anyhow!("ULog header: {e}"))?;
        let info = |log: &mut FlightLog<Vec<u8>>, key: &str, value: &str| {
            log.info(key, InfoValue::Chars(value.as_bytes()))
                .map_err(|e| anyhow::anyhow!("ULog info {key}: {e}"))
        };
        info(&mut log, "sys_name", "slungd")?;
        info(&mut log, "ver_sw", env!("CARGO_PKG_VERSION"))?;
        info(&mut log, "sys_uuid", &format!("slung-drone-{drone_id}"))?;
        info(&mut log, CONFIG_INFO_KEY, config_toml)?;
        let fsync = Fsync::start(&file, &path)?;
        let mut sink = Self {
            log,
            file,
            path,
            failed: false,
            fsync,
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

    /// Logs one message on another of its type's topics (`vehicle_mocap_odometry`).
    pub fn log_on(&mut self, topic: &'static str, message: &AnyMessage, multi_id: u8) {
        if let Err(e) = self.log.log_any_on(topic, message, multi_id) {
            self.fail(&format!("{e}"));
        }
    }

    /// A text line (level as syslog: 6 info, 4 warning, 3 error).
    pub fn text(&mut self, level: u8, timestamp_us: u64, text: &str) {
        if let Err(e) = self.log.text(level, timestamp_us, text) {
            self.fail(&format!("{e}"));
        }
    }

    /// Writes what was logged since the last sync, whole, and has the file fsynced in the
    /// background.
    pub fn sync(&mut self) -> anyhow::Result<()> {
        self.write()?;
        self.fsync.request();
        Ok(())
    }

    /// Writes what is left and fsyncs the file before returning: the end of a run.
    pub fn close(mut self) -> anyhow::Result<()> {
        self.write()?;
        self.fsync.stop();
        self.file
            .sync_data()
            .with_context(|| format!("fsync of flight log {}", self.path.display()))
    }

    fn write(&mut self) -> anyhow::Result<()> {
        // Drained in place: the buffer keeps its capacity from one sync to the next.
        let bytes = self.log.sink_mut();
        if bytes.is_empty() {
            return Ok(());
        }
        let written = self.file.write_all(bytes);
        bytes.clear();
        written.with_context(|| format!("writing flight log {}", self.path.display()))
    }

    fn fail(&mut self, error: &str) {
        if !self.failed {
            tracing::error!(path = %self.path.display(), error, "flight log record dropped");
            self.failed = true;
        }
    }
}

/// `YYYY-MM-DDTHH-MM-SSZ` from the system clock (RFC 3339 without `:`, which file names avoid).
fn utc_stamp() -> String {
    utc_stamp_of(std::time::SystemTime::now())
}

fn utc_stamp_of(t: std::time::SystemTime) -> String {
    humantime::format_rfc3339_seconds(t).to_string().replace(':', "-")
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_proto::msg::FlightPhase;
    use slung_proto::ulog::file::UlogFile;

    #[test]
    fn file_stamps_are_utc_without_colons() {
        let day = |d: u64| std::time::UNIX_EPOCH + std::time::Duration::from_secs(d * 86_400);
        assert_eq!(utc_stamp_of(std::time::UNIX_EPOCH), "1970-01-01T00-00-00Z");
        assert_eq!(utc_stamp_of(day(19_782)), "2024-02-29T00-00-00Z");
        let t = day(20_801) + std::time::Duration::from_secs(3 * 3600 + 4 * 60 + 5);
        assert_eq!(utc_stamp_of(t), "2026-12-14T03-04-05Z");
    }

    #[test]
    fn synced_records_are_in_the_file_and_it_parses() {
        let dir = std::env::temp_dir().join(format!("slungd-ulog-test-{}", std::process::id()));
        let mut sink = UlogSink::create(&dir, 2, "[core]\n", 1_000).expect("log created");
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
        // What is logged after the last sync is written at the close.
        sink.log(&AnyMessage::FlightPhase(FlightPhase::default()), 0);
        let path = sink.path().to_path_buf();
        sink.close().expect("closed");
        let file = UlogFile::parse(&std::fs::read(&path).expect("read back")).expect("a valid ULog");
        let phases = file.datasets.iter().find(|d| d.name == "flight_phase").expect("logged");
        assert_eq!(phases.len(), 6);
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
