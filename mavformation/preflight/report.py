"""The preflight verdict as values: one `Check` per item and vehicle, the fleet's go / no-go, and the two
ways it is shown — a table for the flight engineer and JSON for tools.

JSON (`PreflightReport.as_dict`) is exactly
`{"go": bool, "vehicles": [{"sysid", "go", "checks": [{"name", "ok", "value", "detail"}]}]}`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, slots=True)
class Check:
    """One verdict: `value` is what was measured or read (a short string), `detail` why it passes or not."""

    name: str
    ok: bool
    value: str
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "ok": self.ok, "value": self.value, "detail": self.detail}


@dataclass(frozen=True, slots=True)
class VehicleReport:
    sysid: int
    checks: tuple[Check, ...]

    @property
    def go(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def as_dict(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "go": self.go, "checks": [c.as_dict() for c in self.checks]}


@dataclass(frozen=True, slots=True)
class PreflightReport:
    vehicles: tuple[VehicleReport, ...]
    wall_s: float = 0.0  # ground seconds the checks took (shown, not part of the JSON schema)

    @property
    def go(self) -> bool:
        return bool(self.vehicles) and all(v.go for v in self.vehicles)

    def as_dict(self) -> dict[str, Any]:
        return {"go": self.go, "vehicles": [v.as_dict() for v in self.vehicles]}

    def write_json(self, path: Path) -> None:
        path.write_text(json.dumps(self.as_dict(), indent=2) + "\n", encoding="utf-8")

    def reason(self) -> str:
        """One line: "preflight go" or the no-go vehicles with their failed checks."""
        if self.go:
            return f"preflight go ({len(self.vehicles)} vehicles)"
        bad = "; ".join(f"sysid {v.sysid}: " + ", ".join(f"{c.name} ({c.detail})" for c in v.failed())
                        for v in self.vehicles if not v.go)
        return f"preflight NO-GO: {bad}"

    def table(self) -> str:
        """Check names down, sysids across: each cell the value, `!` in front of a failed one; then the
        details of every failure."""
        if not self.vehicles:
            return "no vehicles"
        names: list[str] = []
        for v in self.vehicles:
            names += [c.name for c in v.checks if c.name not in names]
        cells = {(v.sysid, c.name): ("" if c.ok else "! ") + c.value for v in self.vehicles for c in v.checks}
        heads = [f"sysid {v.sysid}" for v in self.vehicles]
        widths = [max(len(h), *(len(cells.get((v.sysid, n), "-")) for n in names))
                  for h, v in zip(heads, self.vehicles, strict=True)]
        first = max(len("check"), *(len(n) for n in names))
        lines = ["  ".join(["check".ljust(first),
                            *(h.ljust(w) for h, w in zip(heads, widths, strict=True))]).rstrip()]
        for n in names:
            row = [cells.get((v.sysid, n), "-").ljust(w) for v, w in zip(self.vehicles, widths, strict=True)]
            lines.append("  ".join([n.ljust(first), *row]).rstrip())
        verdicts = ["GO" if v.go else "NO-GO" for v in self.vehicles]
        lines.append("  ".join(["verdict".ljust(first),
                                *(t.ljust(w) for t, w in zip(verdicts, widths, strict=True))]).rstrip())
        for v in self.vehicles:
            lines += [f"  sysid {v.sysid} {c.name}: {c.detail}" for c in v.failed()]
        lines.append(f"{'GO' if self.go else 'NO-GO'}: {sum(v.go for v in self.vehicles)} of "
                     f"{len(self.vehicles)} vehicles ready ({self.wall_s:.2f} s)")
        return "\n".join(lines)
