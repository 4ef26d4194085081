//! Visual load pose measurement (thesis Sec. 4.2): a pinhole camera on each drone, IPPE-square
//! on the four marker corners, the prior-based choice between its two solutions, and the
//! composition into a load pose in NED.
//!
//! Everything is f64: IPPE must agree with OpenCV (double precision) to 1e-6, and the Pi has
//! hardware doubles (so does the Pixhawk 6X's Cortex-M7 when built for it).

// Re-exported so callers (and cross-crate tests) name the same nalgebra types.
pub use nalgebra;

pub mod ambiguity;
pub mod camera;
pub mod ippe;
pub mod measurement;

pub use ambiguity::{AmbiguityConfig, Choice, ChoiceBasis, choose_solution};
pub use camera::{Camera, CameraMount, Intrinsics};
pub use ippe::{IppeError, MarkerPose, ippe_square, marker_corners};
pub use measurement::{
    DronePose, LoadPoseMeasurement, MarkerMount, MeasurementNoise, expected_cam_from_marker, load_pose_from_marker,
};
