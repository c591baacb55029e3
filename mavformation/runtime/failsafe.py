"""Consistent failsafe timing: the ground's stale-vehicle window always closes before the vehicle's own.

A vehicle the ground stops hearing also stops hearing the ground (a dead radio, an outage both ways), so
two clocks run on the same silence: the ground's stale policy (hold the formation once a vehicle's
position is `hold_after_s` old, abort once it is `abort_after_s` old) and the vehicle's failsafes that
fire on missing setpoints or GCS heartbeats. For "an outage shorter than the window resumes, a longer
one is a controlled abort" to hold, every such vehicle timeout must be longer than the window:

- PX4: COM_OF_LOSS_T (offboard setpoints lost; its action COM_OBL_RC_ACT leaves OFFBOARD for good), and
  COM_DL_LOSS_T when NAV_DLL_ACT enables the data-link-loss failsafe.
- ArduPilot: FS_GCS_TIMEOUT when FS_GCS_ENABLE is on. GUIDED's GUID_TIMEOUT only stops a velocity or
  acceleration command and holds the last position target, still in GUIDED: the flight resumes through
  it, so it is not a limit.

`configure_failsafes` sets COM_OF_LOSS_T when asked (`offboard_loss_timeout_s`: what `fly` does for its
built-in simulator, `window + FAILSAFE_MARGIN_S`) or reads it, reads the others, and derives the window
`abort_after_s = min(stale_abort_s, shortest vehicle timeout - FAILSAFE_MARGIN_S)`. The margin covers
the ground's tick granularity and link delays between "the ground decided" and "the vehicle's timer
expired". A vehicle whose parameters cannot be read or set, or whose timeout leaves no usable window,
is a `CommandError`: the flight does not enter OFFBOARD with unknown failsafe timing.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping
from dataclasses import dataclass

from mavformation.bridge import Fleet, VehicleLink
from mavformation.errors import CommandError

FAILSAFE_MARGIN_S = 0.5  # vehicle s from the ground's abort to the earliest vehicle failsafe
MIN_WINDOW_S = 0.3  # a shorter abort window would abort on ordinary packet loss (25 Hz positions)


@dataclass(frozen=True, slots=True)
class FailsafeTiming:
    """The stale policy's thresholds (vehicle seconds of position age) and the limit they respect."""

    hold_after_s: float
    abort_after_s: float
    vehicle_timeout_s: float | None  # the shortest vehicle failsafe timeout on a lost link (None: none)
    limited_by: str  # e.g. "COM_OF_LOSS_T 5.5 s (set) on sysid 1", or "the configured window"

    def describe(self) -> str:
        return (f"stale hold after {self.hold_after_s:g} s, abort after {self.abort_after_s:g} s "
                f"({self.limited_by})")

    def as_dict(self) -> dict[str, object]:
        return {"hold_after_s": self.hold_after_s, "abort_after_s": self.abort_after_s,
                "vehicle_timeout_s": self.vehicle_timeout_s, "limited_by": self.limited_by,
                "margin_s": FAILSAFE_MARGIN_S}


def simulator_offboard_loss_timeout_s(stale_abort_s: float) -> float:
    """The COM_OF_LOSS_T fly sets on its built-in simulator: just above the stale window."""
    return stale_abort_s + FAILSAFE_MARGIN_S


# the parameters behind each flavour's lost-link failsafes (read by fly and checked by preflight), and
# the switch without which a timeout is not read (a vehicle need not even have it)
LOST_LINK_PARAMS: dict[str, tuple[str, ...]] = {
    "px4": ("COM_OF_LOSS_T", "NAV_DLL_ACT", "COM_DL_LOSS_T"),
    "ardupilot": ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT"),
}
ENABLED_BY = {"COM_DL_LOSS_T": "NAV_DLL_ACT", "FS_GCS_TIMEOUT": "FS_GCS_ENABLE"}


def lost_link_limits(flavour: str, params: Mapping[str, float], *, offboard_loss_set: bool = False
                     ) -> list[tuple[float, str]]:
    """(timeout s, "PARAM") of every failsafe that fires on a lost link, from LOST_LINK_PARAMS' values."""
    limits: list[tuple[float, str]] = []
    if flavour == "px4":
        name = "COM_OF_LOSS_T (set)" if offboard_loss_set else "COM_OF_LOSS_T"
        limits.append((params["COM_OF_LOSS_T"], name))
        if params["NAV_DLL_ACT"] != 0:
            limits.append((params["COM_DL_LOSS_T"], "COM_DL_LOSS_T"))
    elif flavour == "ardupilot" and params["FS_GCS_ENABLE"] != 0:
        limits.append((params["FS_GCS_TIMEOUT"], "FS_GCS_TIMEOUT"))
    return limits


def fit_window(shortest: tuple[float, str] | None, stale_abort_s: float) -> tuple[float, str]:
    """The abort window under the shortest vehicle timeout (value, "PARAM v s on sysid s"), and what
    limits it; CommandError when no usable window is left."""
    if shortest is None:
        return stale_abort_s, "the configured window; no vehicle failsafe on a lost link"
    abort_after = min(stale_abort_s, shortest[0] - FAILSAFE_MARGIN_S)
    if abort_after < MIN_WINDOW_S:
        raise CommandError(f"{shortest[1]} leaves no stale window: the ground must abort "
                           f"{FAILSAFE_MARGIN_S:g} s before it and needs at least {MIN_WINDOW_S:g} s; "
                           f"raise it (fly --offboard-loss-timeout)")
    return abort_after, shortest[1]


async def _vehicle_limits(link: VehicleLink, offboard_loss_timeout_s: float | None
                          ) -> list[tuple[float, str]]:
    """(timeout s, "PARAM (set|read)") for every failsafe of this vehicle that fires on a lost link."""
    flavour = link.flavour.name if link.flavour is not None else "unknown"
    values: dict[str, float] = {}
    for name in LOST_LINK_PARAMS.get(flavour, ()):
        if name in ENABLED_BY and values[ENABLED_BY[name]] == 0:
            continue
        if name == "COM_OF_LOSS_T" and offboard_loss_timeout_s is not None:
            values[name] = (await link.set_param(name, offboard_loss_timeout_s)).value
        else:
            values[name] = (await link.get_param(name)).value
    return lost_link_limits(flavour, values, offboard_loss_set=offboard_loss_timeout_s is not None)


async def configure_failsafes(fleet: Fleet, *, stale_after_s: float, stale_abort_s: float,
                              offboard_loss_timeout_s: float | None) -> FailsafeTiming:
    """Set / read every vehicle's lost-link failsafe timeouts and derive the stale window from them."""
    results = await asyncio.gather(*(_vehicle_limits(fleet.link(i), offboard_loss_timeout_s)
                                     for i in range(len(fleet))), return_exceptions=True)
    shortest: tuple[float, str] | None = None
    for i, result in enumerate(results):
        sysid = fleet.sysids[i]
        if isinstance(result, BaseException):
            if not isinstance(result, Exception):
                raise result
            raise CommandError(f"sysid {sysid}: failsafe parameters: {result}")
        for value, name in result:
            if shortest is None or value < shortest[0]:
                shortest = (value, f"{name} {value:g} s on sysid {sysid}")
    abort_after, limited_by = fit_window(shortest, stale_abort_s)
    return FailsafeTiming(hold_after_s=min(stale_after_s, abort_after / 2.0), abort_after_s=abort_after,
                          vehicle_timeout_s=None if shortest is None else shortest[0], limited_by=limited_by)
