"""Replay a trace's setpoints through the simulator and measure how far it lands from the recorded track.

The same code the simulator runs: each recorded SET_POSITION_TARGET_LOCAL_NED goes through
`offboard.decode_setpoint` and `offboard.fly_setpoint` into a one-vehicle `PointMassFleet`, whose limits
and gains come from the flavour's calibrated `tuning` (``--dynamics calibrated``) of the parameters the
trace was recorded with. The sim starts from the first recorded state (position and velocity) and
steps in `PHYSICS_DT_S` steps, each setpoint taking effect at its recorded vehicle time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics import PHYSICS_DT_S, FloatArray, PointMassFleet
from ..flavour import FRAME_LOCAL_NED, flavour_named
from ..offboard import decode_setpoint, fly_setpoint
from ..wire import mavlink
from .programme import FIRST_STEP_NORTH_M, FIRST_STEP_S
from .trace import Trace

STEP_REACHED = 0.9  # the first step's rise time: when 90 % of its 6 m is covered


@dataclass(frozen=True, slots=True)
class Replay:
    """The simulated track at the recorded sample times and how it compares with the recorded one."""

    t_s: FloatArray
    recorded_ned_m: FloatArray
    simulated_ned_m: FloatArray

    @property
    def rms_m(self) -> float:
        """RMS 3-D distance between simulated and recorded positions over the programme (t >= 0)."""
        keep = self.t_s >= 0.0
        err = self.simulated_ned_m[keep] - self.recorded_ned_m[keep]
        return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))

    @property
    def peak_m(self) -> float:
        keep = self.t_s >= 0.0
        return float(np.max(np.linalg.norm(self.simulated_ned_m[keep] - self.recorded_ned_m[keep], axis=1)))

    def rise_time_s(self, simulated: bool) -> float:
        """Seconds from the first step (north) until 90 % of it is covered (recorded or simulated track)."""
        track = self.simulated_ned_m if simulated else self.recorded_ned_m
        start = track[np.searchsorted(self.t_s, FIRST_STEP_S), 0]
        after = (self.t_s >= FIRST_STEP_S) & (track[:, 0] - start >= STEP_REACHED * FIRST_STEP_NORTH_M)
        return float(self.t_s[np.argmax(after)] - FIRST_STEP_S) if after.any() else float("inf")


def _message(row: FloatArray) -> object:
    _, mask, x, y, z, vx, vy, vz = row
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, FRAME_LOCAL_NED, int(mask), x, y, z, vx, vy, vz, 0.0, 0.0, 0.0, 0.0, 0.0)


def replay(trace: Trace, overrides: dict[str, float] | None = None) -> Replay:
    """Fly the trace's setpoints in the sim with the trace's parameters (then `overrides`) set."""
    flavour = flavour_named(trace.flavour)
    params = flavour.new_params(1)
    for name, value in {**trace.params, **(overrides or {})}.items():
        params.set(name, value)
    tuning = flavour.tuning(params, "calibrated")
    states, setpoints = trace.states, trace.setpoints
    fleet = PointMassFleet(states[:1, 1:4], np.zeros(1))
    fleet.velocity_ned_m_s[0] = states[0, 4:7]
    fleet.armed[0] = True
    fleet.on_ground[0] = False
    t = float(states[0, 0])
    end = float(states[-1, 0])
    k = 0
    times, track = [], []
    while t <= end + PHYSICS_DT_S:
        # every setpoint sent by now, the latest one winning (as at the autopilot)
        while k < len(setpoints) and (setpoints[k, 0] <= t or k == 0):
            here = fleet.position_ned_m[0]
            sp = decode_setpoint(_message(setpoints[k]), flavour, float(fleet.yaw_rad[0]), here)
            if isinstance(sp, str):
                raise ValueError(f"setpoint at t = {setpoints[k, 0]:.3f} s refused by the sim: {sp}")
            fly_setpoint(fleet, 0, tuning, sp)
            k += 1
        fleet.step(PHYSICS_DT_S)
        t += PHYSICS_DT_S
        times.append(t)
        track.append(fleet.position_ned_m[0].copy())
    grid, path = np.array(times), np.array(track)
    simulated = np.column_stack([np.interp(states[:, 0], grid, path[:, axis]) for axis in range(3)])
    return Replay(states[:, 0], states[:, 1:4], simulated)
