# slung: estimated tension in each cable, in newtons; NaN where unknown.
uint64 timestamp
uint8 drone_id
uint8 MAX_CABLES=8
uint8 cable_count
float32[8] tension_n
bool[8] taut
