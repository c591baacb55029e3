"""`mavformation report DIR` of a sweep folder: the distributions as figures (matplotlib, `report` extra).

dpf_vs_loss.png (flight sweeps): each flight's peak δpf after settling against the link loss it flew
with, one colour per follower law — every case as a dot, the median joined by a line, the p95 as a
dashed one. success_vs_map.png: the success rate per map, one bar group per mission (plan and flight
sweeps). The settings come from the rows' own `settings.*` columns (what each flight really used, grid
or mission default), so a sweep that does not vary the loss or the law still gets its one point.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mavformation.errors import MavformationError
from mavformation.sweep.results import RESULTS_FILE, read_rows
from mavformation.telemetry.report import _pyplot

DPF_FIGURE = "dpf_vs_loss.png"
SUCCESS_FIGURE = "success_vs_map.png"


def write_sweep_figures(folder: Path) -> list[Path]:
    rows = read_rows(folder / RESULTS_FILE)
    if not rows:
        raise MavformationError(f"report: {folder / RESULTS_FILE} has no rows")
    plt = _pyplot()
    out = [_success_vs_map(plt, rows, folder / SUCCESS_FIGURE)]
    flown = [r for r in rows if r.get("kind") == "flight" and r.get("max_dpf_m") is not None]
    if flown:
        out.insert(0, _dpf_vs_loss(plt, flown, folder / DPF_FIGURE))
    return out


def _dpf_vs_loss(plt: Any, rows: list[dict[str, Any]], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 5))
    laws = sorted({str(r.get("settings.follower_law")) for r in rows})
    for k, law in enumerate(laws):
        mine = [r for r in rows if str(r.get("settings.follower_law")) == law]
        color = f"C{k}"
        x = np.array([float(r.get("settings.loss") or 0.0) for r in mine])
        y = np.array([float(r["max_dpf_m"]) for r in mine])
        ax.scatter(x, y, s=12, alpha=0.4, color=color)
        losses = np.unique(x)
        ax.plot(losses, [np.median(y[x == v]) for v in losses], "-o", color=color, label=f"{law} median")
        ax.plot(losses, [np.quantile(y[x == v], 0.95) for v in losses], "--", color=color, label=f"{law} p95")
    ax.set_xlabel("datagram loss each way")
    ax.set_ylabel("peak δpf after settling (m)")
    ax.set_title(f"formation error vs link loss ({len(rows)} flights)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _success_vs_map(plt: Any, rows: list[dict[str, Any]], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    missions = sorted({str(r.get("mission")) for r in rows})
    maps = sorted({r.get("map") for r in rows}, key=lambda m: -1 if m is None else int(m))
    width = 0.8 / len(missions)
    for k, mission in enumerate(missions):
        rates = []
        for m in maps:
            mine = [r for r in rows if str(r.get("mission")) == mission and r.get("map") == m]
            rates.append(100.0 * sum(bool(r.get("success")) for r in mine) / len(mine) if mine else np.nan)
        ax.bar(np.arange(len(maps)) + k * width, rates, width, label=Path(mission).stem)
    ax.set_xticks(np.arange(len(maps)) + 0.4 - width / 2, ["default" if m is None else str(m) for m in maps])
    ax.set_xlabel("map")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"success per map ({len(rows)} cases)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
