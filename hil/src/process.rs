//! Child processes of the harnesses (daemons, PX4): whether they still run, and their CPU time
//! and memory, read from /proc.

use std::process::Child;

/// Whether `child` still runs; once it has ended, its status goes into `exit` (and it is reaped).
pub fn still_running(child: &mut Child, exit: &mut Option<std::process::ExitStatus>) -> bool {
    if exit.is_some() {
        return false;
    }
    match child.try_wait() {
        Ok(Some(status)) => {
            *exit = Some(status);
            false
        }
        Ok(None) => true,
        Err(_) => false,
    }
}

/// utime + stime of a process, seconds.
pub fn proc_cpu_s(pid: u32) -> Option<f64> {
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
pub fn proc_status(process: &str) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{process}/status")).ok()
}

/// A kB field of /proc/`process`/status.
pub fn proc_status_kb(process: &str, key: &str) -> Option<u64> {
    parse_status_kb(&proc_status(process)?, key)
}

pub fn parse_status_kb(status: &str, key: &str) -> Option<u64> {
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
