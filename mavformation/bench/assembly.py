"""Assembly benchmark: plans from scattered take-off points into the start slots of the shipped missions.

Per mission and scatter: `--trials` seeded layouts, each vehicle up to scatter/2 from its start slot
(at least 3 m apart, inside the workspace and clear of the obstacles, as `mavformation-sim
--spawn-scatter-m` sets a fleet down), planned into the start slots with the vehicles' default limits.
Prints how many were planned, the plans' duration, the closest planned pair, the waiting and
sidesteps, and the planning time.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from mavformation.mission import Mission, load_mission
from mavformation.preflight import start_slots_xy
from mavformation.runtime.assembly import AssemblyError, Mover, plan_assembly

MISSIONS = ("u_trap", "stair_corridor", "random_dense")
SPACING_M = 3.0  # as the simulator spaces scattered spawns
MOVER = Mover(speed_m_s=1.5, accel_m_s2=0.7 * 3.0)  # the cruise speed; 0.7 x PX4's default MPC_ACC_HOR


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=10, help="layouts per mission and scatter")
    parser.add_argument("--scatter-m", type=float, nargs="+", default=[8.0, 16.0, 30.0])
    parser.add_argument("--missions", type=Path, default=Path(__file__).resolve().parents[2] / "missions")


def _layout(mission: Mission, slots: np.ndarray, scatter_m: float, rng: np.random.Generator) -> np.ndarray:
    """Take-off points up to scatter/2 from the slots, SPACING_M apart, inside the workspace and clear of
    the obstacles (the stair corridor's walls frame the map: a vehicle set down beyond them cannot get
    in, and the planner says so)."""
    clear = mission.formation.vehicle_radius_m + 0.3
    while True:
        radius = scatter_m / 2.0 * np.sqrt(rng.random(len(slots)))
        angle = rng.uniform(0.0, 2.0 * np.pi, len(slots))
        starts = slots + np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        gaps = np.hypot(*(starts[:, None] - starts[None]).transpose(2, 0, 1))
        spaced = np.min(gaps[np.triu_indices(len(slots), k=1)]) >= SPACING_M
        inside = bool(np.all(mission.world.bounds.shrink(clear).contains(starts)))
        if spaced and inside and np.min(mission.world.distance(starts)) >= clear:
            return starts


def run(args: argparse.Namespace) -> int:
    print(f"{'mission':<16}{'scatter m':>10}{'planned':>9}{'dur med s':>10}{'dur max s':>10}"
          f"{'min pair m':>11}{'wait med s':>11}{'sidesteps':>10}{'plan med s':>11}{'plan max s':>11}")
    for name in MISSIONS:
        mission = load_mission(args.missions / f"{name}.toml")
        slots, f = start_slots_xy(mission), mission.formation
        for scatter in args.scatter_m:
            rng = np.random.default_rng(0)
            plans, seconds, failed = [], [], 0
            for _ in range(args.trials):
                starts = _layout(mission, slots, scatter, rng)
                t0 = time.perf_counter()
                try:
                    plans.append(plan_assembly(
                        starts, slots, [MOVER] * len(slots), separation_m=f.separation_m, world=mission.world,
                        vehicle_radius_m=f.vehicle_radius_m, sysids=list(range(1, len(slots) + 1))))
                except AssemblyError:
                    failed += 1
                seconds.append(time.perf_counter() - t0)
            if not plans:
                print(f"{name:<16}{scatter:>10g}{0:>9d}  (no plan)")
                continue
            durations = [p.duration_s for p in plans]
            print(f"{name:<16}{scatter:>10g}{len(plans):>6d}/{args.trials:<2d}"
                  f"{statistics.median(durations):>10.1f}{max(durations):>10.1f}"
                  f"{min(p.min_separation_m for p in plans):>11.3f}"
                  f"{statistics.median(p.wait_s for p in plans):>11.1f}{sum(p.sidesteps for p in plans):>10d}"
                  f"{statistics.median(seconds):>11.2f}{max(seconds):>11.2f}")
    return 0
