"""The ground's end of the built-in simulator's pacing channel (`mavformation-sim --lockstep`).

The simulator never runs past the latest *grant* ("you may run to sim time T", a line on its stdin) and
reports every stop (`{"event": "at", "sim_time_s": T}` on its stdout). `Lockstep` holds both ends of
that conversation for one simulator process:

- `time_s()` is the simulator's confirmed clock: the vehicles' clock exactly (the sim stamps
  time_boot_ms with it), never an extrapolation, so the ground never believes the vehicles are further
  than the sim is allowed to run. `Fleet.use_clock(lockstep.time_s)` makes it the flight's clock.
- Auto pacing (the default): whenever the sim stops at a grant, the next one (`+ period_s`) is sent at
  once from the reader — so the sim runs at its speed-up exactly while the ground's event loop is alive,
  and a starved or frozen ground process stops the vehicles' clock instead of letting them fly blind.
- `manual()`: a tick loop (the control loop, a setpoint stream) takes over: it calls `grant(t + period)`
  after each finished tick at vehicle time t, so vehicle time leads the last finished tick by at most
  one period, and `wait_reached(t)` to sleep until the sim got there.

`LockstepStats` is what the summary reports: grants, how long the ground waited for the sim, and the
achieved speed-up next to the requested one. Nothing here speaks MAVLink: real vehicles never see it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

log = logging.getLogger(__name__)
_WAIT_TURN_S = 0.1  # a stall wait looks again this often (ground seconds)


@dataclass(frozen=True, slots=True)
class LockstepStats:
    """For summary.json: grants sent, sim stops seen, ground seconds spent waiting for the sim."""

    period_s: float
    grants: int
    stops: int
    ground_wait_s: float
    reached_s: float | None

    def as_dict(self) -> dict[str, object]:
        return {"period_s": self.period_s, "grants": self.grants, "stops": self.stops,
                "ground_wait_s": round(self.ground_wait_s, 3),
                "reached_s": None if self.reached_s is None else round(self.reached_s, 3)}


class LockstepClosedError(ConnectionError):
    """The simulator's pacing channel closed (the process exited)."""


class Lockstep:
    """Grants to and stops from one simulator; `send(T)` writes one grant line (set by `SimProcess`)."""

    def __init__(self, send: Callable[[float], None], period_s: float,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        if not period_s > 0.0:
            raise ValueError(f"Lockstep: period_s must be > 0 (got {period_s!r})")
        self._send = send
        self.period_s = period_s
        self._wall_clock = wall_clock
        self.reached_s = math.nan  # the sim's last reported stop
        self.granted_s = -math.inf
        self.closed = False
        self._auto = True
        self._waiters: list[tuple[float, asyncio.Future[None]]] = []
        self._grants = 0
        self._stops = 0
        self._wait_s = 0.0

    # ------------------------------------------------------------------ the simulator's side
    def on_stop(self, sim_time_s: float) -> None:
        """The sim stopped at `sim_time_s` (its `at` line): wake the waiters; auto pacing grants on."""
        self._stops += 1
        if math.isnan(self.reached_s) or sim_time_s > self.reached_s:
            self.reached_s = sim_time_s
        for entry in [w for w in self._waiters if w[0] <= self.reached_s]:
            self._waiters.remove(entry)
            if not entry[1].done():
                entry[1].set_result(None)
        if self._auto:
            self.grant(self.reached_s + self.period_s)

    def close(self) -> None:
        """The channel is gone (sim exited): every waiter fails, grants are no longer sent."""
        self.closed = True
        for _, future in self._waiters:
            if not future.done():
                future.set_exception(LockstepClosedError("the simulator's pacing channel closed"))
        self._waiters.clear()

    # ------------------------------------------------------------------ the ground's side
    def time_s(self) -> float | None:
        """The simulator's confirmed clock (vehicle seconds); None before its first stop."""
        return None if math.isnan(self.reached_s) else self.reached_s

    def grant(self, until_s: float) -> None:
        """Let the sim run to `until_s` (no-op unless it moves the grant forward)."""
        if until_s <= self.granted_s or self.closed:
            return
        self.granted_s = until_s
        self._grants += 1
        try:
            self._send(until_s)
        except (BrokenPipeError, ConnectionError, RuntimeError) as exc:  # the sim is gone
            log.info("lockstep: grant not sent: %s", exc)
            self.close()

    async def wait_reached(self, t_s: float, timeout_wall_s: float) -> bool:
        """Until the sim reported a stop at >= `t_s`; False after `timeout_wall_s` ground seconds in
        which this process was awake to read the report.

        The wait runs in short turns, each counted for its nominal length however late this process
        woke from it: a starved ground wakes late with the sim's report still unread in the pipe, and
        its own lateness is not the simulator's stall. LockstepClosedError if the simulator went away.
        """
        if self.closed:
            raise LockstepClosedError("the simulator's pacing channel closed")
        if self.reached_s >= t_s:
            return True
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        entry = (t_s, future)
        self._waiters.append(entry)
        start = self._wall_clock()
        turns = max(1, math.ceil(timeout_wall_s / _WAIT_TURN_S))
        try:
            for _ in range(turns):
                done, _ = await asyncio.wait({future}, timeout=max(timeout_wall_s, 0.0) / turns)
                if done:
                    future.result()
                    return True
            return False
        finally:
            self._wait_s += self._wall_clock() - start
            if entry in self._waiters:
                self._waiters.remove(entry)
            if not future.done():
                future.cancel()

    @contextlib.contextmanager
    def manual(self) -> Iterator[Lockstep]:
        """Grants only from the caller's ticks while inside; auto pacing resumes (and catches up) after."""
        previous, self._auto = self._auto, False
        try:
            yield self
        finally:
            self._auto = previous
            if previous and not math.isnan(self.reached_s) and self.reached_s >= self.granted_s:
                self.grant(self.reached_s + self.period_s)  # the sim is waiting at the last manual grant

    def stats(self) -> LockstepStats:
        return LockstepStats(period_s=self.period_s, grants=self._grants, stops=self._stops,
                             ground_wait_s=self._wait_s, reached_s=self.time_s())
