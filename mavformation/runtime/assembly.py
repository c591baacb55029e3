"""The assembly: collision-free moves from where the vehicles are to the maneuver's first slots.

Every vehicle keeps the slot its role gives it (sysid i flies target i: the formation graph names
leaders and followers by formation index, so a swap would change who leads). Each vehicle's plan is a
sequence of straight, rest-to-rest legs, each a trapezoidal speed profile within that vehicle's speed
and acceleration limits, sampled every `DT_S` on one clock shared by the fleet; between the samples the
plan *is* the straight-line interpolation (that is what the ground commands), so a pair is checked
exactly: on each interval both points move linearly and the smallest distance of two linearly moving
points has a closed form (`min_pair_distance`). A pair (i, j) must keep
`need = min(d_sep + margin, |start_i - start_j|, |slot_i - slot_j|)` at every instant: never closer than
d_sep plus the margin, or than where they already are or must end.

Prioritized planning. Vehicles are planned one at a time, longest move first; a vehicle not planned yet
stands where it is. For the vehicle in turn the planner tries, in order of arrival time, the straight leg
to its slot, legs through a via point to either side, final approaches from 8 directions and, when an
obstacle stands on the straight leg, the shortest way round it (`planning/optimal.py`, flown as one
move slowed until its turns stay within the acceleration limit: `along`), each starting now or after
waiting in steps of `WAIT_STEP_S` (up to the moment every planned vehicle has arrived: waiting longer
changes nothing). When none works because a vehicle not yet planned stands in the way (a swap: each
one's slot is where the other stands), that vehicle first sidesteps out of the way (a planned leg like
any other) and the blocked one is tried again; the one that stepped aside is planned to its slot
later. If no plan is found within `MAX_ROUNDS` tries per vehicle, the next priority order puts that
vehicle first (inner slots often need to be flown into before their neighbours arrive), or last if it
was first; after N orders `AssemblyError` names the vehicle and what stood in its way.

The ground flies the plan (`AssemblyPlan.commands`): position setpoints on the planned tracks with
their velocity as feed-forward, on the loop's assembly clock (which the run-time separation guard can
slow or stop: the whole fleet then slows together along the same tracks, so the plan's separation holds
at any clock rate). The first setpoint is where each vehicle was told to hold (no jump).

Obstacles: every leg keeps the vehicle's disk `OBSTACLE_MARGIN_M` clear of the raw obstacles (or as clear
as it took off, if less: a vehicle that took off close to a wall may still leave it). Straight legs are
not kept inside the workspace bounds (a fleet may take off outside them); routes round obstacles are.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mavformation.errors import FlightAbortedError
from mavformation.formation.control import Commands
from mavformation.geometry import point_segment_distance
from mavformation.planning.optimal import optimal_path
from mavformation.runtime.limits import LIMIT_MARGIN, VehicleLimits
from mavformation.world import FreeSpace, World

FloatArray = NDArray[np.float64]

DT_S = 0.1  # sample spacing of the planned trajectories (the ground ticks at 20 Hz)
MARGIN_M = 0.5  # above d_sep: a vehicle lags its target by up to ~0.2 m on a rest-to-rest leg
SEARCH_BUDGET_S = 30.0  # ground seconds for the priority search; OFFBOARD entry is bounded at 180 s
OBSTACLE_MARGIN_M = 0.3
WAIT_STEP_S = 0.5
_WAIT_BATCH = 8  # waits checked in one vectorized step
MAX_ROUNDS = 4  # tries per vehicle (each failed try may sidestep the vehicles in its way)
_VIA_SCALES = (1.5, 3.0)  # via points this many `need` to either side of a leg's midpoint
_APPROACH_SCALE = 2.0  # ... or a final approach from this many `need` off the target, in 8 directions
_APPROACH_DIRECTIONS = 8
_SIDESTEP_SCALES = (1.5, 3.0)
_SIDESTEP_DIRECTIONS = 8
_ROUTE_SLACK_M = 0.05  # a routed path is planned this much wider: its samples' chords cut its corners
_SIDESTEP_CLEAR = 1.2  # a sidestep ends at least this many `need` off the blocked vehicle's leg


class AssemblyError(FlightAbortedError):
    """No collision-free assembly was found (the flight is not flown on)."""


@dataclass(frozen=True, slots=True)
class Mover:
    """One vehicle's limits for the assembly."""

    speed_m_s: float
    accel_m_s2: float


