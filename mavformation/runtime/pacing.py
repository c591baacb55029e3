"""How the flight's fixed-rate ticks follow the vehicles' clock, and setpoint streams outside the loop.

`Pacing` is the seam between a tick loop and the vehicles' time:

- `LockstepPacing` (the built-in simulator, `lockstep.py`): `done(t)` grants the sim `t + period`, so
  vehicle time leads the last finished tick by at most one period; `until(t)` waits for the sim's
  confirmation. Ticks then fall exactly on `t0 + k·period` of vehicle time, whatever the load: a late
  ground makes the vehicles wait, never fly on without setpoints. A simulator that stops confirming for
  `stall_wall_s` ground seconds is a `LinkError` (it died or hangs), never a silent wait.
- `FreePacing` (external vehicles, real time): `until(t)` sleeps until the telemetry-extrapolated clock
  reaches `t`, but at most 1.5 nominal periods of ground time, so the setpoint stream never stops even
  when the clock estimate does (PX4 would leave OFFBOARD after COM_OF_LOSS_T without setpoints).

`stream_setpoints` keeps a hold-setpoint stream on those ticks while something else runs: before
OFFBOARD (the stream-first rule: `prime_s` of setpoints, then the mode request while still streaming)
and while the vehicles are switched out of OFFBOARD at the end, so that no vehicle sees its offboard
signal stop while a command to it is still being retried.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Awaitable, Callable, Iterator
from typing import Any, Protocol, TypeVar

from mavformation.bridge import Fleet
from mavformation.errors import LinkError
from mavformation.runtime.lockstep import Lockstep, LockstepClosedError

T = TypeVar("T")


class Pacing(Protocol):
    """Tick timing on the vehicles' clock (see the module docstring)."""

    period_s: float

    def now(self) -> float:
        """The vehicles' clock, vehicle seconds."""
        ...

    async def until(self, t_s: float) -> None:
        """Return once the vehicles' clock reached `t_s` (FreePacing: or a bounded ground wait passed)."""
        ...

    def done(self, t_s: float) -> None:
        """The tick at vehicle time `t_s` is finished (its setpoints are out)."""
        ...

    def ticking(self) -> contextlib.AbstractContextManager[object]:
        """While inside, the caller's ticks (`done`) are what lets vehicle time advance."""
        ...


class FreePacing:
    """Vehicles on their own clock (real ones, or a free-running simulator)."""

    def __init__(self, fleet: Fleet, period_s: float,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.fleet = fleet
        self.period_s = period_s
        self._wall_clock = wall_clock

    def now(self) -> float:
        return self.fleet.vehicle_time_s()

    async def until(self, t_s: float) -> None:
        rate = max(self.fleet.vehicle_clock_rate(), 1e-3)
        wall_limit = self._wall_clock() + 1.5 * self.period_s / max(rate, 1.0)
        while (left := t_s - self.fleet.vehicle_time_s()) > 0.0:
            wall_left = wall_limit - self._wall_clock()
            if wall_left <= 0.0:
                return
            await asyncio.sleep(min(left / rate, wall_left))

    def done(self, t_s: float) -> None:
        return None

    def ticking(self) -> contextlib.AbstractContextManager[object]:
        return contextlib.nullcontext()


class LockstepPacing:
    """The built-in simulator in lockstep: it runs exactly as far as the finished ticks allow."""

    def __init__(self, fleet: Fleet, lockstep: Lockstep, *, stall_wall_s: float) -> None:
        self.fleet = fleet
        self.lockstep = lockstep
        self.period_s = lockstep.period_s
        self.stall_wall_s = stall_wall_s

    def now(self) -> float:
        return self.fleet.vehicle_time_s()

    async def until(self, t_s: float) -> None:
        try:
            reached = await self.lockstep.wait_reached(t_s, self.stall_wall_s)
        except LockstepClosedError:
            stopped = self.lockstep.reached_s
            raise LinkError(f"the simulator exited (its clock stopped at {stopped:.2f} s)") from None
        if not reached:
            raise LinkError(f"the simulator's clock stopped at {self.lockstep.reached_s:.2f} s: no progress "
                            f"for {self.stall_wall_s:g} s of ground time (waiting for {t_s:.2f} s)")

    def done(self, t_s: float) -> None:
        self.lockstep.grant(t_s + self.period_s)

    @contextlib.contextmanager
    def ticking(self) -> Iterator[object]:
        with self.lockstep.manual():
            yield self


async def stream_setpoints(pacing: Pacing, send: Callable[[], object], *, prime_s: float = 0.0,
                           then: Callable[[], Awaitable[T]] | None = None) -> T | None:
    """Call `send()` on every tick: `prime_s` vehicle seconds first, then until `then()` completes.

    Returns `then()`'s result (None without one); its exception, or a pacing error, ends the stream.
    """
    with pacing.ticking():
        t = pacing.now()
        start_at = t + prime_s
        task: asyncio.Future[T] | None = None
        try:
            while True:
                send()
                pacing.done(t)
                if task is None and pacing.now() >= start_at:
                    if then is None:
                        return None
                    task = asyncio.ensure_future(then())
                t += pacing.period_s
                tick = asyncio.ensure_future(pacing.until(t))
                waiting: set[asyncio.Future[Any]] = {tick} if task is None else {tick, task}
                await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
                if task is not None and task.done():
                    tick.cancel()
                    with contextlib.suppress(asyncio.CancelledError, LinkError):
                        await tick
                    return task.result()
                tick.result()  # a stalled or vanished simulator ends the stream
                t = max(t, pacing.now())  # FreePacing: a clock that jumped ahead is not caught up in a burst
        finally:
            if task is not None and not task.done():
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
