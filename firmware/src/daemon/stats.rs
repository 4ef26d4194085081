//! Telemetry-in to setpoint-out latency: from a LOCAL_POSITION_NED arriving to the next
//! setpoint written to the autopilot link. Logged at info when the daemon stops.

use std::time::{Duration, Instant};

/// Most samples kept (about an hour at 30 Hz); later ones are counted but not stored.
const MAX_SAMPLES: usize = 100_000;

#[derive(Debug, Default)]
pub struct Latency {
    pending: Option<Instant>,
    samples_us: Vec<u32>,
    overflow: u64,
}

impl Latency {
    /// A position arrived (LOCAL_POSITION_NED or ODOMETRY); the first one since the last setpoint
    /// starts the clock.
    pub fn telemetry_in(&mut self, at: Instant) {
        self.pending.get_or_insert(at);
    }

    /// A setpoint was written.
    pub fn setpoint_out(&mut self, at: Instant) {
        if let Some(start) = self.pending.take() {
            self.record(at.saturating_duration_since(start));
        }
    }

    fn record(&mut self, d: Duration) {
        if self.samples_us.len() < MAX_SAMPLES {
            self.samples_us.push(u32::try_from(d.as_micros()).unwrap_or(u32::MAX));
        } else {
            self.overflow += 1;
        }
    }

    /// (p50, p99, samples) in microseconds; `None` without samples.
    pub fn percentiles_us(&self) -> Option<(u32, u32, usize)> {
        let mut s = self.samples_us.clone();
        if s.is_empty() {
            return None;
        }
        s.sort_unstable();
        let at = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
        Some((at(0.5), at(0.99), s.len()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_pair_each_setpoint_with_the_first_telemetry_before_it() {
        let mut l = Latency::default();
        assert_eq!(l.percentiles_us(), None);
        let t0 = Instant::now();
        for i in 1..=100u64 {
            let start = t0 + Duration::from_millis(10 * i);
            l.telemetry_in(start);
            // A second sample before the setpoint does not restart the clock.
            l.telemetry_in(start + Duration::from_micros(50));
            l.setpoint_out(start + Duration::from_micros(i * 10));
        }
        // A setpoint without telemetry before it is not a sample.
        l.setpoint_out(t0 + Duration::from_secs(5));
        let (p50, p99, n) = l.percentiles_us().expect("samples");
        assert_eq!(n, 100);
        assert_eq!(p50, 510);
        assert_eq!(p99, 990);
    }
}
