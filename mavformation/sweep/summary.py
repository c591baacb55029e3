"""summary.md in the sweep folder: the per-setting table of a sweep (one row per mission x grid setting,
over its maps and seeds).

Columns: cases, success rate, errored cases (the case raised or its worker died), separation breaches
(flights whose reported positions came closer than `formation.separation_m`: must be 0), the
distribution over cases of each flight's peak δpf after settling (`max_dpf_m`: median / p95 / max), and
the median planner time (`plan_ms`). Below the table: the errored cases and the flights that ran and
failed, each with its reason (a separation-guard abort is a failure there, not a breach: the vehicles kept
d_sep and hold).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

SUMMARY_FILE = "summary.md"


def setting_key(row: dict[str, Any], grid_keys: list[str]) -> tuple[Any, ...]:
    return (row.get("mission"), *(row.get(k) for k in grid_keys))


def _values(rows: list[dict[str, Any]], key: str) -> list[float]:
    out = []
    for row in rows:
        value = row.get(key)
        if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
            out.append(float(value))
    return out


def _fmt(values: list[float], q: float | None, digits: int = 2) -> str:
    if not values:
        return "-"
    value = float(np.max(values)) if q is None else float(np.quantile(values, q))
    return f"{value:.{digits}f}"


def table(rows: list[dict[str, Any]], grid_keys: list[str]) -> list[str]:
    """The markdown table's lines."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(setting_key(row, grid_keys), []).append(row)
    head = ["mission", *grid_keys, "cases", "success", "errors", "sep. breaches", "δpf med m", "δpf p95 m",
            "δpf max m", "plan ms med"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(groups, key=lambda k: tuple(str(v) for v in k)):
        group = groups[key]
        ok = sum(bool(r.get("success")) for r in group)
        errors = sum(r.get("error") is not None for r in group)
        flights = [r for r in group if r.get("kind") == "flight"]
        breaches = str(sum(bool(r.get("separation_breach")) for r in flights)) if flights else "-"
        dpf = _values(group, "max_dpf_m")
        rate = f"{ok}/{len(group)} ({100 * ok / len(group):.0f} %)"
        cells = [*(str(v) for v in key), str(len(group)), rate,
                 str(errors), breaches, _fmt(dpf, 0.5), _fmt(dpf, 0.95), _fmt(dpf, None),
                 _fmt(_values(group, "plan_ms"), 0.5, 1)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _where(row: dict[str, Any], grid_keys: list[str]) -> str:
    """map, seed and grid settings of a case, as `map 3, seed 2, loss 0.3`."""
    keys = [k for k in ("map", "seed") if row.get(k) is not None] + grid_keys
    return ", ".join(f"{k} {row.get(k)}" for k in keys)


def write_summary(folder: Path, rows: list[dict[str, Any]], grid_keys: list[str], *, title: str) -> Path:
    errors = [r for r in rows if r.get("error") is not None]
    lines = [f"# {title}", "", f"{len(rows)} cases; grid keys: {', '.join(grid_keys) or '(none)'}.",
             "δpf: each flight's peak formation error after settling (`max_dpf_m`), distributed over the"
             " setting's maps and seeds.", "", *table(rows, grid_keys), ""]
    if errors:
        lines += ["## Errored cases", "", *(f"- `{r['case_id']}`: {r.get('reason')}" for r in errors), ""]
    # flights that ran and failed (a guard abort, a timeout, a breach): which case, and the flight's reason
    failed = [r for r in rows
              if r.get("kind") == "flight" and r.get("error") is None and not r.get("success")]
    if failed:
        lines += ["## Failed flights", "", *(f"- `{r['case_id']}` ({_where(r, grid_keys)}): {r.get('reason')}"
                                            for r in failed), ""]
    path = folder / SUMMARY_FILE
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
