"""Free-space benchmark: distance-grid precompute and the validity fast paths on the shipped scenarios.

For each map: the FreeSpace construction time (distance grid + scalar index), then per query kind the
mean time per call over random queries (segments from points uniform in the shrunk bounds, in random
directions with the given length; point queries and hulls at free points), the share of segment
checks the grid could not decide (exact fallback), and a cross-check of every fast segment answer
against the vectorized exact test (mismatch must be 0).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mavformation.mission import Mission, load_mission
from mavformation.world import FreeSpace

LENGTHS_M = (1.0, 2.0, 10.0, 50.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--maps", type=int, default=3, help="random_dense maps to include")
    parser.add_argument("--queries", type=int, default=20000, help="queries per measurement")
    parser.add_argument("--missions", type=Path, default=Path(__file__).resolve().parents[2] / "missions")


def _per_call_us(fn: Callable[[float, float], Any], xs: list[float], ys: list[float]) -> float:
    t0 = time.perf_counter()
    for x, y in zip(xs, ys, strict=True):
        fn(x, y)
    return (time.perf_counter() - t0) / len(xs) * 1e6


def _segments(fs: FreeSpace, rng: np.random.Generator, n: int, length: float
              ) -> tuple[np.ndarray, np.ndarray]:
    a = fs.sample(rng, n)
    ang = rng.uniform(0.0, 2.0 * math.pi, n)
    return a, a + length * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _bench_map(label: str, mission: Mission, queries: int) -> None:
    builds = []
    for _ in range(3):
        t0 = time.perf_counter()
        fs = mission.free_space()
        builds.append(time.perf_counter() - t0)
    g = fs.grid
    print(f"\n{label}: grid {g.nx}x{g.ny} nodes at {g.h} m, cap {g.cap_m:.2f} m; "
          f"FreeSpace build median {statistics.median(builds) * 1e3:.1f} ms")
    rng = np.random.default_rng(0)
    print(f"  {'query':<28}{'us/call':>9}{'free':>7}{'fallback':>10}{'mismatch':>10}")
    for length in LENGTHS_M:
        a, b = _segments(fs, rng, queries, length)
        exact = fs.segments_free(a, b)
        al, bl = a.tolist(), b.tolist()
        fs.stats.reset()
        t0 = time.perf_counter()
        got = [fs.segment_free_xy(p[0], p[1], q[0], q[1]) for p, q in zip(al, bl, strict=True)]
        us = (time.perf_counter() - t0) / queries * 1e6
        mism = int(np.count_nonzero(np.array(got) != exact))
        print(f"  {f'segment_free_xy {length:g} m':<28}{us:>9.2f}{exact.mean():>7.2f}"
              f"{fs.stats.exact_fallbacks / queries:>10.3f}{mism:>10d}")
        t0 = time.perf_counter()
        fs.segments_free(a, b)
        us_vec = (time.perf_counter() - t0) / queries * 1e6
        print(f"  {f'segments_free {length:g} m (numpy)':<28}{us_vec:>9.2f}")
    # point queries at free points, as the planner asks them (the stair map is 91 % wall)
    pts = fs.sample(rng, 20 * queries)
    pts = pts[fs.point_free(pts)][:queries]
    xs, ys = pts[:, 0].tolist(), pts[:, 1].tolist()
    rho0 = mission.planner.influence_m + fs.rho_m
    for name, fn in (("point_free_xy", fs.point_free_xy), ("clearance_xy (exact)", fs.clearance_xy),
                     ("clearance_lb_xy (grid)", fs.clearance_lb_xy),
                     (f"obstacles_near_xy {rho0:.2f} m", lambda x, y: fs.obstacles_near_xy(x, y, rho0))):
        print(f"  {name:<28}{_per_call_us(fn, xs, ys):>9.2f}")
    hulls = pts[: len(pts) // 10, None, :] + rng.uniform(-3.0, 3.0, (len(pts) // 10, 7, 2))
    t0 = time.perf_counter()
    for h in hulls:
        fs.hull_free(h)
    print(f"  {'hull_free (7 points)':<28}{(time.perf_counter() - t0) / len(hulls) * 1e6:>9.2f}")


def run(args: argparse.Namespace) -> int:
    folder: Path = args.missions
    _bench_map("u_trap", load_mission(folder / "u_trap.toml"), args.queries)
    _bench_map("stair_corridor", load_mission(folder / "stair_corridor.toml"), args.queries)
    for k in range(args.maps):
        _bench_map(f"random_dense map {k}", load_mission(folder / "random_dense.toml", map_index=k),
                   args.queries)
    return 0
