"""A recorded trace: the setpoints sent and the vehicle's LOCAL_POSITION_NED, on the vehicle's clock.

Stored as gzip'd CSV with ``# key: value`` header lines (autopilot, commit, airframe, the parameters set
before the programme), then rows ``kind,t_s,mask,x,y,z,vx,vy,vz``: kind ``sp`` is a setpoint sent (its
type_mask and fields), ``lp`` a LOCAL_POSITION_NED sample (no mask). t_s is seconds since the programme
started, in the vehicle's own time (time_boot_ms), so load on the recording host does not skew it.
"""

from __future__ import annotations

import csv
import gzip
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..dynamics import FloatArray

COLUMNS = ("kind", "t_s", "mask", "x", "y", "z", "vx", "vy", "vz")
PARAM_PREFIX = "param "


@dataclass(slots=True)
class Trace:
    """One recording. ``setpoints``: rows (t_s, mask, x, y, z, vx, vy, vz); ``states``: (t_s, x, ..., vz)."""

    meta: dict[str, str]
    setpoints: FloatArray
    states: FloatArray
    params: dict[str, float] = field(default_factory=dict)

    @property
    def flavour(self) -> str:
        return self.meta["flavour"]


def write_trace(path: Path, trace: Trace) -> None:
    """Write a trace (mm / ms resolution; a fixed gzip mtime so the same trace gives the same bytes)."""
    text = io.StringIO()
    for key, value in trace.meta.items():
        text.write(f"# {key}: {value}\n")
    for name, number in trace.params.items():
        text.write(f"# {PARAM_PREFIX}{name}: {number:g}\n")
    out = csv.writer(text, lineterminator="\n")
    out.writerow(COLUMNS)
    for t, mask, *rest in trace.setpoints:
        out.writerow(["sp", f"{t:.3f}", int(mask), *(f"{v:.3f}" for v in rest)])
    for t, *rest in trace.states:
        out.writerow(["lp", f"{t:.3f}", "", *(f"{v:.3f}" for v in rest)])
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
        gz.write(text.getvalue().encode())


def read_trace(path: Path) -> Trace:
    """Load a trace; ValueError naming the file and line on a malformed one."""
    meta: dict[str, str] = {}
    params: dict[str, float] = {}
    setpoints: list[list[float]] = []
    states: list[list[float]] = []
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    body = [line for line in lines if not line.startswith("#")]
    for line in lines:
        if line.startswith("# "):
            key, _, value = line[2:].partition(": ")
            if key.startswith(PARAM_PREFIX):
                params[key[len(PARAM_PREFIX):]] = float(value)
            else:
                meta[key] = value
    rows = csv.reader(body)
    if tuple(next(rows, ())) != COLUMNS:
        raise ValueError(f"{path}: header is not {','.join(COLUMNS)}")
    for number, row in enumerate(rows, start=2):
        try:
            if row[0] == "sp":
                setpoints.append([float(row[1]), float(row[2]), *map(float, row[3:])])
            elif row[0] == "lp":
                states.append([float(row[1]), *map(float, row[3:])])
            else:
                raise ValueError(f"kind {row[0]!r}")
        except (ValueError, IndexError) as exc:
            raise ValueError(f"{path}: data row {number}: {exc}") from exc
    if "flavour" not in meta:
        raise ValueError(f"{path}: no '# flavour:' header line")
    return Trace(meta, np.array(setpoints).reshape(-1, 8), np.array(states).reshape(-1, 7), params)
