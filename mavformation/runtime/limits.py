"""The kinematic limits each autopilot enforces, read at connect, and the progress rate that respects them.

A position controller clips what it is asked for: PX4 at MPC_XY_VEL_MAX and MPC_ACC_HOR (jerk
MPC_JERK_AUTO), ArduPilot's GUIDED at WPNAV_SPEED and WPNAV_ACCEL (cm/s, cm/s²; jerk PSC_JERK_XY). A
vehicle asked for more falls behind its target and the formation deforms — the outer vehicles of a
rotation or a squeeze are asked the most. So the progress along the tape is time-scaled by one factor
k ≤ 1: the references' speed scales with k and their acceleration with k², and k is the largest value
for which every vehicle's peak required speed and acceleration stay within `LIMIT_MARGIN` of the
slowest vehicle's limits (docs/algorithms.md, "Vehicle limits").
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass

import numpy as np

from mavformation.bridge import Fleet
from mavformation.errors import CommandError
from mavformation.formation.trajectory import Maneuver

LIMIT_MARGIN = 0.7  # fraction of the slowest vehicle's limits the maneuver may ask for
# what each flavour calls its limits, in the unit it stores them in (factor to SI), with the documented
# defaults used when a vehicle does not have the parameter
_PARAMS: dict[str, dict[str, tuple[str, float, float]]] = {
    "px4": {"speed_m_s": ("MPC_XY_VEL_MAX", 1.0, 12.0), "accel_m_s2": ("MPC_ACC_HOR", 1.0, 3.0),
            "jerk_m_s3": ("MPC_JERK_AUTO", 1.0, 4.0)},
    "ardupilot": {"speed_m_s": ("WPNAV_SPEED", 0.01, 500.0), "accel_m_s2": ("WPNAV_ACCEL", 0.01, 250.0),
                  "jerk_m_s3": ("PSC_JERK_XY", 1.0, 5.0)},
}


@dataclass(frozen=True, slots=True)
class VehicleLimits:
    """One vehicle's horizontal limits (SI) and where each came from ("MPC_XY_VEL_MAX" or "default ...")."""

    flavour: str
    speed_m_s: float
    accel_m_s2: float
    jerk_m_s3: float
    sources: tuple[str, ...]

    def as_dict(self) -> dict[str, object]:
        return {"flavour": self.flavour, "speed_m_s": self.speed_m_s, "accel_m_s2": self.accel_m_s2,
                "jerk_m_s3": self.jerk_m_s3, "sources": list(self.sources)}


async def read_limits(fleet: Fleet) -> list[VehicleLimits]:
    """Every vehicle's limits, in formation order (a parameter the vehicle lacks: its documented default)."""

    async def one(index: int) -> VehicleLimits:
        link = fleet.link(index)
        flavour = link.flavour.name if link.flavour is not None else "px4"
        values: dict[str, float] = {}
        sources: list[str] = []
        for key, (name, to_si, default) in _PARAMS.get(flavour, _PARAMS["px4"]).items():
            try:
                raw, source = (await link.get_param(name)).value, name
            except CommandError:
                raw, source = default, f"default {name}"
            values[key] = raw * to_si
            sources.append(f"{source} = {raw:g}")
        return VehicleLimits(flavour, sources=tuple(sources), **values)

    return list(await asyncio.gather(*(one(i) for i in range(len(fleet)))))


@dataclass(frozen=True, slots=True)
class RateLimit:
    """The progress factor k and why: the maneuver's peak per-vehicle demand against the limits."""

    factor: float
    required_speed_m_s: float
    required_accel_m_s2: float
    speed_limit_m_s: float
    accel_limit_m_s2: float
    margin: float

    def as_dict(self) -> dict[str, float]:
        return {name: round(getattr(self, name), 4) for name in
                ("factor", "required_speed_m_s", "required_accel_m_s2", "speed_limit_m_s",
                 "accel_limit_m_s2", "margin")}


def required_motion(maneuver: Maneuver) -> tuple[float, float]:
    """Peak speed and acceleration any one vehicle's nominal reference asks for (every station)."""
    speeds, accels = [], []
    for sigma in maneuver.sigma_m:
        step = maneuver.progress(float(np.interp(sigma, maneuver.sigma_m, maneuver.time_s)))
        ref = maneuver.reference(step.sigma_m, step.sigma_dot_m_s, step.sigma_ddot_m_s2)
        speeds.append(float(np.max(np.hypot(*ref.velocity_m_s.T))))
        accels.append(float(np.max(np.hypot(*ref.acceleration_m_s2.T))))
    return max(speeds), max(accels)


def progress_factor(maneuver: Maneuver, limits: list[VehicleLimits], margin: float = LIMIT_MARGIN
                    ) -> RateLimit:
    """k = min(1, m v_max / v_req, sqrt(m a_max / a_req)) over the slowest vehicle's limits."""
    speed, accel = required_motion(maneuver)
    v_lim = min(lim.speed_m_s for lim in limits)
    a_lim = min(lim.accel_m_s2 for lim in limits)
    k = 1.0
    if speed > 0.0:
        k = min(k, margin * v_lim / speed)
    if accel > 0.0:
        k = min(k, math.sqrt(margin * a_lim / accel))
    return RateLimit(factor=k, required_speed_m_s=speed, required_accel_m_s2=accel, speed_limit_m_s=v_lim,
                     accel_limit_m_s2=a_lim, margin=margin)
