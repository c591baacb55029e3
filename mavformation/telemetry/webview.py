"""The Rerun web viewer of `--rerun serve`, opened in headless chromium and watched (`web_probe.cjs`).

Needs node with playwright-core (`.ci/system-deps` installs it into `.ci/node`, or point
MAVFORMATION_NODE_MODULES at a node_modules holding it) and Debian's chromium. `watch` returns when
the page showed the map (`screenshot.map_fraction`) and the vehicles (their palette colours on the
map), from screenshots, and when the viewer first held vehicle time (its Viewer Control state).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavformation.errors import MavformationError
from mavformation.telemetry import layout
from mavformation.telemetry.screenshot import map_fraction, pixels

PROBE = Path(__file__).with_name("web_probe.cjs")
MAP_SHOWN = 0.15  # the map's background: about half of a 1600x900 screen when rendered, 0 otherwise
MAP_COLUMNS = 0.55  # the map view's share of the screen width (the layout's column_shares 3:2)
VEHICLE_TOLERANCE = 12  # per channel: the palette colours are far apart, the obstacles' red too
VEHICLES_SHOWN_PX = 12  # pixels of vehicle colour on the map (a vehicle disk is ~50 at 1600x900)


@dataclass(frozen=True, slots=True)
class Watched:
    """Seconds from opening the page (None: not within the watch): `app` the viewer started, `map` /
    `vehicles` a screenshot showed them; `held` (seconds, the newest vehicle time the viewer held) at
    every look once it held any; `opened_wall_s` the wall clock at opening; `shots` every screenshot;
    `longest_task_s` the page's longest main-thread task (the web viewer builds its shaders in one)."""

    opened_wall_s: float
    app: float | None
    held: tuple[tuple[float, float], ...]
    map: float | None
    vehicles: float | None
    shots: tuple[Path, ...]
    longest_task_s: float = 0.0


def free_port_pair() -> int:
    """A loopback port p with p + 1 free too (a `serve` target's gRPC proxy and web viewer)."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port + 1))
                return port
            except OSError:
                continue


def node_modules() -> Path | None:
    """A node_modules holding playwright-core: MAVFORMATION_NODE_MODULES, else the repo's .ci/node."""
    candidates = [os.environ.get("MAVFORMATION_NODE_MODULES"),
                  str(Path(__file__).resolve().parents[2] / ".ci" / "node" / "node_modules")]
    for candidate in candidates:
        if candidate and (Path(candidate) / "playwright-core").is_dir():
            return Path(candidate)
    return None


def vehicle_pixels(png: str | Path, sysids: Sequence[int]) -> int:
    """Pixels in the vehicles' colours on the map part of a screenshot."""
    rgb = pixels(png)
    area = rgb[:, : int(MAP_COLUMNS * rgb.shape[1])]
    hits = np.zeros(area.shape[:2], dtype=bool)
    for s in sysids:
        colour = np.asarray(layout.vehicle_color(s), dtype=np.int16)
        hits |= np.all(np.abs(area - colour) <= VEHICLE_TOLERANCE, axis=-1)
    return int(hits.sum())


def watch(url: str, out_prefix: Path, sysids: Sequence[int], *, total_s: float = 60.0, step_s: float = 2.0,
          timeout_s: float = 600.0) -> Watched:
    """Open `url` in headless chromium for `total_s`, a screenshot every `step_s` (`out_prefix`-MS.png)."""
    modules = node_modules()
    if modules is None or shutil.which("node") is None or shutil.which("chromium") is None:
        raise MavformationError("the web viewer probe needs node, chromium and playwright-core "
                                "(.ci/system-deps installs them; or set MAVFORMATION_NODE_MODULES)")
    run = subprocess.run(["node", str(PROBE), url, str(out_prefix), f"{total_s:g}", f"{step_s:g}"],
                         capture_output=True, text=True, timeout=timeout_s, check=False,
                         env={**os.environ, "NODE_PATH": str(modules)}, cwd=modules.parent)
    if run.returncode != 0:
        raise MavformationError(f"web viewer probe failed: {(run.stderr.strip().splitlines() or ['?'])[-1]}")
    events = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    opened = next(e["wall_ms"] for e in events if e["event"] == "open") / 1000.0
    states = [e for e in events if e["event"] == "state"]
    app = next((e["t_ms"] / 1000.0 for e in states if e["app"]), None)
    shots = [(e["t_ms"] / 1000.0, Path(e["path"])) for e in events if e["event"] == "shot"]
    shown = [(t, p) for t, p in shots if map_fraction(p) > MAP_SHOWN]
    with_vehicles = [t for t, p in shown if vehicle_pixels(p, sysids) >= VEHICLES_SHOWN_PX]
    held = tuple((e["t_ms"] / 1000.0, float(e["end_s"])) for e in states if e["end_s"] is not None)
    longest = max((ms for e in states for ms in e.get("long_ms", ())), default=0)
    return Watched(opened_wall_s=opened, app=app, held=held, map=shown[0][0] if shown else None,
                   vehicles=with_vehicles[0] if with_vehicles else None,
                   shots=tuple(p for _, p in shots), longest_task_s=longest / 1000.0)