def movers(limits: Sequence[VehicleLimits], cruise_speed_m_s: float, margin: float = LIMIT_MARGIN
           ) -> list[Mover]:
    """Each vehicle's assembly limits: the cruise speed, within `margin` of its own speed and acceleration
    limits as read at connect (limits.py)."""
    return [Mover(min(cruise_speed_m_s, margin * lim.speed_m_s), margin * lim.accel_m_s2) for lim in limits]


def _arc_profile(length: float, speed: float, accel: float, dt_s: float) -> FloatArray:
    """Arc length every `dt_s` of a trapezoidal move over `length` from rest to rest (a triangle when
    too short to reach the speed): s(t) is C¹ with |s'| <= speed and |s''| <= accel."""
    t_acc = min(speed / accel, math.sqrt(length / accel))
    v_peak = accel * t_acc
    total = 2.0 * t_acc + (length - accel * t_acc * t_acc) / v_peak
    t = np.minimum(np.arange(math.ceil(total / dt_s) + 1) * dt_s, total)
    rising = 0.5 * accel * np.minimum(t, t_acc) ** 2
    cruise = v_peak * np.clip(t - t_acc, 0.0, total - 2.0 * t_acc)
    braking = np.clip(t - (total - t_acc), 0.0, t_acc)
    s = rising + cruise + v_peak * braking - 0.5 * accel * braking ** 2
    s[-1] = length
    return np.asarray(s)


def rest_to_rest(a: FloatArray, b: FloatArray, mover: Mover, dt_s: float = DT_S) -> FloatArray:
    """(K, 2) samples every `dt_s` of a straight trapezoidal move from rest at `a` to rest at `b`. The
    secant speed between samples stays <= the speed and consecutive secant velocities differ by
    <= accel · dt (the mean value theorem on s(t))."""
    length = float(np.hypot(*(b - a)))
    if length < 1e-9:
        return np.array([a], dtype=np.float64)
    s = _arc_profile(length, mover.speed_m_s, mover.accel_m_s2, dt_s)
    return np.asarray(a + (s / length)[:, None] * (b - a), dtype=np.float64)


def along(points: FloatArray, mover: Mover, dt_s: float = DT_S) -> FloatArray | None:
    """(K, 2) samples of one rest-to-rest move along the polyline `points` by arc length, without
    stopping at its corners: the speed is lowered until every change of the secant velocity (the turns
    included) stays within accel · dt; None if even a tenth of the speed does not."""
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    speed = mover.speed_m_s
    while speed >= 0.1 * mover.speed_m_s:
        s = _arc_profile(float(cum[-1]), speed, mover.accel_m_s2, dt_s)
        track = np.stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])], axis=1)
        velocity = np.diff(track, axis=0) / dt_s
        change = float(np.max(np.hypot(*np.diff(velocity, axis=0).T), initial=0.0))
        if change <= mover.accel_m_s2 * dt_s * (1.0 + 1e-9):  # (the straight parts reach it exactly)
            return np.asarray(track)
        speed *= 0.8
    return None


def _padded(track: FloatArray, length: int) -> FloatArray:
    """The track held at its last sample up to `length` samples."""
    if track.shape[0] >= length:
        return track[:length]
    return np.concatenate([track, np.repeat(track[-1:], length - track.shape[0], axis=0)])


