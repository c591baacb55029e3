"""The one bidirectional tree core shared by BI-APF-RRT and BI-RRT (docs/algorithms.md §2.2, §2.3–§2.4).

Both planners differ only in how they sample and how they extend a tree (§2.5); everything else — the
growable node arrays, brute-force nearest neighbour, the CONNECT rule, tree alternation, path direction
correction, the budget and the counters — lives here once. Points are Python `complex` numbers (x + iy)
in the hot loop: scalar complex arithmetic is several times cheaper than numpy on 2-vectors, and a
complex node array gives nearest-neighbour as one `abs` + `argmin`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mavformation.config import ConnectMode
from mavformation.planning.problem import PlanResult, PlanStatus, TreeTrace

_BLOCK = 4096  # uniforms drawn from the generator at a time


class SegmentChecker(Protocol):
    """The slice of FreeSpace the tree core needs."""

    def segment_free_xy(self, ax: float, ay: float, bx: float, by: float) -> bool: ...


class UniformStream:
    """U[0, 1) draws from an injected generator, fetched in blocks (one numpy call per 4096 draws).

    Deterministic: the same generator state yields the same sequence regardless of how it is consumed.
    """

    __slots__ = ("_buf", "_i", "_rng")

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._buf: list[float] = rng.random(_BLOCK).tolist()
        self._i = 0

    def next(self) -> float:
        if self._i == _BLOCK:
            self._buf = self._rng.random(_BLOCK).tolist()
            self._i = 0
        value = self._buf[self._i]
        self._i += 1
        return value


class Tree:
    """A growable tree of complex points; parent[root] = -1; `target` is the attraction target (§2.2)."""

    __slots__ = ("n", "parent", "target", "z")

    def __init__(self, root: complex, target: complex, capacity: int = 256) -> None:
        self.z: NDArray[np.complex128] = np.empty(capacity, dtype=np.complex128)
        self.parent: list[int] = [-1]
        self.z[0] = root
        self.n = 1
        self.target = target

    def add(self, q: complex, parent: int) -> int:
        if self.n == self.z.shape[0]:
            grown = np.empty(2 * self.n, dtype=np.complex128)
            grown[: self.n] = self.z
            self.z = grown
        self.z[self.n] = q
        self.parent.append(parent)
        self.n += 1
        return self.n - 1

    def nearest(self, q: complex) -> int:
        return int(np.abs(self.z[: self.n] - q).argmin())

    def point(self, i: int) -> complex:
        return complex(self.z[i])

    def branch(self, i: int) -> list[complex]:
        """Root -> node i."""
        out: list[complex] = []
        while i >= 0:
            out.append(complex(self.z[i]))
            i = self.parent[i]
        out.reverse()
        return out

    def trace(self) -> TreeTrace:
        z = self.z[: self.n]
        return TreeTrace(np.stack([z.real, z.imag], axis=1), np.asarray(self.parent, dtype=np.int64))


class Search:
    """State shared by the sampler, the extender and CONNECT during one bidirectional search."""

    __slots__ = ("_segment_free", "checks", "connect_distance_m", "connect_mode", "connect_steps", "space",
                 "step_m", "uniform")

    def __init__(self, space: SegmentChecker, uniform: UniformStream, step_m: float,
                 connect_mode: ConnectMode, connect_distance_m: float) -> None:
        self.space = space
        self._segment_free = space.segment_free_xy  # bound once: this is the planners' hottest call
        self.uniform = uniform
        self.step_m = step_m
        self.connect_mode = connect_mode
        self.connect_distance_m = connect_distance_m
        self.checks = 0
        self.connect_steps = 0

    def free(self, a: complex, b: complex) -> bool:
        self.checks += 1
        return self._segment_free(a.real, a.imag, b.real, b.imag)

    def connect(self, tree: Tree, q: complex) -> int | None:
        """CONNECT of §2.3: tree steps straight toward q. Returns q's index in `tree` when REACHED."""
        i = tree.nearest(q)
        qb = tree.point(i)
        step = self.step_m
        if self.connect_mode == "threshold":
            if abs(q - qb) <= self.connect_distance_m and self.free(qb, q):
                return tree.add(q, i)
            return None
        while True:
            d = abs(q - qb)
            if d <= step:
                return tree.add(q, i) if self.free(qb, q) else None
            q_next = qb + (q - qb) * (step / d)
            if not self.free(qb, q_next):
                return None
            i = tree.add(q_next, i)
            qb = q_next
            self.connect_steps += 1
            if self.connect_mode == "single":
                return None


