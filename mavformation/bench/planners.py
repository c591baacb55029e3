"""Planner benchmark: the paper's Table 1 protocol, the U-trap and the stair corridor (docs/algorithms.md §8).

dense:          BI-RRT vs BI-APF-RRT on the 20 random maps; map k uses default_rng([k, planner_id]) with
                BI-RRT = 0, BI-APF-RRT = 1 (§8.4).
u_trap, stair_corridor: pure APF, BI-RRT and BI-APF-RRT with planner seeds 0..N-1 on the fixed map.
clutter:        the scale case, not part of `all`: one seeded map of `--obstacles` (500) obstacles drawn by
                the same generator as the random maps, over a square region grown to keep their density.

Times (time.perf_counter, ms): setup = free-space construction + the gridded APF field, once per map;
plan = the planner call alone (§2.4); post = shortcut + tightening + certified smoothing + tape;
total = plan + post; with --repeat R each time is the fastest of R identical runs. Lengths: raw (tree
path), pruned, tape; optimal = the visibility-graph reference of `planning/optimal.py` (a feasible path,
<= ~0.1% above the true optimum), opt = the time it took. `--json` writes one record per run;
`--markdown` writes the table (with the paper's Table 1 and the command that produced it) for a README or a
closing note. An
`ompl-rrtconnect` row (OMPL's RRTConnect through the same collision model, see `ompl_rrtconnect.py`)
runs on every family when the optional `ompl` package is installed (`--no-ompl` skips it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import numpy as np

from mavformation.bench.ompl_rrtconnect import NAME as OMPL_NAME
from mavformation.bench.ompl_rrtconnect import OmplRrtConnect
from mavformation.bench.ompl_rrtconnect import available as ompl_available
from mavformation.config import PlannerConfig, PlannerName
from mavformation.errors import MavformationError
from mavformation.mission import Mission, load_mission, parse_mission
from mavformation.planning import RepulsionField, repulsion_field
from mavformation.planning.optimal import optimal_path
from mavformation.planning.pipeline import PlannedTape, plan_tape, tape_of
from mavformation.planning.smoothing import polyline_length
from mavformation.progress import Progress
from mavformation.world import FreeSpace

FAMILIES = {"dense": "random_dense.toml", "u_trap": "u_trap.toml", "stair_corridor": "stair_corridor.toml"}
CLUTTER = "clutter"
CLUTTER_OBSTACLES = 500
PLANNER_IDS: dict[PlannerName, int] = {"bi-rrt": 0, "bi-apf-rrt": 1}
PAPER_TABLE1 = {"bi-rrt": (680.0, 956, 174.0), "bi-apf-rrt": (460.0, 711, 150.0)}  # ms, iterations, m


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--family", choices=(*FAMILIES, CLUTTER, "all"), default="all",
                        help="all = the paper's three families; clutter = one large generated map (scale)")
    parser.add_argument("--obstacles", type=int, default=CLUTTER_OBSTACLES,
                        help=f"obstacles of the clutter map (default {CLUTTER_OBSTACLES})")
    parser.add_argument("--seeds", type=int, default=20, help="maps (dense) or planner seeds per family")
    parser.add_argument("--json", type=Path, help="write one JSON record per run to this file")
    parser.add_argument("--markdown", type=Path,
                        help="write the table (and the paper's Table 1 beside it) as markdown to this file")
    parser.add_argument("--connect-mode", choices=("greedy", "single", "threshold"),
                        help="override planner.connect_mode (the §8.4 sensitivity study uses threshold)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="run each case R times and report the fastest time of each stage (same seed,"
                             " same result; damps the noise of a shared machine)")
    parser.add_argument("--step", type=float, help="override planner.step_m of the RRT planners")
    parser.add_argument("--no-ompl", dest="ompl", action="store_false",
                        help="skip the ompl-rrtconnect row even when the optional ompl package is installed")
    parser.add_argument("--missions", type=Path, default=Path(__file__).resolve().parents[2] / "missions",
                        help="folder holding the scenario files")


def clutter_mission(folder: Path, count: int = CLUTTER_OBSTACLES) -> Mission:
    """A seeded world of `count` obstacles: random_dense.toml's generator and settings (the §8.4
    distributions, gaps and keep-outs) over a square region scaled to its density of 18 per 100 x 100 m,
    start and goal on opposite corners. The same count always gives the same map."""
    if count < 1:
        raise MavformationError(f"--obstacles {count}: must be >= 1")
    source = folder / FAMILIES["dense"]
    with source.open("rb") as f:
        data = tomllib.load(f)
    side = round(100.0 * math.sqrt(count / 18.0), 1)
    data["name"] = f"clutter_{count}"
    data["world"]["bounds"] = [-10.0, side + 10.0, -10.0, side + 10.0]
    data["world"]["random"].update(count=count, region=[0.0, side, 0.0, side], maps=1)
    data["goal"] = [side, side]
    return parse_mission(data, f"{source} (scaled to {count} obstacles)")


def _cases(family: str, folder: Path, n: int, ompl: bool,
           obstacles: int = CLUTTER_OBSTACLES) -> Iterator[tuple[int | None, Mission, list[tuple[str, int]]]]:
    """(map index, mission, [(planner, seed)]) per map of a family."""
    if family == CLUTTER:
        planners = ("bi-rrt", "bi-apf-rrt", *([OMPL_NAME] if ompl else []))
        yield None, clutter_mission(folder, obstacles), [(p, s) for p in planners for s in range(n)]
        return
    path = folder / FAMILIES[family]
    if family == "dense":
        for k in range(n):
            names: list[str] = [*PLANNER_IDS, *([OMPL_NAME] if ompl else [])]
            yield k, load_mission(path, map_index=k), [(p, k) for p in names]
    else:
        planners = ("apf", "bi-rrt", "bi-apf-rrt", *([OMPL_NAME] if ompl else []))
        runs = [(p, s) for p in planners for s in range(n)]
        yield None, load_mission(path), runs


def _rng(family: str, planner: PlannerName, seed: int) -> np.random.Generator:
    if family == "dense":
        return np.random.default_rng([seed, PLANNER_IDS[planner]])
    return np.random.default_rng(seed)


def run_family(family: str, folder: Path, n: int, progress: Progress, *, overrides: dict[str, Any],
               repeat: int, ompl: OmplRrtConnect | None = None,
               obstacles: int = CLUTTER_OBSTACLES) -> list[dict[str, Any]]:
    records: list[dict[str, Any]] = []
    for map_index, mission, runs in _cases(family, folder, n, ompl is not None, obstacles):
        case = _setup(family, map_index, mission)
        for planner, seed in runs:
            # the OMPL row is post-processed like an RRT planner's path (algorithm only selects that)
            algorithm = cast(PlannerName, "bi-rrt" if planner == OMPL_NAME else planner)
            config = dataclasses.replace(mission.planner, algorithm=algorithm,
                                         **(overrides if planner != "apf" else {}))
            records.append(_run(case, config, seed, repeat, planner=planner, ompl=ompl))
            progress.advance()
    return records


def plan_record(family: str, mission: Mission, config: PlannerConfig, seed: int, *,
                raw: bool = False) -> dict[str, Any]:
    """One run of the protocol as its own case (a sweep's plan case): setup, plan and the optimal
    reference of `mission`, then the bench record of `config` with `seed`."""
    return _run(_setup(family, mission.map_index, mission), config, seed, 1, planner=config.algorithm,
                ompl=None, raw=raw)


def _setup(family: str, map_index: int | None, mission: Mission) -> _Case:
    """The per-map work shared by its runs: free space, APF field, optimal reference."""
    t0 = time.perf_counter()
    space = mission.free_space()
    field = repulsion_field(space, mission.planner)
    setup_ms = 1e3 * (time.perf_counter() - t0)
    optimum = optimal_path(space, mission.start_xy_m, mission.goal_xy_m, clock=time.perf_counter)
    return _Case(family, map_index, mission, space, field, setup_ms, optimum.length_m,
                 1e3 * optimum.elapsed_s)


@dataclasses.dataclass(frozen=True, slots=True)
class _Case:
    family: str
    map_index: int | None
    mission: Mission
    space: FreeSpace
    field: RepulsionField
    setup_ms: float
    optimal_m: float
    optimal_ms: float


def _plan(case: _Case, config: PlannerConfig, seed: int, planner: str,
          ompl: OmplRrtConnect | None, *, raw: bool = False) -> PlannedTape:
    mission, space = case.mission, case.space
    if planner == OMPL_NAME and ompl is not None:
        result = ompl.plan(space, mission.start_xy_m, mission.goal_xy_m, step_m=config.step_m,
                           time_limit_s=config.time_limit_s, clock=time.perf_counter)
        return tape_of(result, space, config, time.perf_counter)
    return plan_tape(space, mission.start_xy_m, mission.goal_xy_m, config,
                     _rng(case.family, config.algorithm, seed), time.perf_counter, field=case.field, raw=raw)


def _run(case: _Case, config: PlannerConfig, seed: int, repeat: int, *, planner: str,
         ompl: OmplRrtConnect | None, raw: bool = False) -> dict[str, Any]:
    family, space = case.family, case.space
    runs = [_plan(case, config, seed, planner, ompl, raw=raw) for _ in range(repeat)]
    out = runs[0]  # our planners: every repeat is the same computation (same seed), only times differ

    def fastest(stage: str) -> float:
        return 1e3 * min(float(getattr(o, stage)) for o in runs)

    r = out.result
    tape = out.tape
    plan_ms = 1e3 * min(o.result.elapsed_s for o in runs)
    post_ms = fastest("postproc_s")
    return {
        "family": family, "map": case.map_index, "seed": seed, "planner": planner,
        "success": r.succeeded, "status": r.status.value, "setup_ms": case.setup_ms,
        "plan_ms": plan_ms, "post_ms": post_ms, "total_ms": plan_ms + post_ms,
        "prune_ms": fastest("prune_s"), "smooth_ms": fastest("smooth_s"), "tape_ms": fastest("tape_s"),
        "plan_prune_smooth_ms": plan_ms + fastest("prune_s") + fastest("smooth_s"), "repeats": repeat,
        "iterations": None if planner == OMPL_NAME else r.iterations, "nodes": r.nodes,
        "collision_checks": r.collision_checks,
        "connect_steps": r.connect_steps, "length_raw_m": r.length_m,
        "length_pruned_m": polyline_length(out.pruned_xy_m) if out.pruned_xy_m.shape[0] > 1 else None,
        "length_tape_m": tape.length_m if tape is not None else None, "optimal_m": case.optimal_m,
        "optimal_ms": case.optimal_ms, "obstacles": len(case.mission.world.obstacles),
        "min_clearance_m": float(tape.clearance_m.min()) if tape is not None else None,
        "inflation_m": space.rho_m, "certificate": tape.certificate if tape is not None else None,
        "repair_rounds": out.repair_rounds,
        "stall_xy_m": r.stall_xy_m.tolist() if r.stall_xy_m is not None else None,
    }


def _median(rows: list[dict[str, Any]], key: str) -> float:
    vals = [float(r[key]) for r in rows if r[key] is not None]
    return float(np.median(vals)) if vals else math.nan


def _ratio(rows: list[dict[str, Any]]) -> tuple[float, float]:
    vals = [r["length_tape_m"] / r["optimal_m"] for r in rows if r["success"]]
    return (float(np.median(vals)), float(np.max(vals))) if vals else (math.nan, math.nan)


# (header, unit, record key, format, over successful runs only)
_COLUMNS = (("setup", "ms", "setup_ms", "8.1f", False), ("plan", "ms", "plan_ms", "7.2f", True),
            ("prune", "ms", "prune_ms", "7.2f", True), ("smooth", "ms", "smooth_ms", "7.2f", True),
            ("tape", "ms", "tape_ms", "8.2f", True), ("p+p+s", "ms", "plan_prune_smooth_ms", "8.2f", True),
            ("total", "ms", "total_ms", "8.2f", True), ("iter", "", "iterations", "6.0f", False),
            ("nodes", "", "nodes", "6.0f", False), ("L_raw", "m", "length_raw_m", "7.1f", True),
            ("L_prun", "m", "length_pruned_m", "7.1f", True), ("L_tape", "m", "length_tape_m", "7.1f", True),
            ("L_opt", "m", "optimal_m", "7.1f", False), ("opt", "ms", "optimal_ms", "8.1f", False))


def _groups(records: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["family"], r["planner"]), []).append(r)
    return groups


def _certificates(rows: list[dict[str, Any]]) -> str:
    """'hull:18 sampled:2': how many tapes got each certificate kind."""
    kinds = [r["certificate"] for r in rows if r["certificate"] is not None]
    return " ".join(f"{k}:{kinds.count(k)}" for k in sorted(set(kinds)))


def _relative(records: list[dict[str, Any]]) -> dict[str, list[tuple[str, float]]]:
    """Per family: (label, % change of the BI-APF-RRT median relative to the BI-RRT median)."""
    out: dict[str, list[tuple[str, float]]] = {}
    for family in dict.fromkeys(r["family"] for r in records):
        a = [r for r in records if r["family"] == family and r["planner"] == "bi-apf-rrt" and r["success"]]
        b = [r for r in records if r["family"] == family and r["planner"] == "bi-rrt" and r["success"]]
        if a and b:
            out[family] = [(label, 100.0 * (_median(a, key) / _median(b, key) - 1.0))
                           for label, key in (("iterations", "iterations"), ("plan time", "plan_ms"),
                                              ("L_raw", "length_raw_m"), ("L_tape", "length_tape_m"))]
    return out


_PAPER_LINE = ("paper Table 1 (MATLAB, 20-run means): BI-RRT 0.68 s, 956 it, 174 m; BI-APF-RRT 0.46 s,"
               " 711 it, 150 m -> iterations -25.6%, time -32.3%, length -13.7%")


def format_table(records: list[dict[str, Any]]) -> str:
    width = [int(fmt.split(".")[0]) for *_, fmt, _ in _COLUMNS]
    heads = "".join(f"{c[0]:>{w}}" for c, w in zip(_COLUMNS, width, strict=True))
    head = f"{'family':<15}{'planner':<16}{'succ':>6}{heads}{'ratio':>7}{'max':>7}{'clr_min':>8}  certs"
    units = "".join(f"{c[1]:>{w}}" for c, w in zip(_COLUMNS, width, strict=True))
    units = f"{'':<37}{units}{'med':>7}{'':>7}{'m':>8}"
    lines = ["medians over successful runs (all runs for a planner that never succeeds); p+p+s = plan +"
             " prune + smooth; total = plan + all post-processing; ratio = L_tape / L_opt (median, max)",
             head, units]
    for (family, planner), rows in _groups(records).items():
        ok = [r for r in rows if r["success"]] or rows  # a planner that never succeeds: all its runs
        med, worst = _ratio(rows)
        clr = min((r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None), default=math.nan)
        cells = "".join(f"{_median(ok if only_ok else rows, key):{fmt}}"
                        for *_, key, fmt, only_ok in _COLUMNS)
        kinds = _certificates(rows)
        lines.append(f"{family:<15}{planner:<16}{sum(r['success'] for r in rows):>3}/{len(rows):<2}{cells}"
                     f"{med:>7.3f}{worst:>7.3f}{clr:>8.3f}  {kinds}")
        stalls = [r["stall_xy_m"] for r in rows if r["stall_xy_m"] is not None]
        if stalls:
            x, y = np.median(np.asarray(stalls), axis=0)
            lines.append(f"{'':<31}{len(stalls)} runs stalled/blocked; median stall point ({x:.2f}, {y:.2f})"
                         f" after {_median(rows, 'iterations'):.0f} steps")
    lines.append("")
    lines.append("BI-APF-RRT relative to BI-RRT (medians; negative = BI-APF-RRT smaller)")
    for family, parts in _relative(records).items():
        lines.append(f"  {family:<15}" + "  ".join(f"{label} {pct:+.1f}%" for label, pct in parts))
    lines.append(_PAPER_LINE)
    return "\n".join(lines)


# (header, record key, format) of the markdown table: the Table 1 columns plus the timing split
_MD_COLUMNS = (("plan ms", "plan_ms", ".2f"), ("plan+post ms", "total_ms", ".2f"),
               ("iterations", "iterations", ".0f"), ("nodes", "nodes", ".0f"),
               ("L_raw m", "length_raw_m", ".1f"), ("L_tape m", "length_tape_m", ".1f"),
               ("L_opt m", "optimal_m", ".1f"))


def _cell(value: float, fmt: str) -> str:
    return "-" if math.isnan(value) else f"{value:{fmt}}"  # e.g. OMPL reports no iteration count


def format_markdown(records: list[dict[str, Any]], command: str) -> str:
    """Table 1 as markdown (medians; the same numbers as the text table), with the command that made it."""
    head = ["family", "planner", "success", *(c[0] for c in _MD_COLUMNS), "L_tape/L_opt (med, max)",
            "certificates"]
    lines = [f"Measured with `{command}` (medians over successful runs).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (family, planner), rows in _groups(records).items():
        ok = [r for r in rows if r["success"]] or rows
        med, worst = _ratio(rows)
        cells = [family, planner, f"{sum(r['success'] for r in rows)}/{len(rows)}",
                 *(_cell(_median(ok, key), fmt) for _, key, fmt in _MD_COLUMNS),
                 f"{med:.3f}, {worst:.3f}", _certificates(rows) or "-"]
        lines.append("| " + " | ".join(cells) + " |")
    relative = _relative(records)
    if relative:
        lines += ["", "BI-APF-RRT relative to BI-RRT (medians; negative = BI-APF-RRT smaller):", ""]
        lines += [f"- {family}: " + ", ".join(f"{label} {pct:+.1f}%" for label, pct in parts)
                  for family, parts in relative.items()]
    lines += ["", "| paper Table 1 (MATLAB, 20-run means) | planning time (s) | iterations | length (m) |",
              "|---|---|---|---|",
              *(f"| {name.upper()} | {ms / 1e3:.2f} | {it} | {m:.0f} |"
                for name, (ms, it, m) in PAPER_TABLE1.items()),
              ""]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1 or args.repeat < 1:
        raise SystemExit("--seeds and --repeat must be >= 1")
    for option, path in (("--json", args.json), ("--markdown", args.markdown)):
        if path is not None and not path.parent.is_dir():  # fail before the run, not after it
            raise MavformationError(f"{option} {path}: the folder {path.parent} does not exist")
    families = list(FAMILIES) if args.family == "all" else [args.family]
    ompl = OmplRrtConnect(seed=1) if args.ompl and ompl_available() else None
    extra = 1 if ompl is not None else 0
    total = sum(args.seeds * ((len(PLANNER_IDS) if f in ("dense", CLUTTER) else 3) + extra) for f in families)
    overrides: dict[str, Any] = {}
    if args.connect_mode is not None:
        overrides["connect_mode"] = args.connect_mode
    if args.step is not None:
        overrides["step_m"] = args.step
    records: list[dict[str, Any]] = []
    with Progress(total, "bench planners") as progress:
        for family in families:
            records.extend(run_family(family, args.missions, args.seeds, progress, overrides=overrides,
                                      repeat=args.repeat, ompl=ompl, obstacles=args.obstacles))
    if overrides:
        print(f"planner overrides for the RRT planners: {overrides}")
    if args.repeat > 1:
        print(f"times: fastest of {args.repeat} identical repeats per run")
    print(format_table(records))
    if args.markdown is not None:
        command = "mavformation bench planners " + " ".join(_argv_of(args))
        args.markdown.write_text(format_markdown(records, command.strip()), encoding="utf-8")
        print(f"markdown table written to {args.markdown}")
    if args.json is not None:
        args.json.write_text(json.dumps(records, indent=1), encoding="utf-8")
        print(f"{len(records)} records written to {args.json}")
    return 0 if all(r["success"] for r in records if r["planner"] in PLANNER_IDS) else 1


def _argv_of(args: argparse.Namespace) -> list[str]:
    """The options that change the numbers, as they would be typed (for the markdown's caption)."""
    out = [f"--family {args.family}", f"--seeds {args.seeds}"]
    if args.family == CLUTTER:
        out.append(f"--obstacles {args.obstacles}")
    if args.repeat > 1:
        out.append(f"--repeat {args.repeat}")
    if args.connect_mode is not None:
        out.append(f"--connect-mode {args.connect_mode}")
    if args.step is not None:
        out.append(f"--step {args.step}")
    return out
