//! What really happens in the world, for harnesses that score a flight: the load's and every
//! drone's true state, each autopilot's arming and navigation state, and the cable tensions.

use serde::Serialize;

use super::fleet::Fleet;
use crate::world::{RigidBody, World};

/// One body's true state (NED, FRD, q w-x-y-z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BodyTruth {
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    pub q_wxyz: [f64; 4],
}

impl BodyTruth {
    pub fn of(b: &RigidBody) -> Self {
        Self {
            position_ned_m: [b.pos_ned_m.x, b.pos_ned_m.y, b.pos_ned_m.z],
            velocity_ned_m_s: [b.vel_ned_m_s.x, b.vel_ned_m_s.y, b.vel_ned_m_s.z],
            q_wxyz: [b.att.w, b.att.i, b.att.j, b.att.k],
        }
    }
}

/// One drone and its autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DroneTruth {
    /// Vehicle id, 1-based (the MAVLink system id).
    pub vehicle: u8,
    #[serde(flatten)]
    pub body: BodyTruth,
    pub armed: bool,
    pub landed: bool,
    /// PX4's `vehicle_status.nav_state`.
    pub nav_state: u8,
    /// Tension of the cable at the load, N.
    pub cable_tension_n: f64,
    /// Whether fault injection has cut this vehicle's link.
    pub link_cut: bool,
}

/// The world at one instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Truth {
    /// Simulated time, µs: the autopilots' clock (their telemetry timestamps).
    pub time_us: u64,
    pub load: BodyTruth,
    pub drones: Vec<DroneTruth>,
}

/// What the world does not know of a drone: its autopilot's view.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AutopilotTruth {
    pub armed: bool,
    pub nav_state: u8,
    pub link_cut: bool,
}

impl Truth {
    pub fn of(fleet: &Fleet) -> Self {
        Self::of_world(fleet.world(), fleet.time_us(), |i| {
            let id = (i + 1) as u8;
            let (armed, nav_state) = fleet
                .vehicle(id)
                .map_or((false, 0), |v| (v.commander.armed(), v.commander.nav_state()));
            AutopilotTruth {
                armed,
                nav_state,
                link_cut: fleet.link_cut(id),
            }
        })
    }

    /// The world's bodies at `time_us`, with drone `i`'s autopilot state from `autopilot(i)`.
    pub fn of_world(world: &World, time_us: u64, autopilot: impl Fn(usize) -> AutopilotTruth) -> Self {
        let drones = (0..world.drone_count())
            .map(|i| {
                let a = autopilot(i);
                DroneTruth {
                    vehicle: (i + 1) as u8,
                    body: BodyTruth::of(world.drone(i)),
                    armed: a.armed,
                    landed: world.landed(i),
                    nav_state: a.nav_state,
                    cable_tension_n: world.cable_tension(i).load_end_n,
                    link_cut: a.link_cut,
                }
            })
            .collect();
        Self {
            time_us,
            load: BodyTruth::of(world.load()),
            drones,
        }
    }
}