Sampler = Callable[[Tree], complex]


def nearest_distinct(tree: Tree, q_rand: complex, sample: Sampler) -> tuple[int, complex, complex, float]:
    """Step 1 of §2.2 (and §2.5): (index, q_near, q_rand, |q_rand − q_near|) with a distance >= 1e-9;
    a sample that coincides with a node is redrawn within the same iteration."""
    i = tree.nearest(q_rand)
    q_near = tree.point(i)
    d = abs(q_rand - q_near)
    while d < 1e-9:
        q_rand = sample(tree)
        i = tree.nearest(q_rand)
        q_near = tree.point(i)
        d = abs(q_rand - q_near)
    return i, q_near, q_rand, d


Extender = Callable[[Tree, complex], complex | None]  # q_rand -> q_new (already added) or None = TRAPPED


def bidirectional_search(search: Search, start: complex, goal: complex, *, sample: Sampler,
                         extend: Extender, max_iterations: int, time_limit_s: float,
                         clock: Callable[[], float], planner: str, trace: bool) -> PlanResult:
    """The main loop of §2.3 (start and goal are already known to be valid points).

    Returns EXACT with a start -> goal path, or TIMEOUT when the iteration cap or the time limit is hit.
    """
    t0 = clock()
    if search.free(start, goal):
        return _result(PlanStatus.EXACT, [start, goal], 0, 2, search, elapsed_s=clock() - t0, planner=planner,
                       trees=())
    t_start = Tree(start, goal)
    t_goal = Tree(goal, start)
    t_a, t_b = t_start, t_goal
    it = 0
    status = PlanStatus.TIMEOUT
    path: list[complex] = []
    while it < max_iterations:
        if (it & 31) == 31 and clock() - t0 > time_limit_s:  # the clock is read every 32 iterations
            break
        it += 1
        q_rand = sample(t_a)
        q_new = extend(t_a, q_rand)
        if q_new is not None:
            j = search.connect(t_b, q_new)
            if j is not None:
                path = t_a.branch(t_a.n - 1) + t_b.branch(j)[::-1][1:]
                if t_a is t_goal:  # path direction correction: always start -> goal
                    path.reverse()
                status = PlanStatus.EXACT
                break
        t_a, t_b = t_b, t_a
    trees = (t_start.trace(), t_goal.trace()) if trace else ()
    return _result(status, path, it, t_start.n + t_goal.n, search, elapsed_s=clock() - t0, planner=planner,
                   trees=trees)


def _result(status: PlanStatus, path: list[complex], iterations: int, nodes: int, search: Search, *,
            elapsed_s: float, planner: str, trees: tuple[TreeTrace, ...]) -> PlanResult:
    xy = np.array([(q.real, q.imag) for q in path], dtype=np.float64).reshape(-1, 2)
    return PlanResult(status=status, path_xy_m=xy, iterations=iterations, nodes=nodes,
                      collision_checks=search.checks, connect_steps=search.connect_steps,
                      elapsed_s=elapsed_s, planner=planner, trees=trees)


def uniform_sampler(search: Search, bounds: tuple[float, float, float, float], goal_bias: float) -> Sampler:
    """§2.2: the tree's target with probability goal_bias, else uniform in (xmin, xmax, ymin, ymax)."""
    xmin, xmax, ymin, ymax = bounds
    u = search.uniform
    wx, wy = xmax - xmin, ymax - ymin

    def sample(tree: Tree) -> complex:
        if goal_bias > 0.0 and u.next() < goal_bias:
            return tree.target
        return complex(xmin + wx * u.next(), ymin + wy * u.next())

    return sample
