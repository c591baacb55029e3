"""Fleet files: which real vehicle flies which formation slot, and how to reach it (TOML).

```toml
[[vehicle]]
sysid = 1                                   # MAVLink system id (1..254), unique
endpoint = "serial:///dev/ttyUSB0?baud=57600"
flavour = "px4"                             # px4 | ardupilot | auto (default: from its HEARTBEAT)
slot = 0                                    # formation index (default: its place in this file)
```

Vehicles that name the same endpoint share it (one radio or router for several sysids), demultiplexed
by sysid. The slots of a fleet are exactly 0..N-1 for a mission of N vehicles; slot i is where
`formation.positions[i]` starts, so the formation order is the fleet's order by slot (it replaces the
mission's `vehicles.sysids`). `fly`, `preflight` (and mission upload) accept `--fleet FILE`.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavformation.bridge.endpoints import Endpoint
from mavformation.errors import MissionError

FLAVOURS = ("auto", "px4", "ardupilot")
_KEYS = ("sysid", "endpoint", "flavour", "slot")


@dataclass(frozen=True, slots=True)
class FleetVehicle:
    sysid: int
    endpoint: str
    flavour: str
    slot: int


@dataclass(frozen=True, slots=True)
class FleetFile:
    """A validated fleet file; `vehicles` in slot order."""

    source: str
    vehicles: tuple[FleetVehicle, ...]

    @property
    def sysids(self) -> list[int]:
        return [v.sysid for v in self.vehicles]

    @property
    def endpoints(self) -> list[str]:
        return [v.endpoint for v in self.vehicles]

    @property
    def flavours(self) -> list[str]:
        return [v.flavour for v in self.vehicles]

    @property
    def flavour(self) -> str:
        """The fleet's flavour if every vehicle names the same one, else "auto" (each from its HEARTBEAT)."""
        kinds = set(self.flavours)
        return kinds.pop() if len(kinds) == 1 else "auto"

    def require_count(self, count: int) -> None:
        """MissionError unless the fleet fills exactly the `count` slots of a mission."""
        if len(self.vehicles) != count:
            raise MissionError(self.source, "vehicle",
                               f"{len(self.vehicles)} vehicles for a mission of {count}")
        slots = [v.slot for v in self.vehicles]
        if slots != list(range(count)):
            raise MissionError(self.source, "vehicle.slot", f"slots must be 0..{count - 1}, one each", slots)


def _int(value: object, source: str, where: str, low: int, high: int) -> int:
    if type(value) is not int or not low <= value <= high:
        raise MissionError(source, where, f"must be an integer in {low}..{high}", value)
    return value


def _vehicle(raw: object, k: int, source: str) -> FleetVehicle:
    where = f"vehicle[{k}]"
    if not isinstance(raw, Mapping):
        raise MissionError(source, where, "must be a table")
    unknown = [key for key in raw if key not in _KEYS]
    if unknown:
        raise MissionError(source, f"{where}.{unknown[0]}", f"unknown key (allowed: {', '.join(_KEYS)})")
    for key in ("sysid", "endpoint"):
        if key not in raw:
            raise MissionError(source, f"{where}.{key}", "missing required key")
    endpoint = raw["endpoint"]
    try:
        Endpoint.parse(str(endpoint))
    except ValueError as exc:
        raise MissionError(source, f"{where}.endpoint", str(exc)) from None
    flavour = raw.get("flavour", "auto")
    if flavour not in FLAVOURS:
        raise MissionError(source, f"{where}.flavour", f"must be one of {', '.join(FLAVOURS)}", flavour)
    return FleetVehicle(sysid=_int(raw["sysid"], source, f"{where}.sysid", 1, 254), endpoint=str(endpoint),
                        flavour=str(flavour), slot=_int(raw.get("slot", k), source, f"{where}.slot", 0, 253))


def parse_fleet(data: Mapping[str, Any], source: str) -> FleetFile:
    unknown = [key for key in data if key != "vehicle"]
    if unknown:
        raise MissionError(source, unknown[0], "unknown key (a fleet file holds [[vehicle]] tables)")
    raw = data.get("vehicle")
    if not isinstance(raw, list) or not raw:
        raise MissionError(source, "vehicle", "needs at least one [[vehicle]] table")
    vehicles = [_vehicle(v, k, source) for k, v in enumerate(raw)]
    for key in ("sysid", "slot"):
        values = [getattr(v, key) for v in vehicles]
        twice = next((x for x in values if values.count(x) > 1), None)
        if twice is not None:
            raise MissionError(source, f"vehicle.{key}", "appears twice", twice)
    return FleetFile(source, tuple(sorted(vehicles, key=lambda v: v.slot)))


def load_fleet(path: Path) -> FleetFile:
    """Read and validate a fleet file; MissionError naming the file, the key and the value."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MissionError(str(path), "", f"cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(str(path), "", f"not valid TOML: {exc}") from None
    return parse_fleet(data, str(path))
