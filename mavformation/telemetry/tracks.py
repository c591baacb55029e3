"""Vehicle tracks for the live sink: a position is appended in microseconds and sent in bulk.

The frame tap hands over every LOCAL_POSITION_NED (25 Hz per vehicle, x20 at a speed-up of 20), so a
position costs one tuple append; a vehicle's rows go out as three `send_columns` (`pos`, `vel` and
the shared `trails`, all from the same arrays) once `max_rows` are waiting or `period_s` of receive
time passed since its last send, whichever is first, one vehicle per call. The viewer then lags by
about `period_s`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from mavformation.telemetry import layout

_POSITIONS = rr.Points2D.descriptor_positions()
_CLASS_IDS = rr.Points2D.descriptor_class_ids()
_ORIGINS = rr.Arrows2D.descriptor_origins()
_VECTORS = rr.Arrows2D.descriptor_vectors()


@dataclass(slots=True)
class _Track:
    rows: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, e, n, ve, vn
    sent_at_s: float = -np.inf


class TrackBuffer:
    """Rows per vehicle: time (vehicle s) and core-frame position and velocity (east, north)."""

    def __init__(self, *, period_s: float = 1.0, max_rows: int = 500) -> None:
        self.period_s = period_s
        self.max_rows = max_rows
        self._tracks: dict[int, _Track] = {}
        self._order: list[int] = []  # sysids in the order they appeared: the send rotation
        self._cursor = 0

    def add(self, sysid: int, row: tuple[float, float, float, float, float]) -> None:
        """`row`: (time_s, east, north, v_east, v_north)."""
        track = self._tracks.get(sysid)
        if track is None:
            track = self._tracks[sysid] = _Track()
            self._order.append(sysid)
        track.rows.append(row)

    def send_due(self, rec: rr.RecordingStream, now_s: float) -> None:
        """Send at most one vehicle whose rows are due at receive time `now_s` (seconds, any epoch),
        taking the vehicles in turn: a send never costs more than one vehicle's three `send_columns`,
        so the caller (the bridge's receive path, between two control ticks) is never held up long."""
        for _ in range(len(self._order)):
            sysid = self._order[self._cursor % len(self._order)]
            self._cursor += 1
            track = self._tracks[sysid]
            if track.rows and (len(track.rows) >= self.max_rows or now_s - track.sent_at_s >= self.period_s):
                self._send(rec, sysid, track)
                track.sent_at_s = now_s
                return

    def send_all(self, rec: rr.RecordingStream) -> None:
        for sysid, track in self._tracks.items():
            self._send(rec, sysid, track)

    @staticmethod
    def _send(rec: rr.RecordingStream, sysid: int, track: _Track) -> None:
        if not track.rows:
            return
        rows = np.asarray(track.rows, dtype=np.float64)
        track.rows.clear()
        send_track(rec, sysid, rows)


def send_track(rec: rr.RecordingStream, sysid: int, rows: NDArray[np.float64], *,
               extra_index: Sequence[rr.TimeColumn] = ()) -> None:
    """One vehicle's rows (K, 5: time_s, east, north, v_east, v_north) as `pos`, `vel` and its part
    of the shared `trails` entity (the live sink and the tlog replay write tracks alike);
    `extra_index`: more timelines of the same rows (replay's `tlog_time`)."""
    index = [rr.TimeColumn(layout.TIME, duration=rows[:, 0]), *extra_index]
    xy = rr.components.Position2DBatch(rows[:, 1:3])
    rec.send_columns(layout.vehicle_path(sysid, "pos"), indexes=index,
                     columns=[rr.ComponentColumn(_POSITIONS, xy)])
    rec.send_columns(layout.TRAILS, indexes=index, columns=[
        rr.ComponentColumn(_POSITIONS, xy),
        rr.ComponentColumn(_CLASS_IDS, rr.components.ClassIdBatch(np.full(rows.shape[0], sysid)))])
    rec.send_columns(layout.vehicle_path(sysid, "vel"), indexes=index,
                     columns=[rr.ComponentColumn(_ORIGINS, xy),
                              rr.ComponentColumn(_VECTORS, rr.components.Vector2DBatch(rows[:, 3:5]))])
