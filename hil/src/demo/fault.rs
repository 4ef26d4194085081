//! Faults the demo injects for the failure tests: `KIND:DRONE@PHASE+DELAYs[:DURATIONs]`.
//!
//! - `kill-daemon:2@mission+5s`: SIGKILL drone 2's daemon 5 s after the formation enters Mission.
//! - `cut-link:1@mission+3s:2s`: drop everything on drone 1's autopilot link for 2 s.
//! - `rc:3@mission+4s:3s`: drone 3's pilot flips the RC switch to POSCTL, and back after 3 s.
//!
//! PHASE is a flight phase name (`hover`, `mission`, `tensioning`, ...; case and `_` ignored); the
//! delay counts from the first time any drone reports that phase.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

use slung_firmware::Phase;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    KillDaemon,
    CutLink,
    Rc,
}

/// One fault and when it strikes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fault {
    pub kind: FaultKind,
    pub drone: u8,
    pub after_phase: Phase,
    pub delay_s: f64,
    /// How long a link cut or an RC override lasts (0 for a kill).
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FaultParseError {
    pub input: String,
    pub problem: String,
}

impl fmt::Display for FaultParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "--fault {:?}: {} (expected KIND:DRONE@PHASE+DELAYs[:DURATIONs], e.g. cut-link:1@mission+3s:2s)",
            self.input, self.problem
        )
    }
}

impl std::error::Error for FaultParseError {}

fn seconds(s: &str) -> Option<f64> {
    s.strip_suffix('s')
        .unwrap_or(s)
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v >= 0.0)
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(input: &str) -> Result<Self, Self::Err> {
        let err = |problem: &str| FaultParseError {
            input: input.to_string(),
            problem: problem.to_string(),
        };
        let (kind, rest) = input.split_once(':').ok_or_else(|| err("no `:` after the kind"))?;
        let kind = match kind {
            "kill-daemon" => FaultKind::KillDaemon,
            "cut-link" => FaultKind::CutLink,
            "rc" => FaultKind::Rc,
            other => return Err(err(&format!("unknown kind `{other}` (kill-daemon, cut-link, rc)"))),
        };
        let (drone, rest) = rest.split_once('@').ok_or_else(|| err("no `@PHASE` after the drone"))?;
        let drone: u8 = drone
            .parse()
            .ok()
            .filter(|d| *d > 0)
            .ok_or_else(|| err(&format!("drone `{drone}` is not 1..=255")))?;
        let (when, duration) = match rest.split_once(':') {
            Some((when, d)) => (when, Some(d)),
            None => (rest, None),
        };
        let (phase, delay) = when.split_once('+').unwrap_or((when, "0"));
        let after_phase = Phase::from_name(phase).ok_or_else(|| err(&format!("unknown phase `{phase}`")))?;
        let delay_s = seconds(delay).ok_or_else(|| err(&format!("delay `{delay}` is not seconds")))?;
        let duration_s = match (kind, duration) {
            (FaultKind::KillDaemon, None) => 0.0,
            (FaultKind::KillDaemon, Some(_)) => return Err(err("a kill has no duration")),
            (_, Some(d)) => seconds(d).ok_or_else(|| err(&format!("duration `{d}` is not seconds")))?,
            (_, None) => return Err(err("a link cut or RC override needs `:DURATIONs`")),
        };
        Ok(Self {
            kind,
            drone,
            after_phase,
            delay_s,
            duration_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_documented_examples_parse() {
        let k: Fault = "kill-daemon:2@mission+5s".parse().unwrap();
        assert_eq!(
            (k.kind, k.drone, k.after_phase, k.delay_s, k.duration_s),
            (FaultKind::KillDaemon, 2, Phase::Mission, 5.0, 0.0)
        );
        let c: Fault = "cut-link:1@hover+3s:2s".parse().unwrap();
        assert_eq!(
            (c.kind, c.after_phase, c.duration_s),
            (FaultKind::CutLink, Phase::Hover, 2.0)
        );
        let r: Fault = "rc:3@Mission+4.5:3s".parse().unwrap();
        assert_eq!((r.kind, r.drone, r.delay_s), (FaultKind::Rc, 3, 4.5));
    }

    #[test]
    fn malformed_faults_say_what_is_wrong() {
        for (bad, what) in [
            ("nuke:1@mission+1s", "unknown kind"),
            ("rc:0@mission+1s:1s", "drone"),
            ("rc:1@orbit+1s:1s", "unknown phase"),
            ("rc:1@mission+1s", "needs"),
            ("kill-daemon:1@mission+1s:2s", "no duration"),
            ("cut-link:1@mission+-1s:2s", "delay"),
            ("rc", "no `:`"),
        ] {
            let e = bad.parse::<Fault>().unwrap_err().to_string();
            assert!(e.contains(what) && e.contains(bad), "{bad}: {e}");
        }
    }
}
