"""The sweep's cases: the Cartesian product missions x maps x seeds x grid, each with a stable id.

A case id is a hash of what the case runs (kind, mission file, map, seed, its grid settings), not of its
position in the product, so adding a grid value or a seed keeps every existing id: a re-run into the same
folder finds the finished cases and runs only the new ones.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from dataclasses import dataclass
from typing import Any

from mavformation.sweep.spec import GridValue, Kind, SweepSpec


@dataclass(frozen=True, slots=True)
class Case:
    case_id: str
    kind: Kind
    mission: str  # the mission file relative to the spec's folder (ids survive moving the folder)
    mission_path: str  # absolute
    map_index: int | None
    seed: int
    settings: tuple[tuple[str, GridValue], ...]  # (option dest, value) in the spec's grid order

    def fields(self) -> dict[str, Any]:
        """The case's identifying columns of its result row (grid keys under their own names)."""
        return {"case_id": self.case_id, "kind": self.kind, "mission": self.mission, "map": self.map_index,
                "seed": self.seed, **dict(self.settings)}


def case_id(kind: str, mission: str, map_index: int | None, seed: int,
            settings: tuple[tuple[str, GridValue], ...]) -> str:
    key = json.dumps([kind, mission, map_index, seed, sorted(settings)], separators=(",", ":"))
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def expand(spec: SweepSpec) -> list[Case]:
    keys = [key for key, _ in spec.grid]
    maps: tuple[int | None, ...] = spec.maps or (None,)
    out = []
    for mission, map_index, seed, values in itertools.product(
            spec.missions, maps, spec.seeds, itertools.product(*(v for _, v in spec.grid))):
        settings = tuple(zip(keys, values, strict=True))
        label = os.path.relpath(mission, spec.source.resolve().parent)
        out.append(Case(case_id(spec.kind, label, map_index, seed, settings), spec.kind, label,
                        str(mission), map_index, seed, settings))
    return out
