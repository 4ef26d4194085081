//! The failsafes of DESIGN.md §2, each with configurable times: autopilot link silent, peer
//! silent (Hold, then coordinated lowering and landing), estimator invalid (fall back to the
//! quasi-static estimate), battery low (coordinated landing); and the hardware kill switch.

use embedded_hal::digital::InputPin;

use crate::config::{CoreConfig, secs_to_us};
use crate::core::Outputs;
use crate::log::Event;
use crate::proto::msg::{BatteryStatus, LoadPoseEstimate};

/// Which failsafes are active now.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Alarms {
    pub autopilot_link_lost: bool,
    pub peer_lost: bool,
    /// Holding for a lost peer long enough: lower the load and land.
    pub peer_lost_land: bool,
    pub estimator_fallback: bool,
    pub battery_low: bool,
}

/// The failsafe monitors.
#[derive(Debug, Clone, PartialEq)]
pub struct Safety {
    estimator_timeout_us: u64,
    peer_lost_land_after_us: u64,
    battery_low_fraction: f32,
    battery_low_hold_us: u64,
    estimate: Option<LoadPoseEstimate>,
    estimate_rx_us: u64,
    fallback: bool,
    low_since_us: Option<u64>,
    battery_low: bool,
    peer_lost_since_us: Option<u64>,
}

/// Only the filter's own estimate counts: an estimator that publishes its quasi-static fallback
/// (or nothing) has no valid estimate, and the core's fallback and failsafe take over.
fn estimate_usable(e: &LoadPoseEstimate) -> bool {
    e.source == LoadPoseEstimate::SOURCE_FILTER && e.position.iter().chain(&e.q).all(|v| v.is_finite())
}

impl Safety {
    pub fn new(config: &CoreConfig) -> Self {
        let s = &config.safety;
        Self {
            estimator_timeout_us: secs_to_us(s.estimator_timeout_s),
            peer_lost_land_after_us: secs_to_us(s.peer_lost_land_after_s),
            battery_low_fraction: s.battery_low_fraction,
            battery_low_hold_us: secs_to_us(s.battery_low_hold_s),
            estimate: None,
            estimate_rx_us: 0,
            // Until a first estimate arrives, the quasi-static one is all there is.
            fallback: true,
            low_since_us: None,
            battery_low: false,
            peer_lost_since_us: None,
        }
    }

    pub fn handle_estimate(&mut self, now_us: u64, estimate: &LoadPoseEstimate) {
        if estimate_usable(estimate) {
            self.estimate = Some(*estimate);
            self.estimate_rx_us = now_us;
        }
    }

    /// PX4 reports `remaining` in [0, 1], or -1 when unknown.
    pub fn handle_battery(&mut self, now_us: u64, battery: &BatteryStatus, out: &mut Outputs) {
        let known = battery.remaining.is_finite() && battery.remaining >= 0.0;
        let low = (known && battery.remaining < self.battery_low_fraction)
            || battery.warning >= BatteryStatus::BATTERY_WARNING_CRITICAL
                && battery.warning <= BatteryStatus::BATTERY_WARNING_FAILED;
        if !low {
            self.low_since_us = None;
            return;
        }
        let since = *self.low_since_us.get_or_insert(now_us);
        // Latched: a battery that sagged below the threshold in flight does not recover.
        if !self.battery_low && now_us.saturating_sub(since) >= self.battery_low_hold_us {
            self.battery_low = true;
            out.event(Event::BatteryLow {
                remaining: battery.remaining,
            });
        }
    }

    /// The load estimate to use: the estimator's while valid and fresh, else `quasi_static`.
    pub fn load_estimate(&self, now_us: u64, quasi_static: LoadPoseEstimate) -> LoadPoseEstimate {
        match self.estimate {
            Some(e) if !self.fallback && now_us.saturating_sub(self.estimate_rx_us) <= self.estimator_timeout_us => e,
            _ => LoadPoseEstimate {
                source: LoadPoseEstimate::SOURCE_QUASI_STATIC,
                ..quasi_static
            },
        }
    }

    /// Updates the monitors; `holding_for_peer` is true while the drone is in Hold.
    pub fn poll(&mut self, now_us: u64, link_up: bool, peer_lost: bool, holding: bool, out: &mut Outputs) -> Alarms {
        let fresh = self.estimate.is_some() && now_us.saturating_sub(self.estimate_rx_us) <= self.estimator_timeout_us;
        if fresh == self.fallback {
            self.fallback = !fresh;
            out.event(if fresh {
                Event::EstimatorRestored
            } else {
                Event::EstimatorFallback
            });
        }
        self.peer_lost_since_us = match (peer_lost && holding, self.peer_lost_since_us) {
            (true, None) => Some(now_us),
            (true, since) => since,
            (false, _) => None,
        };
        Alarms {
            autopilot_link_lost: !link_up,
            peer_lost,
            peer_lost_land: self
                .peer_lost_since_us
                .is_some_and(|t| now_us.saturating_sub(t) >= self.peer_lost_land_after_us),
            estimator_fallback: self.fallback,
            battery_low: self.battery_low,
        }
    }
}

/// A hardware kill switch on a GPIO (embedded-hal 1.0).
#[derive(Debug)]
pub struct KillSwitch<P> {
    pin: P,
    active_low: bool,
}

