"""What the flight learns about its vehicles before it arms them: frames, limits, position accuracy.

Each vehicle's LOCAL_NED frame is placed in the mission frame through the mission's geodetic anchor
(`bridge/origins.py`) and handed to the fleet, so everything above the bridge sees one frame; each
vehicle's kinematic limits are read and turned into the progress factor of the maneuver (`limits.py`)
and into the lag of its position controller, against which the follower loop is checked again
(`formation/tracking.py`). A vehicle whose origin stays unknown is not flown (LinkError before any
arming); a follower loop that would not decay on these vehicles is not flown either (AbortError).
The horizontal accuracy each vehicle states is the separation guard's allowance (`guard.py`).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavformation.bridge import Fleet
from mavformation.bridge.describe import accuracy_messages, position_accuracy
from mavformation.bridge.origins import Anchor, VehicleFrame, learn_frames
from mavformation.errors import StabilityError
from mavformation.formation.control import FormationController
from mavformation.formation.tracking import TRACKING_MARGIN, check_tracking, lag_tau_s
from mavformation.runtime.control_loop import AbortError
from mavformation.runtime.limits import RateLimit, VehicleLimits, progress_factor, read_limits

FloatArray = NDArray[np.float64]
ACCURACY_TIMEOUT_S = 3.0  # ground seconds per message: the streams already carry GPS_RAW_INT


@dataclass(frozen=True, slots=True)
class VehicleSetup:
    frames: tuple[VehicleFrame, ...]
    limits: tuple[VehicleLimits, ...]
    rate: RateLimit
    lag_tau_s: float  # the slowest position controller's first-order lag
    tracking_radius: float  # the follower loop's spectral radius through that lag
    accuracy_m: tuple[float, ...]  # each vehicle's stated horizontal accuracy (0: it states none)

    def describe(self) -> str:
        spread = np.ptp(np.stack([f.origin_ned_m[:2] for f in self.frames]), axis=0)
        r = self.rate
        return (f"vehicle frames from {sorted({f.source for f in self.frames})}, origins spread "
                f"{float(np.hypot(*spread)):.1f} m; progress x{r.factor:.2f} (peak demand "
                f"{r.required_speed_m_s:.2f} m/s, {r.required_accel_m_s2:.2f} m/s² within {r.margin:.0%} of "
                f"{r.speed_limit_m_s:.2f} m/s, {r.accel_limit_m_s2:.2f} m/s²); tracking lag τ = "
                f"{self.lag_tau_s:.2f} s, follower loop ρ = {self.tracking_radius:.3f}; position accuracy "
                f"up to {max(self.accuracy_m, default=0.0):.2f} m")

    def accuracy_array(self) -> FloatArray:
        return np.asarray(self.accuracy_m, dtype=np.float64)

    def origins_by_sysid(self, sysids: tuple[int, ...]) -> dict[int, FloatArray]:
        return {s: f.origin_ned_m for s, f in zip(sysids, self.frames, strict=True)}

    def as_dict(self, sysids: tuple[int, ...]) -> dict[str, Any]:
        return {
            "frames": [{"sysid": s, "source": f.source, "origin_ned_m": [round(float(v), 3) for v in
                                                                         f.origin_ned_m]}
                       for s, f in zip(sysids, self.frames, strict=True)],
            "limits": [{"sysid": s, **lim.as_dict()} for s, lim in zip(sysids, self.limits, strict=True)],
            "position_accuracy_m": [round(a, 3) for a in self.accuracy_m],
            "progress_limit": self.rate.as_dict(),
            "tracking": {"lag_tau_s": round(self.lag_tau_s, 3),
                         "spectral_radius": round(self.tracking_radius, 4), "margin": TRACKING_MARGIN},
        }


async def set_up_vehicles(fleet: Fleet, controller: FormationController, anchor: Anchor, *, timeout_s: float,
                          margin: float) -> VehicleSetup:
    """Learn and apply every vehicle's frame, read its limits, derive the maneuver's progress factor
    (within `margin` of the slowest vehicle's limits) and check the follower loop through their lag."""
    frames = await learn_frames(fleet, anchor, timeout_s)
    fleet.use_frames(np.stack([f.origin_ned_m for f in frames]))
    limits = await read_limits(fleet)
    tau = max(lag_tau_s(lim.flavour, lim.accel_m_s2, lim.jerk_m_s3) for lim in limits)
    try:
        rho = check_tracking(controller.graph, controller.control, tau)
    except StabilityError as exc:
        raise AbortError(f"not flying: {exc}") from exc
    accuracy = await read_accuracy(fleet)
    return VehicleSetup(tuple(frames), tuple(limits), progress_factor(controller.maneuver, limits, margin),
                        tau, rho, accuracy)


async def read_accuracy(fleet: Fleet) -> tuple[float, ...]:
    """Every vehicle's stated horizontal position accuracy in formation order (0 where it states none:
    preflight makes that a no-go, `--skip-preflight` flies it as exact)."""

    async def one(index: int) -> float:
        link = fleet.link(index)
        names = accuracy_messages(link.flavour.name if link.flavour is not None else "px4")
        got_messages = [await link.fetch_message(n, timeout_s=ACCURACY_TIMEOUT_S) for n in names]
        got = position_accuracy({n: m for n, m in zip(names, got_messages, strict=True) if m is not None})
        return 0.0 if got is None else got[0]

    return tuple(await asyncio.gather(*(one(i) for i in range(len(fleet)))))
