"""viewer: how soon a browser opened during a `--rerun serve` flight shows the map and the vehicles.

Each run flies MISSION with the built-in simulator (`mavformation fly MISSION --rerun serve PORT`, a
real flight in a subprocess), opens the printed web viewer URL in headless chromium `--open-after`
wall seconds after the flight started logging, and watches it (`telemetry/webview.py`). Printed per
run: the 1-minute load average at opening, seconds from opening the page to the viewer app started,
to the map and to the vehicles on a screenshot (one every `--step` s, and on a busy machine a shot
itself takes seconds), to the first vehicle data the viewer held and how far behind the flight that
was (the flight's vehicle time at that wall instant, from its tlog, minus the viewer's newest time:
the depth of the backlog the proxy replayed), until the viewer was current (within `CURRENT_S` of
the flight), and the page's longest main-thread task (on a software rasterizer the web viewer builds
its shaders in one, seconds long, before it takes the first recording message). Then the medians.
Numbers are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from mavformation.telemetry.replay import load_tlog
from mavformation.telemetry.targets import SERVE_PROMPT
from mavformation.telemetry.webview import Watched, free_port_pair, watch

URL_MARK = "watch it in a browser at "
CURRENT_S = 3.0  # the live view sends the map about once a second: this close to the flight is current


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mission", default="missions/u_trap.toml", help="mission to fly")
    parser.add_argument("--runs", type=int, default=3, help="flights (one browser opening each)")
    parser.add_argument("--open-after", type=float, default=30.0,
                        help="wall seconds after the flight's URL line to open the page")
    parser.add_argument("--watch", type=float, default=40.0, help="wall seconds the page is watched")
    parser.add_argument("--step", type=float, default=2.0, help="seconds between screenshots")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _lags(tlog: Path, watched: Watched) -> list[tuple[float, float]]:
    """(seconds from opening, how far the viewer's newest time was behind the flight's) at each look."""
    positions = load_tlog(tlog).positions if tlog.is_file() else {}
    if not positions or not watched.held:
        return []
    rows = positions[min(positions)]
    seen = np.array(watched.held)
    flight_s = np.interp(watched.opened_wall_s + seen[:, 0], np.asarray(rows.tlog_s), rows.array()[:, 0])
    return [(float(t), float(f - end)) for (t, end), f in zip(seen, flight_s, strict=True)]


def _one_run(mission: str, root: Path, args: argparse.Namespace
             ) -> tuple[float, Watched, list[tuple[float, float]]]:
    port = free_port_pair()
    cli = "import sys; from mavformation.cli import main; sys.exit(main())"
    fly = subprocess.Popen([sys.executable, "-c", cli, "fly", mission, "--out", str(root / "run"),
                            "--rerun", "serve", str(port)],
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True, env={**os.environ, "RERUN_ANALYTICS": "0"})
    try:
        assert fly.stdout is not None
        url, served = "", threading.Event()
        for line in fly.stdout:
            if URL_MARK in line:
                url = line.split(URL_MARK, 1)[1].strip()
                break
        if not url:
            raise SystemExit(f"bench viewer: the flight printed no web viewer URL (exit {fly.wait()})")

        def drain() -> None:  # keep reading (a full pipe would stall the flight) until it serves
            for rest in fly.stdout or ():
                if SERVE_PROMPT in rest:
                    served.set()
            served.set()

        threading.Thread(target=drain, daemon=True).start()
        time.sleep(args.open_after)
        load = os.getloadavg()[0]
        watched = watch(url, root / "shot", _sysids(mission), total_s=args.watch, step_s=args.step)
        served.wait(timeout=600.0)
    finally:
        if fly.poll() is None:
            fly.send_signal(signal.SIGINT)  # after the flight: stops serving
            fly.wait(timeout=60.0)
    return load, watched, _lags(root / "run" / "flight.tlog", watched)


def _sysids(mission: str) -> list[int]:
    from mavformation.mission import load_mission  # noqa: PLC0415 - only for the vehicle colours

    loaded = load_mission(mission)
    return list(loaded.vehicles.sysids) or list(range(1, loaded.formation.count + 1))


def run(args: argparse.Namespace) -> int:
    print("| run | load (1 min) | app [s] | map [s] | vehicles [s] | first vehicle data [s] | "
          f"it was behind the flight by [s] | current (within {CURRENT_S:g} s) [s] | longest page task [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows: list[tuple[float | None, ...]] = []
    for k in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="mavformation-bench-viewer-") as tmp:
            load, watched, lags = _one_run(args.mission, Path(tmp), args)
        first = lags[0] if lags else (None, None)
        current = next((t for t, lag in lags if lag <= CURRENT_S), None)
        row = (load, watched.app, watched.map, watched.vehicles, first[0], first[1], current,
               watched.longest_task_s)
        rows.append(row)
        print(f"| {k + 1} | " + " | ".join(_fmt(v) for v in row) + " |", flush=True)
    medians = []
    for column in zip(*rows, strict=True):
        known = [v for v in column if v is not None]
        medians.append(statistics.median(known) if known else None)
    print("| median | " + " | ".join(_fmt(v) for v in medians) + " |")
    return 0
