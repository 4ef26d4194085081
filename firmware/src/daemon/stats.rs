//! Telemetry-in to setpoint-out latency, logged at info when the daemon stops. Two measures per
//! setpoint written to the autopilot link: from the newest position before it (what the daemon
//! adds to the control loop's delay: the setpoint is computed from that position) and from the
//! first position since the previous setpoint (how old the oldest unanswered position got; with
//! 50 Hz positions and 30 Hz setpoints, mostly the rate mismatch).

use std::time::{Duration, Instant};

/// Most samples kept per measure (about an hour at 30 Hz); later ones are counted but not stored.
const MAX_SAMPLES: usize = 100_000;

#[derive(Debug, Default)]
pub struct Latency {
    /// (first, newest) position since the last setpoint.
    pending: Option<(Instant, Instant)>,
    from_newest: Samples,
    from_first: Samples,
}

/// Percentiles of one measure, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Percentiles {
    pub p50_us: u32,
    pub p99_us: u32,
    /// Every sample counted, the ones beyond [`MAX_SAMPLES`] too.
    pub samples: u64,
}

impl Latency {
    /// A position arrived (LOCAL_POSITION_NED or ODOMETRY).
    pub fn telemetry_in(&mut self, at: Instant) {
        let first = self.pending.map_or(at, |(first, _)| first);
        self.pending = Some((first, at));
    }

    /// A setpoint was written.
    pub fn setpoint_out(&mut self, at: Instant) {
        if let Some((first, newest)) = self.pending.take() {
            self.from_first.record(at.saturating_duration_since(first));
            self.from_newest.record(at.saturating_duration_since(newest));
        }
    }

    /// From the newest position before each setpoint; `None` without samples.
    pub fn from_newest(&self) -> Option<Percentiles> {
        self.from_newest.percentiles()
    }

    /// From the first position since the previous setpoint; `None` without samples.
    pub fn from_first(&self) -> Option<Percentiles> {
        self.from_first.percentiles()
    }
}

#[derive(Debug, Default)]
struct Samples {
    us: Vec<u32>,
    overflow: u64,
}

impl Samples {
    fn record(&mut self, d: Duration) {
        if self.us.len() < MAX_SAMPLES {
            self.us.push(u32::try_from(d.as_micros()).unwrap_or(u32::MAX));
        } else {
            self.overflow += 1;
        }
    }

    fn percentiles(&self) -> Option<Percentiles> {
        let mut s = self.us.clone();
        if s.is_empty() {
            return None;
        }
        s.sort_unstable();
        let at = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
        Some(Percentiles {
            p50_us: at(0.5),
            p99_us: at(0.99),
            samples: s.len() as u64 + self.overflow,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_setpoint_is_timed_from_the_newest_and_from_the_first_position_before_it() {
        let mut l = Latency::default();
        assert_eq!(l.from_newest(), None);
        assert_eq!(l.from_first(), None);
        let t0 = Instant::now();
        for i in 1..=100u64 {
            let start = t0 + Duration::from_millis(10 * i);
            l.telemetry_in(start);
            // A second position before the setpoint is the newest, but not the first.
            l.telemetry_in(start + Duration::from_micros(50));
            l.setpoint_out(start + Duration::from_micros(50 + i * 10));
        }
        // A setpoint without a position before it is not a sample.
        l.setpoint_out(t0 + Duration::from_secs(5));
        let newest = l.from_newest().expect("samples");
        let first = l.from_first().expect("samples");
        assert_eq!((newest.p50_us, newest.p99_us, newest.samples), (510, 990, 100));
        assert_eq!((first.p50_us, first.p99_us, first.samples), (560, 1040, 100));
    }
}
