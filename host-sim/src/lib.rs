//! host-sim: emulated PX4 autopilots and the physics world they fly in.
