# PX4 uORB topic VehicleOdometry: field list of px4_msgs v1.15.4 (PX4 v1.15.4, BSD-3-Clause).
# Comments are stripped; see PX4's msg/VehicleOdometry.msg for the per-field documentation.
# TOPICS vehicle_odometry vehicle_mocap_odometry vehicle_visual_odometry
# TOPICS estimator_odometry
# slung: the load's exact state in a simulated flight (`slung-hil fly --with-truth`).
# TOPICS load_groundtruth_odometry
uint64 timestamp
uint64 timestamp_sample
uint8 POSE_FRAME_UNKNOWN=0
uint8 POSE_FRAME_NED=1
uint8 POSE_FRAME_FRD=2
uint8 pose_frame
float32[3] position
float32[4] q
uint8 VELOCITY_FRAME_UNKNOWN=0
uint8 VELOCITY_FRAME_NED=1
uint8 VELOCITY_FRAME_FRD=2
uint8 VELOCITY_FRAME_BODY_FRD=3
uint8 velocity_frame
float32[3] velocity
float32[3] angular_velocity
float32[3] position_variance
float32[3] orientation_variance
float32[3] velocity_variance
uint8 reset_counter
int8 quality
