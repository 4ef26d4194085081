//! Multi-rate scheduling within the fixed step: a loop or sensor that runs every N world steps.
//!
//! A countdown rather than `step % N`: the integer division per step showed in profiles of the
//! world step (several per drone), and a countdown never jumps phase when a counter wraps.

/// World steps of `dt_s` per period of a loop or sensor at `rate_hz`, nearest, at least one.
pub(crate) fn steps_per_period(rate_hz: f64, dt_s: f64) -> u64 {
    ((1.0 / (rate_hz * dt_s)).round() as u64).max(1)
}

/// Fires once every `period` calls of [`Every::tick`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Every {
    period: u64,
    left: u64,
}

impl Every {
    /// Fires on the first tick, then every `period` ticks (a controller loop running from the
    /// first step).
    pub(crate) fn from_first(period: u64) -> Self {
        Self {
            period: period.max(1),
            left: 0,
        }
    }

    /// Fires on tick `period`, then every `period` ticks (a sensor sampling at the end of each of
    /// its periods).
    pub(crate) fn after(period: u64) -> Self {
        let period = period.max(1);
        Self {
            period,
            left: period - 1,
        }
    }

    /// Fires after 2^64 - 1 ticks: at 1 kHz, in 585 million years.
    pub(crate) fn never() -> Self {
        Self {
            period: u64::MAX,
            left: u64::MAX,
        }
    }

    /// Whether it fires this tick.
    #[inline]
    pub(crate) fn tick(&mut self) -> bool {
        if self.left == 0 {
            self.left = self.period - 1;
            true
        } else {
            self.left -= 1;
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fired(mut e: Every, ticks: u64) -> Vec<u64> {
        (1..=ticks).filter(|_| e.tick()).collect()
    }

    #[test]
    fn from_first_fires_on_ticks_one_plus_multiples_of_the_period() {
        assert_eq!(fired(Every::from_first(4), 10), vec![1, 5, 9]);
        assert_eq!(fired(Every::from_first(1), 3), vec![1, 2, 3]);
    }

    #[test]
    fn after_fires_on_multiples_of_the_period_as_step_modulo_did() {
        assert_eq!(fired(Every::after(4), 10), vec![4, 8]);
        assert_eq!(fired(Every::after(0), 2), vec![1, 2]);
    }

    #[test]
    fn a_period_is_the_nearest_whole_number_of_steps() {
        assert_eq!(steps_per_period(250.0, 0.001), 4);
        assert_eq!(steps_per_period(30.0, 0.001), 33);
        assert_eq!(steps_per_period(400.0, 0.0025), 1);
        assert_eq!(steps_per_period(5000.0, 0.001), 1);
    }

    #[test]
    fn never_never_fires() {
        assert!(fired(Every::never(), 100).is_empty());
    }
}
