# PX4 uORB topic VehicleThrustSetpoint: field list of px4_msgs v1.15.4 (PX4 v1.15.4, BSD-3-Clause).
# Comments are stripped; see PX4's msg/VehicleThrustSetpoint.msg for the per-field documentation.
# TOPICS vehicle_thrust_setpoint
uint64 timestamp
uint64 timestamp_sample
float32[3] xyz