def min_pair_distance(a: FloatArray, b: FloatArray) -> FloatArray:
    """Exact smallest distance of two piecewise-linear tracks on one clock: a (..., K, 2), b (..., K, 2)
    -> (...,). On each interval the relative position r(u) = r_k + u (r_{k+1} - r_k), u in [0, 1]; its
    smallest norm is at u* = clip(-r_k·d / d·d, 0, 1)."""
    r = a - b
    x, y = r[..., 0], r[..., 1]
    if x.shape[-1] == 1:
        return np.asarray(np.hypot(x[..., 0], y[..., 0]))
    x0, y0 = x[..., :-1], y[..., :-1]
    dx, dy = x[..., 1:] - x0, y[..., 1:] - y0
    dd = dx * dx + dy * dy
    u = np.clip(-(x0 * dx + y0 * dy) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    return np.asarray(np.min(np.hypot(x0 + u * dx, y0 + u * dy), axis=-1))


def pair_distances(tracks: Sequence[FloatArray]) -> FloatArray:
    """(N, N) smallest distance of every pair of tracks over the whole plan (inf on the diagonal)."""
    n = len(tracks)
    length = max(t.shape[0] for t in tracks)
    stacked = np.stack([_padded(t, length) for t in tracks])
    out = np.full((n, n), np.inf)
    for i in range(n - 1):
        out[i, i + 1:] = out[i + 1:, i] = min_pair_distance(stacked[i][None], stacked[i + 1:])
    return out


def _leg_clearance(world: World, a: FloatArray, b: FloatArray) -> FloatArray:
    """(S,) smallest distance of each segment [a_s, b_s] to the raw obstacles (inf without obstacles)."""
    out = np.full(a.shape[0], np.inf)
    for o in world.obstacles:
        out = np.minimum(out, o.segment_distance(a, b))
    return out


@dataclass(slots=True)
class _Routes:
    """Shortest obstacle-free polylines, one grown free space per clearance (built when first needed)."""

    world: World
    spaces: dict[float, FreeSpace] = field(default_factory=dict)

    def route(self, a: FloatArray, b: FloatArray, rho_m: float) -> FloatArray | None:
        space = self.spaces.get(rho_m)
        if space is None:
            space = self.spaces[rho_m] = self.world.free_space(rho_m)
        found = optimal_path(space, a, b)
        return found.path_xy_m if math.isfinite(found.length_m) else None


@dataclass(slots=True)
class _Planner:
    starts: FloatArray
    slots: FloatArray
    movers: Sequence[Mover]
    need: FloatArray  # (N, N) required pair distance
    world: World
    vehicle_radius_m: float
    tracks: list[FloatArray]
    routes: _Routes
    wait_s: float = 0.0  # summed over the vehicles: how long the plan keeps them waiting
    sidesteps: int = 0
    failure: tuple[int, list[int]] = (0, [])  # (sysid, sysids in its way) of the last vehicle not planned

    def _obstacle_need(self, k: int) -> float:
        """How far vehicle k's centre keeps from the obstacles: r_a + margin, or as far as it took off."""
        return min(self.vehicle_radius_m + OBSTACLE_MARGIN_M, float(self.world.distance(self.starts[k])[0]))

    def _clear_of_obstacles(self, k: int, paths: list[list[FloatArray]]) -> list[list[FloatArray]]:
        """The paths whose every leg keeps vehicle k clear of the obstacles (`_obstacle_need`)."""
        if not self.world.obstacles:
            return paths
        need = self._obstacle_need(k)
        legs = [(n, a, b) for n, path in enumerate(paths) for a, b in itertools.pairwise(path)]
        ends = np.array([(a, b) for _, a, b in legs])  # (S, 2 ends, 2)
        clear = _leg_clearance(self.world, ends[:, 0], ends[:, 1])
        blocked = {n for (n, _, _), c in zip(legs, clear, strict=True) if c < need}
        return [path for n, path in enumerate(paths) if n not in blocked]

    def _legs(self, k: int, points: Sequence[FloatArray]) -> FloatArray:
        """The samples after the first of rest-to-rest legs through `points`."""
        legs = [rest_to_rest(a, b, self.movers[k])[1:] for a, b in itertools.pairwise(points)]
        return np.concatenate(legs) if legs else np.zeros((0, 2))

    def _paths(self, k: int, target: FloatArray) -> list[list[FloatArray]]:
        here = self.tracks[k][-1]
        paths = [[here, target]]
        delta = target - here
        length = float(np.hypot(*delta))
        if length > 1e-9:
            normal = np.array([-delta[1], delta[0]]) / length
            width = float(np.max(np.where(np.isfinite(self.need[k]), self.need[k], 0.0)))
            for scale in _VIA_SCALES:
                for side in (1.0, -1.0):
                    paths.append([here, 0.5 * (here + target) + side * scale * width * normal, target])
            for phi in np.linspace(0.0, 2.0 * math.pi, _APPROACH_DIRECTIONS, endpoint=False):
                off = _APPROACH_SCALE * width * np.array([math.cos(phi), math.sin(phi)])
                paths.append([here, target + off, target])
        return self._clear_of_obstacles(k, paths)

    def _routed(self, k: int, target: FloatArray) -> list[FloatArray]:
        """When an obstacle stands on the straight leg: the shortest way round (`optimal_path` through the
        obstacles grown by the clearance plus `_ROUTE_SLACK_M`), flown as one move (`along`) and checked
        sample to sample against the obstacles."""
        here, need = self.tracks[k][-1], self._obstacle_need(k)
        if not self.world.obstacles or _leg_clearance(self.world, here[None], target[None])[0] >= need:
            return []
        path = self.routes.route(here, target, need + _ROUTE_SLACK_M)
        move = None if path is None else along(path, self.movers[k])
        if move is None or move.shape[0] < 2:
            return []
        if float(np.min(_leg_clearance(self.world, move[:-1], move[1:]))) < need:
            return []
        return [move[1:]]

    def _others(self, k: int, length: int) -> tuple[FloatArray, FloatArray]:
        """The other vehicles' tracks padded to `length` (M, length, 2) and what vehicle k must keep
        from each (M,)."""
        others = [j for j in range(len(self.tracks)) if j != k]
        if not others:
            return np.zeros((0, length, 2)), np.zeros(0)
        return np.stack([_padded(self.tracks[j], length) for j in others]), self.need[k, others]

    def leg(self, k: int, target: FloatArray) -> FloatArray | None:
        """Vehicle k's track extended to `target` at the earliest arrival (straight or via a side point,
        after the shortest wait), or None."""
        now = self.tracks[k].shape[0] - 1
        settled = max(t.shape[0] for t in self.tracks) - 1  # from here on every other vehicle stands
        step = max(1, round(WAIT_STEP_S / DT_S))
        starts = [*range(now, settled, step), max(now, settled)]
        moves = [self._legs(k, points) for points in self._paths(k, target)] + self._routed(k, target)
        if not moves:
            return None
        length = max(starts[-1] + 1 + max(m.shape[0] for m in moves), settled + 1)
        others, need = self._others(k, length)
        best: tuple[FloatArray, int] | None = None  # (track, samples waited)
        for move in moves:
            for first in range(0, len(starts), _WAIT_BATCH):  # a few waits at once, shortest first
                batch_starts = starts[first:first + _WAIT_BATCH]
                if best is not None and batch_starts[0] + 1 + move.shape[0] >= best[0].shape[0]:
                    break
                tracks = [np.concatenate([_padded(self.tracks[k], s + 1), move]) for s in batch_starts]
                # every track of the batch and of the others ends by `span` (all stand still after)
                span = max(tracks[-1].shape[0], settled + 1)
                batch = np.stack([_padded(t, span) for t in tracks])
                gaps = min_pair_distance(batch[:, None], others[None, :, :span])
                ok = np.flatnonzero(np.all(gaps >= need - 1e-9, axis=1))  # (S, M) -> feasible waits
                if ok.size:
                    if best is None or tracks[ok[0]].shape[0] < best[0].shape[0]:
                        best = (tracks[ok[0]], batch_starts[ok[0]] - now)
                    break
        if best is None:
            return None
        self.wait_s += best[1] * DT_S
        return best[0]

    def blockers(self, k: int, pending: Sequence[int]) -> list[int]:
        """The vehicles not yet planned that stand within their `need` of vehicle k's straight leg."""
        a, b = self.tracks[k][-1], self.slots[k]
        return [j for j in pending
                if j != k and float(point_segment_distance(self.tracks[j][-1], a, b)) < self.need[k, j]]

    def sidestep(self, j: int, k: int) -> bool:
        """Move vehicle j off vehicle k's straight leg (to the nearest side point that clears it)."""
        a, b = self.tracks[k][-1], self.slots[k]
        here = self.tracks[j][-1]
        candidates = []
        for scale in _SIDESTEP_SCALES:
            for phi in np.linspace(0.0, 2.0 * math.pi, _SIDESTEP_DIRECTIONS, endpoint=False):
                p = here + scale * self.need[k, j] * np.array([math.cos(phi), math.sin(phi)])
                if float(point_segment_distance(p, a, b)) >= _SIDESTEP_CLEAR * self.need[k, j]:
                    candidates.append((float(np.hypot(*(p - here))), p))
        for _, p in sorted(candidates, key=lambda c: c[0]):
            track = self.leg(j, p)
            if track is not None:
                self.tracks[j] = track
                self.sidesteps += 1
                return True
        return False


@dataclass(frozen=True, slots=True)
class AssemblyPlan:
    """Every vehicle's planned track (N, K, 2), sampled every `dt_s`, and what the plan guarantees."""

    tracks_m: FloatArray
    dt_s: float
    min_separation_m: float  # the smallest planned pair distance at any instant
    required_m: float  # d_sep + margin (pairs that start or end closer keep at least that distance)
    wait_s: float
    sidesteps: int
    searched_out: bool = False  # the search ran out of time: straight moves, kept apart by the guard only

    @property
    def duration_s(self) -> float:
        return float((self.tracks_m.shape[1] - 1) * self.dt_s)

    def _interval(self, elapsed_s: float) -> tuple[int, float]:
        """(k, u): `elapsed_s` lies u of the way through the k-th sample interval (the last at the end)."""
        last = self.tracks_m.shape[1] - 1
        if last == 0:
            return 0, 0.0
        x = min(max(elapsed_s / self.dt_s, 0.0), float(last))
        k = min(int(x), last - 1)
        return k, x - k

    def targets_at(self, elapsed_s: float) -> FloatArray:
        """(N, 2) targets after `elapsed_s` seconds of assembly."""
        k, u = self._interval(elapsed_s)
        if self.tracks_m.shape[1] == 1:
            return np.array(self.tracks_m[:, 0])
        return np.asarray(self.tracks_m[:, k] + u * (self.tracks_m[:, k + 1] - self.tracks_m[:, k]))

    def commands(self, elapsed_s: float, rate: float = 1.0) -> Commands:
        """Position setpoints on the tracks, the interval's velocity (times the clock `rate`) and the
        legs' acceleration (times rate²) as feed-forward; zero once assembled. Without the acceleration
        a PX4 velocity loop builds each leg's acceleration on its integrator, which then overshoots the
        leg's end (0.67 m after a 1.5 m/s leg on the calibrated dynamics, 0.21 m with it)."""
        pos = self.targets_at(elapsed_s)
        vel, acc = np.zeros_like(pos), np.zeros_like(pos)
        if not self.done(elapsed_s):
            k, u = self._interval(elapsed_s)
            # per interval, with the rest before and after: (N, K+1, 2)
            velocity = np.pad(np.diff(self.tracks_m, axis=1) / self.dt_s, ((0, 0), (1, 1), (0, 0)))
            vel = rate * velocity[:, k + 1]
            # the velocity changes at the samples: that change over one interval, at the nearer sample
            n = k + round(u)
            acc = rate**2 * (velocity[:, n + 1] - velocity[:, n]) / self.dt_s
        return Commands(position_m=pos, velocity_m_s=vel, acceleration_m_s2=acc)

    def done(self, elapsed_s: float) -> bool:
        return elapsed_s >= self.duration_s

    def as_dict(self) -> dict[str, float | int | None]:
        closest = None if math.isinf(self.min_separation_m) else round(self.min_separation_m, 3)
        return {"duration_s": round(self.duration_s, 2), "min_planned_separation_m": closest,
                "required_m": round(self.required_m, 3), "wait_s": round(self.wait_s, 1),
                "sidesteps": self.sidesteps, "searched_out": self.searched_out}


def _spread(p: FloatArray) -> FloatArray:
    """(N, N) distances between the points (inf on the diagonal)."""
    d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return np.asarray(d)


class _OutOfTimeError(Exception):
    """The priority search used up its budget."""


def _attempt(planner: _Planner, order: Sequence[int], sysids: Sequence[int], deadline: float) -> int | None:
    """Plan the vehicles in `order`; None when every one reached its slot, else the index that failed."""
    pending = deque(order)
    tries = dict.fromkeys(order, 0)
    while pending:
        if time.monotonic() > deadline:
            raise _OutOfTimeError
        k = pending.popleft()
        track = planner.leg(k, planner.slots[k])
        if track is not None:
            planner.tracks[k] = track
            continue
        tries[k] += 1
        blocking = planner.blockers(k, pending)
        if tries[k] >= MAX_ROUNDS or not any([planner.sidestep(j, k) for j in blocking]):
            planner.failure = (sysids[k], [sysids[j] for j in blocking])
            return k
        pending.appendleft(k)
    return None


def plan_assembly(starts_xy_m: FloatArray, slots_xy_m: FloatArray, movers: Sequence[Mover], *,
                  separation_m: float, world: World, vehicle_radius_m: float, sysids: Sequence[int],
                  margin_m: float = MARGIN_M, budget_s: float = SEARCH_BUDGET_S) -> AssemblyPlan:
    """Plan the assembly (module docstring); AssemblyError when no plan is found. A vehicle that cannot
    be planned in one priority order is moved to the front of the next (up to N orders). A search
    longer than `budget_s` (ground seconds; large fleets) gives the straight moves all at once, marked
    `searched_out`: the run-time separation guard is then what keeps the pairs apart, as before plans."""
    starts = np.asarray(starts_xy_m, dtype=np.float64)
    slots = np.asarray(slots_xy_m, dtype=np.float64)
    n = starts.shape[0]
    required = separation_m + margin_m
    close = np.argwhere(np.triu(_spread(slots) < separation_m))
    if close.size:
        i, j = close[0]
        raise AssemblyError(f"assembly: the slots of sysids {sysids[i]} and {sysids[j]} are "
                            f"{_spread(slots)[i, j]:.2f} m apart, below d_sep {separation_m:g} m")
    need = np.minimum(required, np.minimum(_spread(starts), _spread(slots)))
    direct = _all_at_once(starts, slots, movers, need, world=world, vehicle_radius_m=vehicle_radius_m)
    if direct is not None:  # the common case (a fleet near its slots): no priorities to search
        return _checked(direct, need, required, sysids, wait_s=0.0, sidesteps=0)
    order = sorted(range(n), key=lambda i: -float(np.hypot(*(slots[i] - starts[i]))))
    tried: set[tuple[int, ...]] = set()
    routes = _Routes(world)
    deadline = time.monotonic() + budget_s
    while True:
        planner = _Planner(starts, slots, movers, need, world, vehicle_radius_m,
                           tracks=[starts[i][None].copy() for i in range(n)], routes=routes)
        try:
            failed = _attempt(planner, order, sysids, deadline)
        except _OutOfTimeError:
            tracks = _stacked(_straight(starts, slots, movers))
            return AssemblyPlan(tracks_m=tracks, dt_s=DT_S, min_separation_m=float(np.min(pair_distances(
                list(tracks)))), required_m=required, wait_s=0.0, sidesteps=0, searched_out=True)
        if failed is None:
            break
        tried.add(tuple(order))
        rest = [i for i in order if i != failed]
        untried = [o for o in ([failed, *rest], [*rest, failed]) if tuple(o) not in tried]
        if not untried or len(tried) >= n:
            sysid, blocking = planner.failure
            k = sysids.index(sysid)
            who = f" (in the way: sysids {blocking})" if blocking else ""
            raise AssemblyError(
                f"assembly: no collision-free move for sysid {sysid} from ({starts[k][0]:.1f}, "
                f"{starts[k][1]:.1f}) to its slot ({slots[k][0]:.1f}, {slots[k][1]:.1f}) keeping "
                f"{required:.2f} m between vehicles and {vehicle_radius_m + OBSTACLE_MARGIN_M:.2f} m from "
                f"obstacles{who}")
        order = untried[0]
    return _checked(planner.tracks, need, required, sysids, wait_s=planner.wait_s,
                    sidesteps=planner.sidesteps)


def _stacked(tracks: Sequence[FloatArray]) -> FloatArray:
    """(N, K, 2): every track held at its end until the longest one ends."""
    length = max(t.shape[0] for t in tracks)
    return np.stack([_padded(t, length) for t in tracks])


def _straight(starts: FloatArray, slots: FloatArray, movers: Sequence[Mover]) -> list[FloatArray]:
    """Every vehicle's straight rest-to-rest move to its slot, all starting now."""
    return [rest_to_rest(a, b, mover) for a, b, mover in zip(starts, slots, movers, strict=True)]


def _all_at_once(starts: FloatArray, slots: FloatArray, movers: Sequence[Mover], need: FloatArray, *,
                 world: World, vehicle_radius_m: float) -> list[FloatArray] | None:
    """Every vehicle straight to its slot at once, if that keeps every pair and the obstacles clear
    (O(N²) pair checks instead of the priority search: 50 vehicles took off at their slots took the
    search past the 180 s OFFBOARD-entry bound)."""
    tracks = _straight(starts, slots, movers)
    if world.obstacles:
        keep = np.minimum(vehicle_radius_m + OBSTACLE_MARGIN_M, world.distance(starts))
        if np.any(_leg_clearance(world, starts, slots) < keep):
            return None
    gaps = pair_distances(tracks)
    return None if np.any(np.triu(gaps < need - 1e-6)) else tracks


def _checked(tracks_list: Sequence[FloatArray], need: FloatArray, required: float, sysids: Sequence[int], *,
             wait_s: float, sidesteps: int) -> AssemblyPlan:
    tracks = _stacked(tracks_list)
    gaps = pair_distances(list(tracks))
    # the whole plan once more, pair by pair (each leg was checked against the tracks of its time)
    short = np.argwhere(np.triu(gaps < need - 1e-6))
    if short.size:
        i, j = short[0]
        raise AssemblyError(f"assembly: the plan brings sysids {sysids[i]} and {sysids[j]} to "
                            f"{gaps[i, j]:.2f} m (< {need[i, j]:.2f} m)")
    return AssemblyPlan(tracks_m=tracks, dt_s=DT_S, min_separation_m=float(np.min(gaps)), required_m=required,
                        wait_s=wait_s, sidesteps=sidesteps)
