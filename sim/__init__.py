"""mavformation_sim: a multi-vehicle point-mass SITL speaking MAVLink like PX4 (or ArduPilot)."""
