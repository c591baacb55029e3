"""`QGC WPL 110` waypoint files (QGroundControl, Mission Planner, MAVProxy) <-> waypoint items.

The header line `QGC WPL 110`, then one tab-separated line per item: seq, current, frame, command,
param1..param4, x (lat), y (lon), z (alt), autocontinue. By convention line 0 of a mission file is home
(frame 0, altitude AMSL), the flown items follow from seq 1. Fence and rally plans use the same lines
with their own commands and no home line (the form MAVProxy's `fence load` / `rally load` read). NaN
parameters are written as `nan` (PX4 reads a NaN yaw as "keep the heading").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from mavformation.errors import MissionError
from mavformation.waypoints.items import FRAME_GLOBAL, NAV_WAYPOINT, WaypointItem

HEADER = "QGC WPL 110"


def _number(value: float) -> str:
    return "nan" if math.isnan(value) else repr(float(value))


def _line(seq: int, item: WaypointItem, current: bool) -> str:
    fields = [str(seq), str(int(current)), str(item.frame), str(item.command),
              *(_number(p) for p in item.params), _number(item.lat_deg), _number(item.lon_deg),
              _number(item.alt_m), str(int(item.autocontinue))]
    return "\t".join(fields)


def wpl_text(items: Sequence[WaypointItem], home: tuple[float, float, float] | None) -> str:
    """The file text; `home` given: a mission file with home as line 0."""
    rows = list(items)
    if home is not None:
        rows.insert(0, WaypointItem(NAV_WAYPOINT, FRAME_GLOBAL, (0.0, 0.0, 0.0, 0.0), *home))
    return "\n".join([HEADER, *(_line(k, item, k == 0) for k, item in enumerate(rows))]) + "\n"


def write_wpl(path: Path, items: Sequence[WaypointItem], home: tuple[float, float, float] | None) -> None:
    path.write_text(wpl_text(items, home), encoding="utf-8")


def parse_wpl(text: str, source: str, *, has_home: bool
              ) -> tuple[tuple[float, float, float] | None, tuple[WaypointItem, ...]]:
    """(home or None, items) of a WPL text; MissionError naming the file and line otherwise."""
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines or lines[0].strip() != HEADER:
        raise MissionError(source, "line 1", f"expected the header {HEADER!r}", lines[0] if lines else "")
    items: list[WaypointItem] = []
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split("\t") if "\t" in line else line.split()
        if len(fields) != 12:
            raise MissionError(source, f"line {number}", "expected 12 fields", line)
        try:
            seq, _, frame, command = (int(f) for f in fields[:4])
            p1, p2, p3, p4, lat, lon, alt = (float(f) for f in fields[4:11])
            auto = int(fields[11])
        except ValueError:
            raise MissionError(source, f"line {number}", "not a number in the fields", line) from None
        if seq != len(items):
            raise MissionError(source, f"line {number}", f"sequence number {seq}, expected {len(items)}")
        items.append(WaypointItem(command, frame, (p1, p2, p3, p4), lat, lon, alt, bool(auto)))
    if not has_home:
        return None, tuple(items)
    if not items:
        raise MissionError(source, "line 2", "a mission file needs its home line")
    home = items[0]
    return (home.lat_deg, home.lon_deg, home.alt_m), tuple(items[1:])
