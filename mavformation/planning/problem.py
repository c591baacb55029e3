"""Planner outcomes as values: the status vocabulary and the frozen result of one planner call.

A planner that finds no path is an expected outcome (a `PlanStatus`), not an exception
(docs/architecture.md §2).
Counters follow docs/algorithms.md §2.4: `iterations` are main-loop passes (samples drawn, TRAPPED passes
included, connect sub-steps excluded, the direct start-goal shortcut counts 0); `nodes` counts both trees
including their roots; `collision_checks` counts point and segment validity queries made by the planner;
`connect_steps` counts the straight steps taken by CONNECT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from mavformation.arrays import frozen_array

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class PlanStatus(Enum):
    """How a planner call ended (OMPL's PlannerStatus vocabulary plus the two APF outcomes).

    EXACT          a collision-free path from start to goal.
    APPROXIMATE    reserved for planners that return the closest approach (none does by default).
    TIMEOUT        the iteration cap or the time limit was reached without a solution.
    INVALID_START  the start is not in the free space.
    INVALID_GOAL   the goal is not in the free space.
    UNREACHABLE    no free path can exist: start and goal lie in different components of the distance
                   grid's unblocked cells (`FreeSpace.proven_disconnected`), decided before any sampling.
    STALLED        pure APF stuck in a local minimum; `path` is the truncated trajectory, `stall_xy_m`
                   where it stopped.
    BLOCKED        pure APF: the next step is invalid even after halving the step 5 times.
    """

    EXACT = "exact"
    APPROXIMATE = "approximate"
    TIMEOUT = "timeout"
    INVALID_START = "invalid_start"
    INVALID_GOAL = "invalid_goal"
    UNREACHABLE = "unreachable"
    STALLED = "stalled"
    BLOCKED = "blocked"


@dataclass(frozen=True, slots=True)
class TreeTrace:
    """One search tree, for visualization: nodes_xy_m (N, 2) and parent (N,) with parent[root] == -1."""

    nodes_xy_m: FloatArray
    parent: IntArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "nodes_xy_m", frozen_array(self.nodes_xy_m, "nodes_xy_m", shape_tail=(2,)))
        parent = np.array(self.parent, dtype=np.int64, copy=True)
        if parent.shape != (self.nodes_xy_m.shape[0],):
            raise ValueError(f"parent: expected shape ({self.nodes_xy_m.shape[0]},), got {parent.shape}")
        if np.any(parent >= np.arange(parent.shape[0])):
            raise ValueError("parent: every parent index must precede its child (root = -1)")
        parent.setflags(write=False)
        object.__setattr__(self, "parent", parent)

    def edges_xy_m(self) -> FloatArray:
        """(E, 2, 2) segments child -> parent, for line-strip rendering."""
        child = np.nonzero(self.parent >= 0)[0]
        return np.stack([self.nodes_xy_m[child], self.nodes_xy_m[self.parent[child]]], axis=1)


@dataclass(frozen=True, slots=True)
class PlanResult:
    """The outcome of one planner call.

    status:            see PlanStatus; `succeeded` is True only for EXACT.
    path_xy_m:         (K, 2) start -> goal waypoints (K >= 2 on success; the truncated trajectory for
                       STALLED/BLOCKED; (0, 2) when nothing was found).
    iterations, nodes, collision_checks, connect_steps: counters of §2.4.
    elapsed_s:         time around the planner call on the injected clock (setup excluded).
    setup_s:           one-off per-free-space preparation done inside this call (the gridded APF field of
                       BI-APF-RRT when the caller did not pass one); excluded from elapsed_s.
    trees:             (start tree, goal tree) when a trace was requested; () otherwise.
    stall_xy_m:        where pure APF stopped (STALLED/BLOCKED), else None.
    planner:           the algorithm name that produced it.
    """

    status: PlanStatus
    path_xy_m: FloatArray
    iterations: int
    nodes: int
    collision_checks: int
    connect_steps: int
    elapsed_s: float
    planner: str
    setup_s: float = 0.0
    trees: tuple[TreeTrace, ...] = ()
    stall_xy_m: FloatArray | None = None

    def __post_init__(self) -> None:
        path = np.array(self.path_xy_m, dtype=np.float64, copy=True).reshape(-1, 2)
        object.__setattr__(self, "path_xy_m", frozen_array(path, "path_xy_m", shape_tail=(2,)))
        if self.status is PlanStatus.EXACT and self.path_xy_m.shape[0] < 2:
            raise ValueError("path_xy_m: an EXACT result needs at least 2 waypoints")
        for name in ("iterations", "nodes", "collision_checks", "connect_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0 (got {getattr(self, name)!r})")
        if not (math.isfinite(self.elapsed_s) and self.elapsed_s >= 0.0):
            raise ValueError(f"elapsed_s: must be finite and >= 0 (got {self.elapsed_s!r})")
        if self.stall_xy_m is not None:
            stall = np.array(self.stall_xy_m, dtype=np.float64, copy=True).reshape(2)
            stall.setflags(write=False)
            object.__setattr__(self, "stall_xy_m", stall)

    @property
    def succeeded(self) -> bool:
        return self.status is PlanStatus.EXACT

    @property
    def length_m(self) -> float:
        """Polyline length of path_xy_m (0 for fewer than 2 waypoints)."""
        if self.path_xy_m.shape[0] < 2:
            return 0.0
        return float(np.sum(np.hypot(*np.diff(self.path_xy_m, axis=0).T)))
