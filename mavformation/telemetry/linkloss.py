"""Link loss per vehicle from MAVLink sequence numbers, live (a bridge frame tap) and in tlog replay.

Every MAVLink sender increments an 8-bit sequence number per frame, so a gap between consecutive
frames of one (sysid, compid) counts the frames lost on the way (mavlogdump and
MAVProxy's "link" statistics use the same estimate). A frame a little behind the newest is a late one,
not a wrap-around: PX4 answers requests from its receive thread while the streams go out of another, so
a SYS_STATUS numbered 28 can arrive after frame 32 on a loopback socket. Counted naively that is 251
lost frames, and one such frame turned a clean preflight into "link loss 50 %". A late frame instead
gives back one of the frames its gap counted lost. The loss of a vehicle is the fraction of its
frames lost in the last `window_s` seconds of receive time, the same window replay uses.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from mavformation.telemetry.rawframes import header

LOSS_WINDOW_S = 2.0
# a frame at most this many behind the newest is late (reordered or repeated); farther back, the
# sender restarted its count
REORDER_WINDOW = 32


@dataclass(slots=True)
class SequenceGaps:
    """The last sequence number of each sender; `gap` says how many frames went missing before this one."""

    _last: dict[tuple[int, int], int] = field(default_factory=dict)

    def gap(self, sysid: int, compid: int, seq: int) -> int | None:
        """Frames lost between the newest frame of (sysid, compid) and this one; None for its first.

        -1 for a late frame (it arrived after a gap counted it lost), 0 for a repeat of the newest.
        """
        key = (sysid, compid)
        before = self._last.get(key)
        step = None if before is None else (seq - before) % 256
        if step is not None and step >= 256 - REORDER_WINDOW:
            return -1  # the newest stays the newest
        self._last[key] = seq
        if step is None:
            return None
        return max(step - 1, 0)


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
        lost, got = max(lost1 - lost0, 0), got1 - got0  # late frames can outnumber a window's gaps
        return lost / (lost + got) if lost + got > 0 else 0.0

    def signals(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for sysid in self._history:
            value = self.loss(sysid)
            if value is not None:
                out[f"link_loss/{sysid}"] = value
        return out
