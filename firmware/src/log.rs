//! The logging shim: the core never prints; it records [`Event`]s in its outputs, and whoever
//! drives it forwards them to a [`Logger`]: `tracing` in the daemon, `defmt` on a
//! microcontroller (feature `defmt`), or nothing at all.

use crate::phase::Phase;

/// How much an event matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// Something the core did or noticed, worth a log line.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Event {
    /// The phase changed; `reason` is a `FlightPhase::REASON_*` constant.
    PhaseChanged {
        from: Phase,
        to: Phase,
        reason: u8,
    },
    /// The autopilot accepted a command (MAVLink command id).
    CommandAccepted {
        command: u32,
    },
    /// The autopilot answered a command with a result other than accepted (`VehicleCommandAck::VEHICLE_CMD_RESULT_*`).
    CommandRejected {
        command: u32,
        result: u8,
    },
    /// No ack after every retry.
    CommandTimedOut {
        command: u32,
        attempts: u8,
    },
    /// The command queue was full; the command was dropped.
    CommandDropped {
        command: u32,
    },
    /// The autopilot's clock went back: it rebooted.
    AutopilotRebooted,
    AutopilotLinkLost,
    AutopilotLinkRestored,
    /// The autopilot left OFFBOARD without being asked (RC mode switch or PX4 failsafe).
    ModeChangedExternally {
        nav_state: u8,
    },
    OffboardRestored,
    /// The first status after a link silence shows the autopilot out of OFFBOARD: its own
    /// offboard-loss failsafe, since our setpoints were not arriving. OFFBOARD is asked again.
    FailsafeModeAfterLinkLoss {
        nav_state: u8,
    },
    PeerLost {
        drone_id: u8,
    },
    PeerRestored {
        drone_id: u8,
    },
    /// A PeerStatus from a drone not in the formation.
    UnknownPeer {
        drone_id: u8,
    },
    /// Two drones closer or farther than the bounds; the load reference stopped.
    DistanceBounds {
        a: u8,
        b: u8,
        distance_m: f32,
    },
    /// A setpoint was raised to the minimum height.
    MinHeightClamped {
        z_m: f32,
    },
    /// The load estimate is invalid or stale: the quasi-static estimate is used.
    EstimatorFallback,
    EstimatorRestored,
    BatteryLow {
        remaining: f32,
    },
    /// A ground command that makes no sense in this phase.
    CommandIgnored {
        phase: Phase,
    },
}

impl Event {
    pub fn level(&self) -> Level {
        match self {
            Event::PhaseChanged { .. }
            | Event::CommandAccepted { .. }
            | Event::AutopilotLinkRestored
            | Event::OffboardRestored
            | Event::PeerRestored { .. }
            | Event::EstimatorRestored => Level::Info,
            Event::AutopilotRebooted | Event::AutopilotLinkLost | Event::CommandTimedOut { .. } => Level::Error,
            _ => Level::Warn,
        }
    }
}

/// Where events go.
pub trait Logger {
    fn log(&mut self, level: Level, event: &Event);
}

/// Drops every event: the default on targets without a log transport.
#[derive(Debug, Default, Clone, Copy)]
pub struct NullLogger;

impl Logger for NullLogger {
    fn log(&mut self, _level: Level, _event: &Event) {}
}

/// Logs through `defmt`'s global logger.
#[cfg(feature = "defmt")]
#[derive(Debug, Default, Clone, Copy)]
pub struct DefmtLogger;

#[cfg(feature = "defmt")]
impl Logger for DefmtLogger {
    fn log(&mut self, level: Level, event: &Event) {
        match level {
            Level::Info => defmt::info!("{}", event),
            Level::Warn => defmt::warn!("{}", event),
            Level::Error => defmt::error!("{}", event),
        }
    }
}

/// Hands every event to `logger`, with its level.
pub fn forward<'a>(events: impl IntoIterator<Item = &'a Event>, logger: &mut impl Logger) {
    for event in events {
        logger.log(event.level(), event);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Collect(heapless::Vec<(Level, Event), 4>);

    impl Logger for Collect {
        fn log(&mut self, level: Level, event: &Event) {
            let _ = self.0.push((level, *event));
        }
    }

    #[test]
    fn forward_passes_each_event_with_its_level() {
        let events = [Event::AutopilotRebooted, Event::OffboardRestored];
        let mut sink = Collect(heapless::Vec::new());
        forward(&events, &mut sink);
        assert_eq!(
            sink.0.as_slice(),
            &[(Level::Error, events[0]), (Level::Info, events[1])]
        );
        forward(&events, &mut NullLogger);
    }
}
