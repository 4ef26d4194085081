# slung: one drone's onboard estimate of the load's pose.
# Frames: position and velocity in the NED world frame; q rotates the load's FRD body frame into NED.
# Covariances are the upper triangle, row-major, of a 6x6 matrix, as in MAVLink's ODOMETRY:
# pose_covariance over (x, y, z, roll, pitch, yaw) error, velocity_covariance over (vx, vy, vz, p, q, r).
uint64 timestamp
uint64 timestamp_sample
uint8 drone_id
uint8 SOURCE_NONE=0
uint8 SOURCE_FILTER=1
uint8 SOURCE_QUASI_STATIC=2
uint8 source
float32[3] position
float32[4] q
float32[3] velocity
float32[3] angular_velocity
float32[21] pose_covariance
float32[21] velocity_covariance