impl<P: InputPin> KillSwitch<P> {
    pub fn new(pin: P, active_low: bool) -> Self {
        Self { pin, active_low }
    }

    /// Whether the switch is thrown. A pin that cannot be read counts as not thrown: a flaky
    /// GPIO must not drop the drone out of the sky (the RC kill switch on PX4 remains).
    pub fn engaged(&mut self) -> bool {
        let level = if self.active_low {
            self.pin.is_low()
        } else {
            self.pin.is_high()
        };
        level.unwrap_or(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn safety() -> Safety {
        Safety::new(&CoreConfig::default())
    }

    fn estimate(x: f32) -> LoadPoseEstimate {
        LoadPoseEstimate {
            source: LoadPoseEstimate::SOURCE_FILTER,
            position: [x, 0.0, -1.0],
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn stale_or_invalid_estimate_falls_back_to_quasi_static() {
        let mut s = safety();
        let mut out = Outputs::default();
        let qs = LoadPoseEstimate {
            position: [9.0, 9.0, 9.0],
            ..Default::default()
        };
        assert!(s.poll(0, true, false, false, &mut out).estimator_fallback);
        s.handle_estimate(100, &estimate(1.0));
        assert!(!s.poll(100, true, false, false, &mut out).estimator_fallback);
        assert_eq!(s.load_estimate(100, qs).position[0], 1.0);
        // A NaN estimate is not taken; after 0.5 s the fresh one is stale.
        s.handle_estimate(
            200_000,
            &LoadPoseEstimate {
                position: [f32::NAN; 3],
                ..estimate(2.0)
            },
        );
        // Nor is an estimator's own quasi-static fallback.
        s.handle_estimate(
            300_000,
            &LoadPoseEstimate {
                source: LoadPoseEstimate::SOURCE_QUASI_STATIC,
                ..estimate(3.0)
            },
        );
        assert!(s.poll(600_200, true, false, false, &mut out).estimator_fallback);
        let used = s.load_estimate(600_200, qs);
        assert_eq!(
            (used.source, used.position[0]),
            (LoadPoseEstimate::SOURCE_QUASI_STATIC, 9.0)
        );
        assert_eq!(
            out.events.as_slice(),
            &[Event::EstimatorRestored, Event::EstimatorFallback]
        );
    }

    #[test]
    fn battery_must_stay_low_for_the_hold_time() {
        let mut s = safety();
        let mut out = Outputs::default();
        let low = BatteryStatus {
            remaining: 0.1,
            ..Default::default()
        };
        let ok = BatteryStatus {
            remaining: 0.6,
            ..Default::default()
        };
        s.handle_battery(0, &low, &mut out);
        s.handle_battery(1_500_000, &ok, &mut out);
        s.handle_battery(2_000_000, &low, &mut out);
        assert!(!s.poll(3_900_000, true, false, false, &mut out).battery_low);
        s.handle_battery(4_000_000, &low, &mut out);
        assert!(s.poll(4_000_000, true, false, false, &mut out).battery_low);
        // Unknown (-1) is not low.
        let mut s = safety();
        s.handle_battery(
            0,
            &BatteryStatus {
                remaining: -1.0,
                ..Default::default()
            },
            &mut out,
        );
        s.handle_battery(
            5_000_000,
            &BatteryStatus {
                remaining: -1.0,
                ..Default::default()
            },
            &mut out,
        );
        assert!(!s.poll(5_000_000, true, false, false, &mut out).battery_low);
    }

    #[test]
    fn lost_peer_lands_only_after_holding_for_the_configured_time() {
        let mut s = safety();
        let mut out = Outputs::default();
        assert!(!s.poll(0, true, true, false, &mut out).peer_lost_land);
        assert!(!s.poll(1_000_000, true, true, true, &mut out).peer_lost_land);
        assert!(!s.poll(5_900_000, true, true, true, &mut out).peer_lost_land);
        assert!(s.poll(6_000_000, true, true, true, &mut out).peer_lost_land);
        assert!(!s.poll(6_100_000, true, false, true, &mut out).peer_lost_land);
    }

    struct Pin(Result<bool, ()>);

    #[derive(Debug)]
    struct PinError;

    impl embedded_hal::digital::Error for PinError {
        fn kind(&self) -> embedded_hal::digital::ErrorKind {
            embedded_hal::digital::ErrorKind::Other
        }
    }

    impl embedded_hal::digital::ErrorType for Pin {
        type Error = PinError;
    }

    impl InputPin for Pin {
        fn is_high(&mut self) -> Result<bool, PinError> {
            self.0.map_err(|_| PinError)
        }
        fn is_low(&mut self) -> Result<bool, PinError> {
            self.0.map(|h| !h).map_err(|_| PinError)
        }
    }

    #[test]
    fn kill_switch_reads_its_pin_and_ignores_read_errors() {
        assert!(KillSwitch::new(Pin(Ok(false)), true).engaged());
        assert!(!KillSwitch::new(Pin(Ok(true)), true).engaged());
        assert!(KillSwitch::new(Pin(Ok(true)), false).engaged());
        assert!(!KillSwitch::new(Pin(Err(())), false).engaged());
    }
}
