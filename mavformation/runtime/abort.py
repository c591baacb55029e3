"""One way to stop a flight from outside its task: a signal, a watchdog, the simulator dying.

`AbortSwitch.trigger(reason)` records why and cancels the task it is bound to (the flight's); the flight
turns the cancellation into its usual abort path (make every vehicle safe, one outcome line, summary) and
reports `reason`. The first trigger wins; later ones are logged, so a second Ctrl-C or SIGTERM does not
interrupt the (ground-time bounded) make-safe. `disarm()` is called when the flight is over: a signal
arriving while the results are written is noted, not allowed to cancel the writing.

`signal_handlers(switch)` routes SIGINT, SIGTERM and SIGHUP — what Ctrl-C, `kill`, `timeout`, service
managers and a closed terminal send — into the switch for as long as the context is open.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Iterator

log = logging.getLogger(__name__)

SIGNAL_REASONS = {signal.SIGINT: "interrupted (Ctrl-C)", signal.SIGTERM: "interrupted (SIGTERM)",
                  signal.SIGHUP: "interrupted (SIGHUP)"}
CANCELLED_REASON = "interrupted (Ctrl-C)"  # a plain task cancellation: what asyncio.run does on SIGINT


class AbortSwitch:
    """Why the bound task was stopped from outside (None: it was not)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.noted: list[str] = []  # triggers that came after the first or after `disarm`
        self._task: asyncio.Task[object] | None = None
        self._armed = True

    def bind(self, task: asyncio.Task[object] | None = None) -> None:
        """The task `trigger` cancels (default: the current one)."""
        self._task = task if task is not None else asyncio.current_task()

    def trigger(self, reason: str) -> bool:
        """Stop the bound task for `reason`; False (and nothing happens) if already triggered or disarmed."""
        if self.reason is not None or not self._armed:
            log.warning("%s: %s", reason, "already stopping" if self.reason else "the flight is over")
            self.noted.append(reason)
            return False
        self.reason = reason
        log.warning("aborting: %s", reason)
        if self._task is not None and not self._task.done():
            self._task.cancel()
        return True

    def disarm(self) -> None:
        """No more cancellations (the flight is over, its results are being written)."""
        self._armed = False

    def reason_for_cancel(self) -> str:
        """What a CancelledError in the bound task means."""
        return self.reason or CANCELLED_REASON


@contextlib.contextmanager
def signal_handlers(switch: AbortSwitch,
                    signals: tuple[signal.Signals, ...] = tuple(SIGNAL_REASONS)) -> Iterator[AbortSwitch]:
    """SIGINT / SIGTERM / SIGHUP trigger `switch` while inside (needs a running loop, main thread)."""
    loop = asyncio.get_running_loop()
    installed = []
    for sig in signals:
        try:
            loop.add_signal_handler(sig, switch.trigger, SIGNAL_REASONS.get(sig, f"interrupted ({sig.name})"))
        except (NotImplementedError, RuntimeError, ValueError):  # not the main thread / no such signal
            continue
        installed.append(sig)
    try:
        yield switch
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)
