"""Link loss per vehicle from MAVLink sequence numbers, live (a bridge frame tap) and in tlog replay.

Every MAVLink sender increments an 8-bit sequence number per frame, so a gap between consecutive
frames of one (sysid, compid) counts the frames lost on the way (mavlogdump and
MAVProxy's "link" statistics use the same estimate). The loss of a vehicle is the fraction of its
frames lost in the last `window_s` seconds of receive time, the same window replay uses.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from mavformation.telemetry.rawframes import header

LOSS_WINDOW_S = 2.0


@dataclass(slots=True)
class SequenceGaps:
    """The last sequence number of each sender; `gap` says how many frames went missing before this one."""

    _last: dict[tuple[int, int], int] = field(default_factory=dict)

    def gap(self, sysid: int, compid: int, seq: int) -> int | None:
        """Frames lost between the previous frame of (sysid, compid) and this one; None for its first."""
        before = self._last.get((sysid, compid))
        self._last[(sysid, compid)] = seq
        return None if before is None else (seq - before - 1) % 256


class LinkLossMeter:
    """A bridge frame tap (`tap(timestamp_us, direction, frame)`) estimating each vehicle's incoming loss.

    Memory is bounded by the window: per vehicle one (time, lost, received) entry per frame of the last
    `window_s` seconds. `signals()` gives `link_loss/<sysid>` values for `TelemetrySink.on_tick`.
    """

    def __init__(self, window_s: float = LOSS_WINDOW_S) -> None:
        if window_s <= 0.0:
            raise ValueError(f"LinkLossMeter: window_s must be > 0 (got {window_s})")
        self.window_us = int(window_s * 1e6)
        self._gaps = SequenceGaps()
        self._history: dict[int, deque[tuple[int, int, int]]] = {}  # sysid -> (t_us, lost, received)
        self._totals: dict[int, tuple[int, int]] = {}

    def tap(self, timestamp_us: int, direction: str, frame: bytes) -> None:
        head = header(frame) if direction == "in" else None
        if head is None:
            return
        sysid = head.sysid
        gap = self._gaps.gap(sysid, head.compid, head.seq)
        lost, received = self._totals.get(sysid, (0, 0))
        lost, received = lost + (gap or 0), received + 1
        self._totals[sysid] = (lost, received)
        history = self._history.setdefault(sysid, deque())
        history.append((timestamp_us, lost, received))
        while history[0][0] < timestamp_us - self.window_us:
            history.popleft()

    def loss(self, sysid: int) -> float | None:
        """Fraction lost over the window ending at this vehicle's last frame; None before two frames."""
        history = self._history.get(sysid)
        if not history or len(history) < 2:
            return None
        _, lost0, got0 = history[0]
        _, lost1, got1 = history[-1]
        lost, got = lost1 - lost0, got1 - got0
        return lost / (lost + got) if lost + got > 0 else 0.0

    def signals(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for sysid in self._history:
            value = self.loss(sysid)
            if value is not None:
                out[f"link_loss/{sysid}"] = value
        return out
