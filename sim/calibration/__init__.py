"""Calibrating the simulator's tracking against real autopilots (docs/calibration.md).

`programme` is the standard setpoint stream (position steps, a velocity ramp, a circle), `recorder` flies
it on a real vehicle over pymavlink and writes a `trace`, and `replay` feeds a trace's setpoints through
the simulator's own setpoint decoding and point-mass dynamics with the flavour's tuning and reports the
RMS distance to the recorded track.
"""
