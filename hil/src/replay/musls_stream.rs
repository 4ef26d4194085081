//! A musls log as the proto messages a slung drone would have exchanged.
//!
//! - `formation_reference`: the load's desired pose;
//! - `load_pose_estimate` (source QUASI_STATIC): the logger's quasi-static estimate;
//! - `vehicle_mocap_odometry`: motion-capture truth, instance 0 the load, instance 1 + i drone i;
//! - `vehicle_odometry` instance i: drone i's pose (its EKF fuses the same motion capture);
//! - `trajectory_setpoint` instance i: drone i's desired position and yaw.

use nalgebra::UnitQuaternion;
use slung_proto::AnyMessage;
use slung_proto::msg::{FormationReference, LoadPoseEstimate, TrajectorySetpoint, VehicleOdometry};

use super::stream::StreamMessage;
use crate::logs::musls::{MuslsLog, Pose, Sample};

fn quaternion(q: &UnitQuaternion<f64>) -> [f32; 4] {
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

fn position(p: &Pose) -> [f32; 3] {
    [p.pos_ned_m.x as f32, p.pos_ned_m.y as f32, p.pos_ned_m.z as f32]
}

fn odometry(timestamp: u64, pose: &Pose) -> VehicleOdometry {
    VehicleOdometry {
        timestamp,
        timestamp_sample: timestamp,
        pose_frame: VehicleOdometry::POSE_FRAME_NED,
        position: position(pose),
        q: quaternion(&pose.att),
        velocity_frame: VehicleOdometry::VELOCITY_FRAME_UNKNOWN,
        velocity: [f32::NAN; 3],
        angular_velocity: [f32::NAN; 3],
        position_variance: [f32::NAN; 3],
        orientation_variance: [f32::NAN; 3],
        velocity_variance: [f32::NAN; 3],
        ..VehicleOdometry::default()
    }
}

fn messages_of(sample: &Sample) -> impl Iterator<Item = StreamMessage> + '_ {
    let t = (sample.t_s * 1e6).round() as u64;
    let at = move |topic, multi_id, message: AnyMessage| StreamMessage {
        timestamp_us: t,
        topic,
        multi_id,
        message,
    };
    let load = [
        at(
            "formation_reference",
            0,
            FormationReference {
                timestamp: t,
                position: position(&sample.load_desired),
                q: quaternion(&sample.load_desired.att),
                velocity: [f32::NAN; 3],
                acceleration: [f32::NAN; 3],
                yawspeed: f32::NAN,
            }
            .into(),
        ),
        at(
            "load_pose_estimate",
            0,
            LoadPoseEstimate {
                timestamp: t,
                timestamp_sample: t,
                source: LoadPoseEstimate::SOURCE_QUASI_STATIC,
                position: position(&sample.load_quasi_static),
                q: quaternion(&sample.load_quasi_static.att),
                velocity: [f32::NAN; 3],
                angular_velocity: [f32::NAN; 3],
                pose_covariance: [f32::NAN; 21],
                velocity_covariance: [f32::NAN; 21],
                ..LoadPoseEstimate::default()
            }
            .into(),
        ),
        at("vehicle_mocap_odometry", 0, odometry(t, &sample.load_truth).into()),
    ];
    let drones = (0..sample.drone_truth.len()).flat_map(move |i| {
        let truth = &sample.drone_truth[i];
        let desired = &sample.drone_desired[i];
        let (_, _, yaw) = desired.att.euler_angles();
        let setpoint = TrajectorySetpoint {
            timestamp: t,
            position: position(desired),
            velocity: [f32::NAN; 3],
            acceleration: [f32::NAN; 3],
            jerk: [f32::NAN; 3],
            yaw: yaw as f32,
            yawspeed: f32::NAN,
        };
        let id = i as u8;
        [
            at("vehicle_mocap_odometry", id + 1, odometry(t, truth).into()),
            at("vehicle_odometry", id, odometry(t, truth).into()),
            at("trajectory_setpoint", id, setpoint.into()),
        ]
    });
    load.into_iter().chain(drones)
}

/// The whole log as a stream, in time order (the log is; the reader refuses time going back).
pub fn stream(log: &MuslsLog) -> Vec<StreamMessage> {
    log.samples.iter().flat_map(messages_of).collect()
}
