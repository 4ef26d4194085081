# PX4 uORB topic VehicleAttitude: field list of px4_msgs v1.15.4 (PX4 v1.15.4, BSD-3-Clause).
# Comments are stripped; see PX4's msg/VehicleAttitude.msg for the per-field documentation.
# TOPICS vehicle_attitude vehicle_attitude_groundtruth external_ins_attitude
# TOPICS estimator_attitude
uint64 timestamp
uint64 timestamp_sample
float32[4] q
float32[4] delta_q_reset
uint8 quat_reset_counter
