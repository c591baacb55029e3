"""`mavformation sweep SPEC.toml --out DIR`: a Monte Carlo sweep of plans or flights on Dask.

The spec names missions, maps, seeds and a grid of `fly` / `plan` options (see missions/sweeps/); the
sweep runs their Cartesian product, one case per Dask task, on a LocalCluster of `--workers` processes
(default: one per core) or on an existing cluster (`--scheduler tcp://HOST:PORT`). Rows go to
DIR/results.parquet as cases finish, the per-setting table to summary.md there. Running the same spec into
the same DIR again runs only the cases not in results.parquet yet. Flight cases run at speed-up 10 in
lockstep unless the grid sets `speedup`, without a Rerun recording unless `--record`, and end once every
vehicle confirmed LAND at the goal unless `--wait-landed`.
Exit code 0 when every case ran and no flight breached the separation, 1 otherwise, 2 for a bad spec.
Needs the `distributed` extra: pip install 'mavformation[distributed]'.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mavformation.errors import MavformationError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("sweep", help="run a Monte Carlo sweep of plans or flights on Dask",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", type=Path, help="sweep spec (TOML)")
    parser.add_argument("--out", type=Path, required=True,
                        help="results folder (created; resumed if it exists)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive,
                       help="LocalCluster worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this existing Dask cluster")
    parser.add_argument("--runs-dir", type=Path,
                        help="keep each flight's run directory as RUNS_DIR/<case id> (default: none kept)")
    parser.add_argument("--record", action="store_true",
                        help="flights also save flight.rrd in their run directory (needs --runs-dir)")
    parser.add_argument("--wait-landed", action="store_true",
                        help="flights wait for touchdown after the goal, as fly does (default: they end "
                             "once every vehicle confirmed LAND)")
    parser.set_defaults(handler=run)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    from mavformation.sweep import require_distributed  # noqa: PLC0415

    require_distributed()
    from mavformation.sweep.cases import expand  # noqa: PLC0415
    from mavformation.sweep.execute import run_cases  # noqa: PLC0415
    from mavformation.sweep.results import ResultStore  # noqa: PLC0415
    from mavformation.sweep.run_case import FlightSettings  # noqa: PLC0415
    from mavformation.sweep.spec import load_spec  # noqa: PLC0415
    from mavformation.sweep.summary import table, write_summary  # noqa: PLC0415

    if args.record and args.runs_dir is None:
        raise MavformationError("sweep: --record needs --runs-dir (the recordings live in the run "
                                "directories)")
    spec = load_spec(args.spec)
    cases = expand(spec)
    args.out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(args.out)
    ids = {case.case_id for case in cases}
    finished = len(ids & store.done_ids())
    print(f"sweep {args.spec}: {len(cases)} {spec.kind} cases, {finished} already in "
          f"{store.path}, running {len(cases) - finished}")
    runs_dir = str(args.runs_dir.resolve()) if args.runs_dir is not None else None
    run_cases(cases, store, workers=args.workers, scheduler=args.scheduler,
              flights=FlightSettings(runs_dir, args.record, args.wait_landed))
    rows = [row for row in store.rows if row["case_id"] in ids]
    grid_keys = [key for key, _ in spec.grid]
    print("\n".join(table(rows, grid_keys)))
    path = write_summary(args.out, rows, grid_keys, title=f"Sweep {args.spec.name} ({spec.kind})")
    print(f"results: {store.path}\nsummary: {path}")
    errored = sum(row.get("error") is not None for row in rows)
    breaches = sum(bool(row.get("separation_breach")) for row in rows)
    return 0 if errored == 0 and breaches == 0 else 1
