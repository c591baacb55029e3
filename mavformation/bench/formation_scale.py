"""`mavformation bench formation --vehicles 7,20,50,100,200`: the formation engine against fleet size.

Each N flies a lattice of the swarm_50 kind (rows 4 m apart across the path, columns 2.5 m along it,
about twice as long as wide, the first N agents of the lattice) with generated leaders and graph,
through missions/swarm_50.toml's world scaled by the formation's width relative to swarm_50's 16 m (so
the gaps still ask for a squeeze to s⊥ ≈ 0.4), with swarm_50's shape rates scaled to the size (the
outermost agent moves at ~cruise speed in a rotation or a squeeze). Printed per N: the load time
split into design (leaders + generated graph), stress selection and maneuver (planning + certified
corridor maneuver); the control step's cost per tick (median and p99 of `FormationController.step`,
default law); and the peak / mean δpf of the flight by ideal double integrators (`ideal_fleet`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mavformation.bench.ideal_fleet import fly_ideal
from mavformation.config import nominal_reference_point
from mavformation.formation.control import FormationController
from mavformation.formation.design import complete_design
from mavformation.formation.shape import build_shape
from mavformation.formation.stress import build_graph
from mavformation.formation.trajectory import maneuver_summary
from mavformation.geometry import Circle, Obstacle, Polygon
from mavformation.maneuver_pipeline import plan_maneuver
from mavformation.mission import Mission, load_mission
from mavformation.progress import StatusLine
from mavformation.world import Bounds, World

FloatArray = NDArray[np.float64]
ALONG_M, ACROSS_M = 2.5, 4.0  # swarm_50's lattice
SWARM_WIDTH_M = 16.0
_STEP_SAMPLES = 400  # control steps timed per N


def lattice(count: int) -> FloatArray:
    """The first `count` agents of a rows x cols lattice, cols ~ 2 rows, front row first (x forward)."""
    rows = max(2, round(math.sqrt(count / 2.0)))
    cols = math.ceil(count / rows)
    points = [[ALONG_M * (cols - 1 - c), ACROSS_M * (r - (rows - 1) / 2.0)]
              for r in range(rows) for c in range(cols)]
    return np.array(points[:count], dtype=np.float64)


def _scaled(obstacle: Obstacle, factor: float) -> Obstacle:
    if isinstance(obstacle, Circle):
        return Circle(obstacle.center_xy_m * factor, obstacle.radius_m * factor)
    return Polygon(obstacle.vertices_xy_m * factor)


def scaled_mission(base: Mission, positions_m: FloatArray) -> Mission:
    """`base` with this formation (leaders and edges to generate) and its world scaled to the width."""
    width = float(np.ptp(positions_m[:, 1]))
    factor = max(width, 2.0 * ACROSS_M) / SWARM_WIDTH_M  # a world at least half swarm_50's
    b = base.world.bounds
    world = World(Bounds(b.xmin * factor, b.xmax * factor, b.ymin * factor, b.ymax * factor),
                  tuple(_scaled(o, factor) for o in base.world.obstacles))
    formation = dataclasses.replace(base.formation, positions_m=positions_m, leaders=(), edges=())
    # shape rates as swarm_50's: the outermost agent moves at most ~cruise speed for a rotation/squeeze
    offsets = positions_m - nominal_reference_point(formation)
    reach, half_width = float(np.max(np.hypot(*offsets.T))), float(np.max(np.abs(offsets[:, 1])))
    cruise = base.motion.cruise_speed_m_s
    motion = dataclasses.replace(base.motion, max_rotation_rate_rad_s=min(0.5, 0.92 * cruise / reach),
                                 max_scale_rate_1_s=min(0.2, 0.53 * cruise / max(half_width, 1.0)))
    return dataclasses.replace(base, world=world, start_xy_m=base.start_xy_m * factor,
                               goal_xy_m=base.goal_xy_m * factor, formation=formation, motion=motion,
                               graph=None)


def _step_costs_ms(controller: FormationController) -> FloatArray:
    """Wall time of `step` on ideal telemetry (the references), sampled along the whole maneuver."""
    maneuver = controller.maneuver
    state = controller.initial_state()
    times = np.linspace(0.0, maneuver.duration_s, _STEP_SAMPLES)
    costs = []
    zero = np.zeros((maneuver.count, 2))
    for t in times:
        ref = maneuver.reference_at_time(float(t))
        t0 = time.perf_counter()
        state, _ = controller.step(state, float(t), ref.position_m, ref.velocity_m_s, zero)
        costs.append(1e3 * (time.perf_counter() - t0))
    return np.asarray(costs)


def run_scaling(args: argparse.Namespace) -> int:
    counts = [int(v) for v in str(args.vehicles).split(",") if v.strip()]
    base = load_mission(Path(args.missions) / "swarm_50.toml")
    header = (f"{'N':>4} {'edges':>6} {'max deg':>7} {'q':>4} {'design s':>8} {'stress s':>8} "
              f"{'maneuver s':>10} {'load s':>7} {'step ms med/p99':>16} {'peak δpf m':>10} "
              f"{'mean δpf m':>10} {'sep m':>6} {'ok':>3}  notes")
    rows = []
    failed = False
    for n in counts:
        mission = scaled_mission(base, lattice(n))
        t0 = time.perf_counter()
        formation = complete_design(mission.formation)
        t1 = time.perf_counter()
        with StatusLine() as status:
            graph = build_graph(build_shape(formation), formation.laplacian, status)
        t2 = time.perf_counter()
        mission = dataclasses.replace(mission, formation=formation, graph=graph)
        planned = plan_maneuver(mission, time.perf_counter)
        t3 = time.perf_counter()
        degrees = graph.shape.degrees
        q = len(formation.edges) - (2 * n - 3) if n > 3 else 0
        prefix = (f"{n:4d} {len(formation.edges):6d} {max(degrees):7d} {q:4d} {t1 - t0:8.2f} {t2 - t1:8.2f} "
                  f"{t3 - t2:10.2f} {t3 - t0:7.2f}")
        if planned.maneuver is None:
            rows.append(f"{prefix}  no maneuver: {planned.reason} after {planned.replans} re-plans")
            failed = True
            continue
        controller = FormationController(graph, planned.maneuver, mission.control)
        costs = _step_costs_ms(controller)
        flight = fly_ideal(controller, mission.world, vehicle_radius_m=formation.vehicle_radius_m)
        summary = maneuver_summary(planned.maneuver)
        failed |= not flight.success or flight.min_separation_m < formation.separation_m
        rows.append(f"{prefix} {np.median(costs):7.3f}/{np.percentile(costs, 99):<8.3f} "
                    f"{flight.max_dpf_m:10.3f} {flight.mean_dpf_m:10.3f} {flight.min_separation_m:6.2f} "
                    f"{'yes' if flight.success else 'NO':>3}  s⊥ min {summary['s_perp_min']:.2f}, "
                    f"tape {planned.maneuver.length_m:.0f} m, {flight.reason}")
        print(rows[-1], flush=True)
    print()
    print(f"swarm_50's world scaled to each formation's width; law {base.control.follower_law!r} at "
          f"{base.control.rate_hz:g} Hz; q = m - (2N - 3) (stress space, generic); load = design + stress + "
          f"maneuver; δpf over t > 10 s of an ideal flight, sep = its closest pair")
    print(header)
    print("-" * len(header))
    print("\n".join(rows))
    return 1 if failed else 0
