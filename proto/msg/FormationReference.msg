# slung: the desired load pose that the virtual structure follows (NED world, load FRD body).
uint64 timestamp
float32[3] position
float32[4] q
float32[3] velocity
float32[3] acceleration
float32 yawspeed
