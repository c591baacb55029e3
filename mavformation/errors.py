"""One exception tree for the whole package.

    MavformationError
    ├── MissionError        a mission file is malformed: names the file, the key path and the value
    ├── GeometryError       an obstacle or shape is degenerate (self-intersecting polygon, r <= 0, ...)
    ├── FormationError      the formation design is unusable (no equilibrium stress, too few leaders, ...)
    ├── StabilityError      a control configuration whose discrete closed loop is unstable (with the numbers)
    ├── LinkError           a MAVLink peer misbehaves or cannot be reached
    │   └── CommandError    a command was refused or never acknowledged
    └── FlightAbortedError  a flight stopped early; every vehicle was left holding or landing

Expected outcomes (a planner that found no path, a stale link) are values, not exceptions.
"""

from __future__ import annotations


class MavformationError(Exception):
    """Base of every error raised on purpose by mavformation."""


class MissionError(MavformationError):
    """A mission file is invalid. The message reads `file: key.path: problem (value)`."""

    def __init__(self, source: str, key_path: str, problem: str, value: object = None) -> None:
        self.source = source
        self.key_path = key_path
        self.problem = problem
        self.value = value
        shown = "" if value is None else f" (got {value!r})"
        where = f"{key_path}: " if key_path else ""
        super().__init__(f"{source}: {where}{problem}{shown}")


class GeometryError(MavformationError):
    """A shape is degenerate or invalid."""


class FormationError(MavformationError):
    """A formation design (positions, leaders, graph, stress) is unusable."""


class StabilityError(FormationError):
    """A control configuration whose discrete closed loop is not stable."""


class LinkError(MavformationError):
    """A MAVLink link cannot be opened or its peer misbehaves."""


class CommandError(LinkError):
    """A MAVLink command was refused or timed out."""


class FlightAbortedError(MavformationError):
    """A flight ended early; the message says why and what state the vehicles were left in."""
