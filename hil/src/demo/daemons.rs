//! One slungd process per drone: this executable re-run as `slung-hil daemon --config FILE`, its
//! stderr in `logs/daemon<i>.log`, and its CPU time and memory read from /proc while it runs.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde::Serialize;

use super::report::round;
use crate::process::{parse_status_kb, proc_cpu_s, proc_status, still_running};

/// CPU and memory of one daemon over the flight, rounded as the summary shows them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Usage {
    /// CPU time over wall time while sampled, percent of one core.
    pub cpu_percent: f64,
    /// Largest resident set seen, MB (10^6 bytes). Most of it is the executable's code, mapped
    /// from the file and shared by every process running it (this demo's daemons run the whole
    /// slung-hil executable)...
    pub max_rss_mb: f64,
    /// ... and this the daemon's own memory (heap, stacks: RssAnon), MB.
    pub max_rss_anon_mb: f64,
    /// Seconds over which CPU was measured.
    pub sampled_s: f64,
}

/// A running daemon and what has been measured of it.
pub struct Daemon {
    pub drone: u8,
    pub config: PathBuf,
    pub log: PathBuf,
    child: Child,
    first: Option<(Instant, f64)>,
    last: Option<(Instant, f64)>,
    max_rss_kb: u64,
    max_rss_anon_kb: u64,
    pub exit: Option<std::process::ExitStatus>,
}

impl Daemon {
    /// Starts `exe daemon --config CONFIG`, stderr to `log`.
    pub fn spawn(exe: &Path, drone: u8, config: &Path, log: &Path) -> anyhow::Result<Self> {
        let stderr = File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(exe)
            .arg("daemon")
            .arg("--config")
            .arg(config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .with_context(|| format!("starting {} daemon --config {}", exe.display(), config.display()))?;
        Ok(Self {
            drone,
            config: config.to_path_buf(),
            log: log.to_path_buf(),
            child,
            first: None,
            last: None,
            max_rss_kb: 0,
            max_rss_anon_kb: 0,
            exit: None,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether the process is still running (reaps it when it has ended).
    pub fn running(&mut self) -> bool {
        still_running(&mut self.child, &mut self.exit)
    }

    /// Reads CPU time and RSS from /proc.
    pub fn sample(&mut self) {
        if !self.running() {
            return;
        }
        let pid = self.pid();
        if let Some(cpu_s) = proc_cpu_s(pid) {
            let now = Instant::now();
            if self.first.is_none() {
                self.first = Some((now, cpu_s));
            }
            self.last = Some((now, cpu_s));
        }
        // One read of the status file for both figures.
        if let Some(status) = proc_status(&pid.to_string()) {
            if let Some(kb) = parse_status_kb(&status, "VmRSS:") {
                self.max_rss_kb = self.max_rss_kb.max(kb);
            }
            if let Some(kb) = parse_status_kb(&status, "RssAnon:") {
                self.max_rss_anon_kb = self.max_rss_anon_kb.max(kb);
            }
        }
    }

    pub fn usage(&self) -> Usage {
        let (cpu_percent, sampled_s) = match (self.first, self.last) {
            (Some((t0, c0)), Some((t1, c1))) if t1 > t0 => {
                let wall = (t1 - t0).as_secs_f64();
                (100.0 * (c1 - c0) / wall, wall)
            }
            _ => (f64::NAN, 0.0),
        };
        Usage {
            cpu_percent: round(cpu_percent, 2),
            max_rss_mb: round(self.max_rss_kb as f64 * 1024.0 / 1e6, 2),
            max_rss_anon_mb: round(self.max_rss_anon_kb as f64 * 1024.0 / 1e6, 2),
            sampled_s: round(sampled_s, 1),
        }
    }

    /// SIGKILL now (a crashed daemon).
    pub fn kill(&mut self) {
        if self.running() {
            let _ = self.child.kill();
            self.exit = self.child.wait().ok();
        }
    }

    /// SIGTERM, then SIGKILL if it has not exited within `grace`.
    pub fn stop(&mut self, grace: Duration) {
        if !self.running() {
            return;
        }
        if let Ok(pid) = i32::try_from(self.pid()) {
            let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if !self.running() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        // Never leave a daemon behind, whatever happened to the demo.
        self.kill();
    }
}
