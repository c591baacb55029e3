"""Formation benchmark: every shipped mission × shape mode × follower law, flown by ideal double integrators.

For each mission (random_dense: map 0) and shape mode (corridor, paper) the tape is planned with the
mission's planner and seed (re-planning around infeasible stations, `scenario.plan_maneuver`), the
maneuver is built, and each follower law flies it in `ideal_fleet` at the mission's loop rate with
`--delay` ticks of telemetry delay and `--loss` message loss. A law whose configured gains fail the
discrete stability check is flown with the most stable derated gains (`control.derated_gains`); the
gains used are printed. δpf statistics are over t > 10 s. Also printed per maneuver: the footprint
clearance (certified in corridor mode; only measured in the paper-faithful mode, which is not
certified), the commanded separation, and how many separate s⊥ dips the profile has.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavformation.bench.formation_scale import run_scaling
from mavformation.bench.ideal_fleet import fly_ideal
from mavformation.config import FOLLOWER_LAWS, SHAPE_MODES
from mavformation.formation.control import FormationController, derated_gains
from mavformation.formation.trajectory import maneuver_summary
from mavformation.maneuver_pipeline import plan_maneuver
from mavformation.mission import load_mission
from mavformation.progress import Progress

MISSIONS = {"u_trap": ("u_trap.toml", None), "stair_corridor": ("stair_corridor.toml", None),
            "random_dense": ("random_dense.toml", 0)}
# the listed per-run numbers; null in the records of a mode that produced no maneuver
_FLIGHT_KEYS = ("max_dpf_m", "mean_dpf_m", "min_clearance_m", "min_separation_m", "duration_s")
_DIP_BELOW = 0.95  # an s⊥ "dip" is a maximal stretch of the profile below this


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--missions", type=Path, default=Path(__file__).resolve().parents[2] / "missions",
                        help="folder holding the scenario files")
    parser.add_argument("--mission", choices=(*MISSIONS, "all"), default="all")
    parser.add_argument("--shape-mode", choices=(*SHAPE_MODES, "all"), default="all")
    parser.add_argument("--law", choices=(*FOLLOWER_LAWS, "all"), default="all", help="follower law")
    parser.add_argument("--delay", type=int, default=1, help="telemetry delay in control ticks")
    parser.add_argument("--loss", type=float, default=0.0, help="probability of losing each message")
    parser.add_argument("--seed", type=int, default=0, help="seed of the loss process")
    parser.add_argument("--json", type=Path, help="write one JSON record per run to this file")
    parser.add_argument("--vehicles", default=None,
                        help="instead: fleet sizes (e.g. 7,20,50,100,200) flown as swarm_50-like lattices "
                             "with generated graphs; prints load time, control-step cost and peak δpf per N")


def count_dips(s_perp: np.ndarray) -> int:
    below = s_perp < _DIP_BELOW
    return int(np.sum(below[1:] & ~below[:-1]) + int(below[0]))


def _fmt(value: float, digits: int = 3) -> str:
    if not math.isfinite(value):
        return "—"
    return f"{value:.{digits}f}" if abs(value) < 1e4 else f"{value:.1e}"


def run(args: argparse.Namespace) -> int:
    if args.vehicles is not None:
        return run_scaling(args)
    names = list(MISSIONS) if args.mission == "all" else [args.mission]
    modes = list(SHAPE_MODES) if args.shape_mode == "all" else [args.shape_mode]
    laws = list(FOLLOWER_LAWS) if args.law == "all" else [args.law]
    records: list[dict[str, Any]] = []
    lines: list[str] = []
    progress = Progress(len(names) * len(modes) * len(laws), "formation runs")
    for name in names:
        filename, map_index = MISSIONS[name]
        mission = load_mission(args.missions / filename, map_index=map_index)
        default_law = mission.control.follower_law
        for mode in modes:
            t0 = time.perf_counter()
            planned = plan_maneuver(mission, time.perf_counter, shape_mode=mode)
            build_s = time.perf_counter() - t0
            maneuver = planned.maneuver
            if maneuver is None:
                lines.append(f"{name:15s} {mode:8s} no maneuver: {planned.reason} "
                             f"after {planned.replans} re-plans")
                for law in laws:
                    records.append({"mission": name, "map_index": map_index, "shape_mode": mode,
                                    "follower_law": law, "is_default_law": law == default_law,
                                    "success": False, "reason": planned.reason,
                                    **dict.fromkeys(_FLIGHT_KEYS)})
                progress.advance(len(laws))
                continue
            summary = maneuver_summary(maneuver)
            dips = count_dips(np.asarray(maneuver.s_perp))
            lines.append(
                f"{name:15s} {mode:8s} tape {maneuver.length_m:6.1f} m  {summary['duration_s']:5.1f} s  "
                f"re-plans {planned.replans}  s⊥ [{summary['s_perp_min']:.3f}, {summary['s_perp_max']:.3f}] "
                f"dips {dips}  s∥ min {summary['s_par_min']:.3f}  "
                f"{'certified' if maneuver.certified else 'UNCERTIFIED'} footprint clearance "
                f"{summary['min_footprint_clearance_m']:.3f} m "
                f"(r_safe {mission.formation.safety_radius_m:.2f})  separation "
                f"{summary['min_separation_m']:.3f} m (d_sep {mission.formation.separation_m:.2f})"
                f"  planned + built in {build_s:.2f} s")
            for law in laws:
                control = dataclasses.replace(mission.control, follower_law=law,
                                              measurement_delay_ticks=args.delay)
                controller = FormationController(planned.graph, maneuver,
                                                 derated_gains(planned.graph, control))
                rng = np.random.default_rng(args.seed)
                flight = fly_ideal(controller, mission.world,
                                   vehicle_radius_m=mission.formation.vehicle_radius_m,
                                   delay_ticks=args.delay, loss=args.loss, rng=rng)
                used = controller.control
                records.append({
                    "mission": name, "map_index": map_index, "shape_mode": mode, "follower_law": law,
                    "is_default_law": law == default_law, "success": flight.success, "reason": flight.reason,
                    "max_dpf_m": flight.max_dpf_m, "mean_dpf_m": flight.mean_dpf_m,
                    "max_dpf_cmd_m": flight.max_dpf_cmd_m, "min_clearance_m": flight.min_clearance_m,
                    "min_footprint_clearance_m": flight.min_footprint_clearance_m,
                    "min_separation_m": flight.min_separation_m, "duration_s": flight.duration_s,
                    "max_leader_error_m": flight.max_leader_error_m, "goal_error_m": flight.goal_error_m,
                    "follower_kp": used.follower_kp, "follower_kv": used.follower_kv,
                    "spectral_radius": controller.spectral_radius, "rate_hz": used.rate_hz,
                    "delay_ticks": args.delay, "loss": args.loss, "replans": planned.replans,
                    "s_perp_dips": dips, "certified": maneuver.certified,
                    **{f"maneuver_{k}": v for k, v in summary.items()},
                })
                progress.advance()
    progress.close()
    print("\n".join(lines))
    print(f"\nideal double integrators, telemetry delay {args.delay} tick(s), loss {args.loss:.0%}; "
          f"δpf over t > 10 s; clear / hull = obstacle distance of the vehicle centres / of their convex "
          f"hull;\n* = default law (target: followers track G p̂_l, so no stress feedback is closed over the "
          f"delayed link and the full gains\nare stable; consensus and feedforward close it and must be "
          f"derated at this rate)")
    header = (f"{'mission':15s} {'shape':8s} {'law':12s} {'gains kp/kv':>11s} {'ρ':>6s} {'ok':>3s} "
              f"{'peak δpf':>9s} {'mean δpf':>9s} {'peak cmd':>9s} {'clear m':>8s} {'hull m':>7s} "
              f"{'sep m':>6s} {'T s':>6s}"
              "  why")
    print(header)
    print("-" * len(header))
    for r in records:
        if r["max_dpf_m"] is None:
            continue
        star = "*" if r["is_default_law"] else " "
        print(f"{r['mission']:15s} {r['shape_mode']:8s} {r['follower_law'] + star:12s} "
              f"{r['follower_kp']:5.3g}/{r['follower_kv']:<5.3g} {r['spectral_radius']:6.4f} "
              f"{'yes' if r['success'] else 'NO':>3s} {_fmt(r['max_dpf_m']):>9s} {_fmt(r['mean_dpf_m']):>9s} "
              f"{_fmt(r['max_dpf_cmd_m']):>9s} {_fmt(r['min_clearance_m']):>8s} "
              f"{_fmt(r['min_footprint_clearance_m']):>7s} "
              f"{_fmt(r['min_separation_m'], 2):>6s} {r['duration_s']:6.1f}  {r['reason']}")
    if any(r["shape_mode"] == "paper" for r in records):
        print("\npaper = the paper-faithful baseline (docs/algorithms.md §5.6: uniform scale, planner "
              "inflated by r_safe only); "
              "its footprint is NOT\ncertified, so its collisions are expected: they are what corridor "
              "mode's certificate removes. Its scale floor keeps d_sep, so it cannot\nsqueeze through gaps "
              "narrower than 0.8 x the nominal width (the stair junctions need 0.61): uniform scaling "
              "trades separation for clearance.")
    if args.json is not None:
        clean = [_finite_or_none(r) for r in records]
        args.json.write_text(json.dumps(clean, indent=1, allow_nan=False), encoding="utf-8")
        print(f"\n{len(records)} records written to {args.json}")
    default_runs = [r for r in records if r["is_default_law"] and r["shape_mode"] == "corridor"]
    return 0 if all(r["success"] for r in default_runs) else 1


def _finite_or_none(record: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN/inf: non-finite numbers become null."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}
