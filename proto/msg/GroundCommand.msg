# slung: an operator's command from the ground station to one drone or all of them.
# Published by the ground station on <key_prefix>/gcs/ground_command; the order of the commands is
# that of slung_firmware::GroundCommand.
# TOPICS ground_command
uint64 timestamp
uint8 target_drone
uint8 COMMAND_START=1
uint8 COMMAND_MISSION=2
uint8 COMMAND_STOP_MISSION=3
uint8 COMMAND_LAND=4
uint8 COMMAND_HOLD=5
uint8 COMMAND_RESUME=6
uint8 COMMAND_KILL=7
uint8 command
