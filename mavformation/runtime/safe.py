"""Leaving every vehicle safe, on every exit path of a flight, within a ground-time bound.

After a successful flight every vehicle is told to LAND (one that refuses is held instead); on any
abort every airborne vehicle is switched to HOLD (one that refuses is told to LAND). Hold setpoints keep
streaming on the flight's ticks while those commands are retried, so no vehicle loses its offboard signal
(and fires its own failsafe) while it is being talked to. Each command is bounded (`deadline_wall_s`)
and a vehicle nothing was heard from for `unreachable_after_wall_s` ground seconds is given up at once:
"unreachable, left to its own failsafe". The result is one clause per group of vehicles, e.g.
"sysids 1,2 HOLD; sysid 3 LAND; sysid 4 unreachable (left to its own failsafe: OFFBOARD when last heard)".
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mavformation.bridge import Fleet, FleetCommandError
from mavformation.errors import LinkError
from mavformation.frames import enu_to_ned
from mavformation.runtime.control_loop import positions
from mavformation.runtime.pacing import Pacing, stream_setpoints
from mavformation.state import LandedState

log = logging.getLogger(__name__)

CLOCK_STALL_WALL_S = 5.0  # a vehicle clock that did not move for this long on the ground clock is dead
DISARM_WAIT_S = 12.0  # vehicle seconds after touch-down for the autopilot's own auto-disarm


@dataclass(frozen=True, slots=True)
class SafeSettings:
    altitude_m: float
    deadline_wall_s: float  # per command to one vehicle
    unreachable_after_wall_s: float  # nothing heard this long: give that vehicle up
    wait_landed: bool
    land_timeout_s: float  # vehicle seconds to touch down after LAND
    land_timeout_wall_s: float  # ... and never longer than this on the ground clock


def names(fleet: Fleet, indices: Sequence[int]) -> str:
    """'all', 'sysid 3' or 'sysids 1,4' for formation indices."""
    ids = [str(fleet.sysids[i]) for i in indices]
    if len(ids) == len(fleet):
        return "all"
    return ("sysid " if len(ids) == 1 else "sysids ") + ",".join(ids)


class MakeSafe:
    """One make-safe pass over a fleet (see the module docstring)."""

    def __init__(self, fleet: Fleet, pacing: Pacing | None, settings: SafeSettings) -> None:
        self.fleet = fleet
        self.pacing = pacing
        self.settings = settings
        snapshot = fleet.snapshot()
        xy, _ = positions(snapshot)
        # hold where each vehicle is (NaN before its first position: nothing to hold, not streamed)
        self._hold_ned = enu_to_ned(xy, settings.altitude_m)
        self._streamable = bool(np.all(np.isfinite(self._hold_ned)))

    def _send_hold(self) -> None:
        zeros = np.zeros_like(self._hold_ned)
        self.fleet.send_targets(self._hold_ned, zeros, zeros)

    async def _streaming(self, work: Callable[[], Awaitable[None]]) -> None:
        """`work()` with hold setpoints streaming meanwhile; without them if the stream cannot run."""
        if self.pacing is None or not self._streamable:
            await work()
            return
        try:
            await stream_setpoints(self.pacing, self._send_hold, then=work)
        except FleetCommandError:
            raise  # the command's own failure, for the caller
        except LinkError as exc:  # the stream's clock died (the simulator is gone): commands only
            log.warning("make safe: no setpoint stream (%s)", exc)
            await work()

    async def _each(self, command: str, indices: list[int]) -> dict[int, Exception]:
        """HOLD or LAND on `indices`; the failures by index."""
        deadline, silent = self.settings.deadline_wall_s, self.settings.unreachable_after_wall_s

        async def work() -> None:
            if command == "hold":
                await self.fleet.hold(indices, deadline_s=deadline, silent_s=silent)
            else:
                await self.fleet.land(indices=indices, deadline_s=deadline, silent_s=silent)

        try:
            await self._streaming(work)
        except FleetCommandError as exc:
            log.warning("make safe: %s", exc)
            return dict(exc.failures)
        return {}

    async def hold(self) -> str:
        """HOLD everyone; LAND whoever refuses HOLD; the outcome clause."""
        chosen = list(range(len(self.fleet)))
        refused = await self._each("hold", chosen)
        unreachable = await self._each("land", sorted(refused)) if refused else {}
        holding = [i for i in chosen if i not in refused]
        landing = [i for i in refused if i not in unreachable]
        return self._clause([("HOLD", holding), ("LAND", landing)], sorted(unreachable))

    async def land(self) -> str:
        """LAND everyone (and wait for touch-down if asked); HOLD whoever refuses LAND."""
        chosen = list(range(len(self.fleet)))
        refused = await self._each("land", chosen)
        unreachable = await self._each("hold", sorted(refused)) if refused else {}
        landing = [i for i in chosen if i not in refused]
        holding = [i for i in refused if i not in unreachable]
        landed = await self._wait_landed(landing) if landing and self.settings.wait_landed else ""
        groups = [("HOLD", holding)] if landed else [("LAND", landing), ("HOLD", holding)]
        return self._clause(groups, sorted(unreachable), landed=landed)

    async def _wait_landed(self, indices: list[int]) -> str:
        """Wait (bounded) until `indices` are on the ground, then for their auto-disarm; who is not."""
        fleet = self.fleet

        def down(i: int) -> bool:
            link = fleet.link(i)
            return link.telemetry.landed_state is LandedState.ON_GROUND or not link.armed

        await self._wait_until(lambda: all(down(i) for i in indices), self.settings.land_timeout_s)
        up = [i for i in indices if not down(i)]
        if up:
            return f"{names(fleet, up)} still {fleet.link(up[0]).telemetry.landed_state.name} after LAND"
        # the summary's `armed` should read false once landed: PX4 disarms COM_DISARM_LAND (2 s) after
        # touch-down, ArduPilot DISARM_DELAY (10 s) after
        await self._wait_until(lambda: not any(fleet.link(i).armed for i in indices), DISARM_WAIT_S)
        armed = [i for i in indices if fleet.link(i).armed]
        landed = f"{names(fleet, indices)} landed" if len(indices) < len(fleet) else "all landed"
        return f"{landed} ({names(fleet, armed)} still armed)" if armed else landed

    async def _wait_until(self, done: Callable[[], bool], vehicle_s: float) -> None:
        """Poll `done` for `vehicle_s` of vehicle time, never longer than the landing's ground bound.
        The vehicles' clock itself is read, not converted at today's rate: on a loaded box a lockstep
        sim slows down during the wait, and a rate-based window then ended before the auto-disarm."""
        loop = asyncio.get_running_loop()
        wall_end = loop.time() + self.settings.land_timeout_wall_s
        start = last = self._vehicle_now()
        last_move = loop.time()
        while not done() and loop.time() < wall_end:
            now = self._vehicle_now()
            if start is not None and now is not None and now - start >= vehicle_s:
                return
            if now != last:
                last, last_move = now, loop.time()
            elif loop.time() - last_move > CLOCK_STALL_WALL_S:
                return  # the vehicles' clock stopped (a dead simulator): nothing more will happen
            await asyncio.sleep(0.05)

    def _vehicle_now(self) -> float | None:
        try:
            return self.fleet.vehicle_time_s()
        except ValueError:  # no vehicle has stamped a message: only the ground bound applies
            return None

    def _clause(self, groups: list[tuple[str, list[int]]], unreachable: list[int], *,
                landed: str = "") -> str:
        """'sysids 1,2 HOLD; sysid 3 LAND; ...' in the order given, then unreachable and disarmed ones."""
        fleet = self.fleet
        parts = [landed] if landed else []
        parts += [f"{names(fleet, indices)} {what}" for what, indices in groups if indices]
        if unreachable:
            modes = ", ".join(dict.fromkeys(fleet.link(i).mode.name for i in unreachable))
            parts.append(f"{names(fleet, unreachable)} unreachable (left to its own failsafe: "
                         f"{modes} when last heard)")
        disarmed = [i for i in range(len(fleet)) if not fleet.link(i).armed and i not in unreachable]
        if disarmed and not landed:
            parts.append(f"{names(fleet, disarmed)} disarmed")
        return "; ".join(parts)
