# PX4 uORB topic TrajectorySetpoint: field list of px4_msgs v1.15.4 (PX4 v1.15.4, BSD-3-Clause).
# Comments are stripped; see PX4's msg/TrajectorySetpoint.msg for the per-field documentation.
uint64 timestamp
float32[3] position
float32[3] velocity
float32[3] acceleration
float32[3] jerk
float32 yaw
float32 yawspeed
