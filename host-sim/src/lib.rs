//! host-sim: emulated PX4 autopilots and the physics world they fly in.
//!
//! [`world`] is the physics: drones with motors and PX4's cascaded controller, one rigid load,
//! `taut` / `elastic` / `chain` cables, air, ground and sensors, at a fixed step. Start at
//! [`world::World`].
pub mod px4;
pub mod serve;
pub mod sitl;
pub mod world;
