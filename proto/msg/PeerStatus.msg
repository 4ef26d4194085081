# slung: what a drone tells its peers, several times a second.
# sequence increases by one per message, so receivers drop duplicates and stale reorderings.
uint64 timestamp
uint8 drone_id
uint32 sequence
uint8 phase
uint16 READY_SETUP=1
uint16 READY_ARMED_OFFBOARD=2
uint16 READY_AT_HEIGHT=4
uint16 READY_TENSIONED=8
uint16 READY_MISSION_DONE=16
uint16 READY_LOAD_DOWN=32
uint16 READY_LANDED=64
uint16 READY_RESUME=128
uint16 ready_flags
uint8 HEALTH_AUTOPILOT_LINK=1
uint8 HEALTH_ESTIMATOR=2
uint8 HEALTH_BATTERY=4
uint8 HEALTH_CAMERA=8
uint8 HEALTH_OFFBOARD=16
uint8 HEALTH_ARMED=32
uint8 health_flags
float32[3] position
# The drone's attitude (w, x, y, z, FRD to NED): its autopilot's, or its yaw alone before that is known.
float32[4] q
float32[3] velocity
float32 battery_remaining
