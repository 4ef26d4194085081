//! Message streams at PX4's Onboard-mode rates, changed by MAV_CMD_SET_MESSAGE_INTERVAL.

/// Message ids the emulator can send, with PX4's Onboard-mode default rate (Hz, 0 = off).
pub const STREAMS: [(u32, f32); 11] = [
    (0, 1.0),    // HEARTBEAT
    (1, 5.0),    // SYS_STATUS
    (2, 1.0),    // SYSTEM_TIME
    (30, 100.0), // ATTITUDE
    (31, 50.0),  // ATTITUDE_QUATERNION
    (32, 30.0),  // LOCAL_POSITION_NED
    (105, 50.0), // HIGHRES_IMU
    (111, 10.0), // TIMESYNC
    (147, 0.5),  // BATTERY_STATUS
    (245, 5.0),  // EXTENDED_SYS_STATE
    (331, 30.0), // ODOMETRY
];

/// Messages sent only on request (REQUEST_MESSAGE), besides the streams.
pub const ON_REQUEST: [u32; 2] = [
    148, // AUTOPILOT_VERSION
    242, // HOME_POSITION
];

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    default_interval_us: Option<u64>,
    interval_us: Option<u64>,
    next_us: u64,
}

fn interval_of(rate_hz: f32) -> Option<u64> {
    (rate_hz > 0.0).then(|| (1e6 / f64::from(rate_hz)).round() as u64)
}

/// The stream schedule of one vehicle.
#[derive(Debug, Clone)]
pub struct Streams {
    streams: Vec<Stream>,
}

impl Default for Streams {
    fn default() -> Self {
        Self::onboard()
    }
}

impl Streams {
    pub fn onboard() -> Self {
        Self {
            streams: STREAMS
                .iter()
                .map(|&(id, hz)| Stream {
                    id,
                    default_interval_us: interval_of(hz),
                    interval_us: interval_of(hz),
                    next_us: 0,
                })
                .collect(),
        }
    }

    pub fn is_streamable(id: u32) -> bool {
        STREAMS.iter().any(|(s, _)| *s == id)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: `interval_us` -1 stops, 0 restores the default, >0 sets.
    /// Returns false if the message cannot be streamed.
    pub fn set_interval(&mut self, id: u32, interval_us: f32, now_us: u64) -> bool {
        let Some(s) = self.streams.iter_mut().find(|s| s.id == id) else {
            return false;
        };
        s.interval_us = if interval_us < -0.5 {
            None
        } else if interval_us < 0.5 {
            s.default_interval_us
        } else {
            Some(interval_us as u64)
        };
        s.next_us = now_us;
        true
    }

    /// MAV_CMD_GET_MESSAGE_INTERVAL's answer: interval in us, -1 if off, `None` if unknown.
    pub fn interval_us(&self, id: u32) -> Option<i32> {
        let s = self.streams.iter().find(|s| s.id == id)?;
        Some(s.interval_us.map_or(-1, |v| i32::try_from(v).unwrap_or(i32::MAX)))
    }

    /// Calls `send` with each message id due at `now_us`, and schedules its next time. A stream
    /// that fell behind (slow ticks) resynchronises instead of bursting.
    pub fn due(&mut self, now_us: u64, mut send: impl FnMut(u32)) {
        for s in &mut self.streams {
            let Some(interval) = s.interval_us else {
                continue;
            };
            if now_us >= s.next_us {
                send(s.id);
                s.next_us += interval;
                if s.next_us <= now_us {
                    s.next_us = now_us + interval;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(streams: &mut Streams, id: u32, seconds: u64, tick_us: u64) -> usize {
        let mut n = 0;
        let mut t = 0;
        while t < seconds * 1_000_000 {
            streams.due(t, |m| n += usize::from(m == id));
            t += tick_us;
        }
        n
    }

    #[test]
    fn default_rates_are_px4_onboard_rates() {
        let mut s = Streams::onboard();
        assert_eq!(count(&mut s, 31, 10, 4000), 500);
        let mut s = Streams::onboard();
        assert_eq!(count(&mut s, 0, 10, 4000), 10);
        let mut s = Streams::onboard();
        assert_eq!(count(&mut s, 147, 10, 4000), 5);
    }

    #[test]
    fn set_message_interval_changes_stops_and_restores() {
        let mut s = Streams::onboard();
        assert!(s.set_interval(32, 100_000.0, 0));
        assert_eq!(count(&mut s, 32, 10, 4000), 100);
        assert!(s.set_interval(32, -1.0, 0));
        assert_eq!(s.interval_us(32), Some(-1));
        assert!(s.set_interval(32, 0.0, 0));
        assert_eq!(s.interval_us(32), Some(33_333));
        assert!(!s.set_interval(9999, 0.0, 0));
    }
}
