# PX4 uORB topic OffboardControlMode: field list of px4_msgs v1.15.4 (PX4 v1.15.4, BSD-3-Clause).
# Comments are stripped; see PX4's msg/OffboardControlMode.msg for the per-field documentation.
uint64 timestamp
bool position
bool velocity
bool acceleration
bool attitude
bool body_rate
bool thrust_and_torque
bool direct_actuator
