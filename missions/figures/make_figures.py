"""Regenerate the viewer screenshots of the shipped missions: `python missions/figures/make_figures.py`.

For every `missions/*.toml` it flies the mission against the built-in simulator (speed-up 4, the
flight bench's setting), then opens the flight's `flight.rrd` with its `flight.rbl` in a headless
Rerun viewer, pauses it at the middle of the flight and saves `<mission>_viewer.png` here, plus the
`mavformation report` figures of the U-trap. Needs a Vulkan driver (Debian: mesa-vulkan-drivers) and
the report extra (matplotlib); about a minute per mission. `--missions NAME ...` picks some;
`--keep DIR` keeps the run directories.
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import sys
import tempfile
from pathlib import Path

from mavformation.runtime.session import FlyRequest, fly_mission
from mavformation.runtime.simproc import SimOptions
from mavformation.telemetry.report import write_report
from mavformation.telemetry.screenshot import at_time
from mavformation.telemetry.stream import blueprint_path

HERE = Path(__file__).resolve().parent
MISSIONS = HERE.parent


def figure(mission: Path, runs: Path) -> Path:
    """Fly `mission`, screenshot its recording at mid-flight; the PNG's path."""
    print(f"{mission.stem}: flying at speed-up 4 ...", file=sys.stderr, flush=True)
    result = asyncio.run(fly_mission(FlyRequest(mission_path=mission, sim=SimOptions(speedup=4.0),
                                                out=runs / mission.stem)))
    summary = result.summary
    if not summary["success"]:
        raise SystemExit(f"{mission.stem}: the flight failed ({summary['reason']}); no figure")
    rrd = Path(summary["files"]["rrd"])
    middle = round(float(summary["sim_duration_s"]) / 2.0)
    out = HERE / f"{mission.stem}_viewer.png"
    print(f"{mission.stem}: screenshot at t = {middle} s", file=sys.stderr, flush=True)
    at_time([rrd, blueprint_path(rrd)], out, middle)
    if mission.stem == "u_trap":
        for made in write_report(result.run_dir):
            if made.suffix == ".png":
                shutil.copy(made, HERE / f"u_trap_report_{made.stem}.png")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--missions", nargs="+", default=None, help="mission names (default: all)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the run directories here")
    args = parser.parse_args()
    missions = sorted(MISSIONS.glob("*.toml"))
    if args.missions:
        missions = [m for m in missions if m.stem in args.missions]
    with tempfile.TemporaryDirectory(prefix="mavformation-figures-") as tmp:
        runs = args.keep or Path(tmp)
        for mission in missions:
            print(figure(mission, runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
