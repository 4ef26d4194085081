# PX4 uORB topic SensorCombined: field list of px4_msgs v1.15.4 (PX4 v1.15.4, BSD-3-Clause).
# Comments are stripped; see PX4's msg/SensorCombined.msg for the per-field documentation.
uint64 timestamp
int32 RELATIVE_TIMESTAMP_INVALID=2147483647
float32[3] gyro_rad
uint32 gyro_integral_dt
int32 accelerometer_timestamp_relative
float32[3] accelerometer_m_s2
uint32 accelerometer_integral_dt
uint8 CLIPPING_X=1
uint8 CLIPPING_Y=2
uint8 CLIPPING_Z=4
uint8 accelerometer_clipping
uint8 gyro_clipping
uint8 accel_calibration_count
uint8 gyro_calibration_count
