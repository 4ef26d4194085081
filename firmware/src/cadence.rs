//! Periodic outputs that go out with steps taken anyway.
//!
//! Every wake of the daemon costs a context switch, which on a companion computer is most of
//! what a step costs. So an output due shortly after a step that happens anyway (telemetry
//! arrived) goes out with that step, up to half a period early: half, so that 30 Hz setpoints
//! mostly ride on 50 Hz odometry, and two outputs are never closer than half a period. The
//! deadline stays what the daemon wakes for when no such step comes, and the average rate stays
//! exact: the schedule advances by whole periods, not from the time of sending.

/// The schedule of one periodic output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence {
    period_us: u64,
    early_us: u64,
    /// 0: due at the next step, whenever that is.
    next_us: u64,
}

impl Cadence {
    /// Every `period_us` (at least 1), at most half a period early; the first is due at once.
    pub fn new(period_us: u64) -> Self {
        let period_us = period_us.max(1);
        Self {
            period_us,
            early_us: period_us / 2,
            next_us: 0,
        }
    }

    /// Every `1 / rate_hz` seconds (a rate of at least 1e-6 Hz).
    pub fn at_hz(rate_hz: f64) -> Self {
        Self::new((1e6 / rate_hz.max(1e-6)) as u64)
    }

    /// Whether the output goes out at a step at `now_us`; if it does, the schedule moves on.
    /// A late step sends one, not a burst of the ones missed.
    pub fn take(&mut self, now_us: u64) -> bool {
        if now_us.saturating_add(self.early_us) < self.next_us {
            return false;
        }
        self.next_us = if self.next_us == 0 || self.next_us + self.period_us <= now_us {
            now_us + self.period_us
        } else {
            self.next_us + self.period_us
        };
        true
    }

    /// Makes the next one due at the next step, and the schedule run on from there.
    pub fn restart(&mut self) {
        self.next_us = 0;
    }

    /// When to be stepped at the latest for the next one.
    pub fn deadline_us(&self) -> u64 {
        self.next_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_within_half_a_period_send_early_and_the_rate_stays_exact() {
        let mut c = Cadence::new(100_000);
        assert!(c.take(5_000), "the first is due at once");
        assert_eq!(c.deadline_us(), 105_000);
        // Telemetry steps every 20 ms: each output goes with the first one within 50 ms of due,
        // which is 40 ms before it (a quarter-period window would wait for the one 20 ms before).
        let mut sent: heapless::Vec<u64, 32> = heapless::Vec::new();
        for k in 1..=100u64 {
            let t = 5_000 + k * 20_000;
            if c.take(t) {
                sent.push(t).expect("room");
            }
        }
        assert_eq!(sent.len(), 20, "2 s of 10 Hz: {sent:?}");
        for (n, t) in sent.iter().enumerate() {
            let due = 105_000 + n as u64 * 100_000;
            assert!(*t <= due && due - t == 40_000, "sent at {t}, due {due}");
        }
    }

    #[test]
    fn a_late_step_sends_one_and_restarts_the_schedule_from_there() {
        let mut c = Cadence::new(100_000);
        assert!(c.take(0));
        assert!(!c.take(40_000), "60 ms early is too early");
        assert!(c.take(450_000), "long overdue");
        assert!(!c.take(451_000), "no burst");
        assert_eq!(c.deadline_us(), 550_000);
        c.restart();
        assert!(c.take(460_000), "restarted: due at once");
        assert_eq!(c.deadline_us(), 560_000);
    }
}
