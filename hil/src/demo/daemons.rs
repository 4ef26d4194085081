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
        if self.exit.is_some() {
            return false;
        }
        match self.child.try_wait() {
            Ok(Some(status)) => {
                self.exit = Some(status);
                false
            }
            Ok(None) => true,
            Err(_) => false,
        }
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

/// utime + stime of a process, seconds.
pub(crate) fn proc_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat_cpu_ticks(&stat).map(|ticks| ticks as f64 / clock_ticks_per_s())
}

/// Fields 14 and 15 of /proc/PID/stat, counted after the parenthesised command name (which may
/// itself hold spaces or parentheses).
fn parse_stat_cpu_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3 (state), so field n is fields[n - 3].
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some(utime + stime)
}

fn clock_ticks_per_s() -> f64 {
    match nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK) {
        Ok(Some(t)) if t > 0 => t as f64,
        _ => 100.0,
    }
}

/// The text of /proc/`process`/status (`process` a pid, or "self").
fn proc_status(process: &str) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{process}/status")).ok()
}

/// A kB field of /proc/`process`/status.
pub(crate) fn proc_status_kb(process: &str, key: &str) -> Option<u64> {
    parse_status_kb(&proc_status(process)?, key)
}

fn parse_status_kb(status: &str, key: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_cpu_fields_are_found_after_an_awkward_command_name() {
        let stat = "4242 (sl ung) d) S 1 4242 4242 0 -1 4194560 100 0 0 0 7 5 0 0 20 0 3 0 123 456 789";
        assert_eq!(parse_stat_cpu_ticks(stat), Some(12));
        assert_eq!(parse_stat_cpu_ticks("garbage"), None);
    }

    #[test]
    fn status_rss_is_read_in_kilobytes() {
        let status = "Name:\tslung-hil\nVmHWM:\t  9000 kB\nVmRSS:\t  8123 kB\n";
        assert_eq!(parse_status_kb(status, "VmRSS:"), Some(8123));
        assert_eq!(parse_status_kb(status, "VmSwap:"), None);
    }

    #[test]
    fn own_process_has_cpu_time_and_memory() {
        let pid = std::process::id();
        assert!(proc_cpu_s(pid).is_some());
        let rss = proc_status_kb("self", "VmRSS:").expect("VmRSS");
        let anon = proc_status_kb("self", "RssAnon:").expect("RssAnon");
        assert!(anon > 0 && anon < rss, "RssAnon {anon} kB of VmRSS {rss} kB");
    }
}
