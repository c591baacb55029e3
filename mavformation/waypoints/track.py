"""A vehicle's planned track as timed waypoints: the fewest samples whose straight, constant-speed legs
stay within a tolerance of where the formation wants the vehicle *at each instant*.

The test is on position in time, not only on the path: between two chosen samples a and b, every
reference sample k must lie within `tol_m` of p_a + (t_k - t_a) / (t_b - t_a) (p_b - p_a). A vehicle that
flies each leg at its chord speed |p_b - p_a| / (t_b - t_a) is therefore never more than `tol_m` (plus its
own tracking error) from its formation target, and arrives at every waypoint when the formation does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class TimedTrack:
    """Waypoints (K, 2) in the core frame, their nominal arrival times (K,) and leg speeds (K - 1,)."""

    points_m: FloatArray
    times_s: FloatArray

    @property
    def leg_speeds_m_s(self) -> FloatArray:
        steps = np.hypot(*np.diff(self.points_m, axis=0).T)
        return np.asarray(steps / np.diff(self.times_s), dtype=np.float64)


def timed_waypoints(times_s: FloatArray, points_m: FloatArray, tol_m: float, max_leg_s: float) -> IntArray:
    """Indices of the samples kept (first and last always): legs grown greedily while the time-aligned
    chord test holds and the leg lasts at most `max_leg_s`."""
    t = np.asarray(times_s, dtype=np.float64)
    p = np.asarray(points_m, dtype=np.float64)
    if t.ndim != 1 or p.shape != (t.size, 2) or t.size < 2 or np.any(np.diff(t) <= 0.0):
        raise ValueError("timed_waypoints: need increasing times (K >= 2) and (K, 2) points")
    keep = [0]
    a = 0
    last = t.size - 1
    while a < last:
        b = a + 1
        while b < last and t[b + 1] - t[a] <= max_leg_s and _chord_ok(t, p, a, b + 1, tol_m):
            b += 1
        keep.append(b)
        a = b
    return np.asarray(keep, dtype=np.int64)


def chord_positions(times_s: FloatArray, points_m: FloatArray, at_s: FloatArray) -> FloatArray:
    """(T, 2) where the time-aligned legs through `points_m` (K, 2) at `at_s` (K,) put the vehicle at
    each of `times_s` (T,)."""
    return np.stack([np.interp(times_s, at_s, points_m[:, c]) for c in (0, 1)], axis=1)


def separate_chords(times_s: FloatArray, points_m: FloatArray, keeps: list[IntArray], min_gap_m: float,
                    rounds: int = 8) -> list[IntArray]:
    """The kept samples of every vehicle (points_m (T, N, 2)), with samples added where two vehicles'
    legs come closer than `min_gap_m`: each leg stays within the tolerance of its own vehicle's
    reference, but two such errors can add up across a pair the plan certified with less slack than
    that. At the closest sample of every offending pair both vehicles get a waypoint (their legs then
    pass through the reference there), until none is left or `rounds` passes are done."""
    keeps = [np.asarray(k, dtype=np.int64) for k in keeps]
    n = points_m.shape[1]
    i, j = np.triu_indices(n, k=1)
    for _ in range(rounds):
        flown = np.stack([chord_positions(times_s, points_m[keeps[v], v], times_s[keeps[v]])
                          for v in range(n)], axis=1)
        gaps = np.hypot(*(flown[:, i] - flown[:, j]).transpose(2, 0, 1))  # (T, pairs)
        bad = np.flatnonzero(np.min(gaps, axis=0) < min_gap_m)
        if bad.size == 0:
            break
        for pair in bad:
            k = int(np.argmin(gaps[:, pair]))
            for v in (i[pair], j[pair]):
                keeps[v] = np.union1d(keeps[v], [k])
    return keeps


def _chord_ok(t: FloatArray, p: FloatArray, a: int, b: int, tol_m: float) -> bool:
    w = (t[a + 1:b] - t[a]) / (t[b] - t[a])
    chord = p[a] + w[:, None] * (p[b] - p[a])
    return bool(np.all(np.hypot(*(p[a + 1:b] - chord).T) <= tol_m))


@dataclass(frozen=True, slots=True)
class LegSchedule:
    """Waypoints placed for an autopilot that turns to waypoint k+1 on entering the acceptance circle of
    waypoint k: it then flies straight between the points where it enters the circles (the *switch
    points*), so those are the timed samples of the reference, and each waypoint is its switch point
    moved on along the leg (an aim point; the last one is flown onto).

    switch_m (K, 2), times_s (K,): the switch points and when the reference is there; waypoints_m
    (K, 2), radius_m (K,): the waypoints and how far beyond their switch points they lie; accept_m
    (K,): their acceptance radii (NAV_WAYPOINT param2); speeds_m_s (K-1,): the commanded speed of the
    leg toward waypoint k+1.
    """

    switch_m: FloatArray
    times_s: FloatArray
    waypoints_m: FloatArray
    radius_m: FloatArray
    speeds_m_s: FloatArray
    accept_m: FloatArray


def leg_schedule(track: TimedTrack, *, accept_s: float, min_radius_m: float, lag_s: float) -> LegSchedule:
    """The waypoints, acceptance radii and speeds that fly `track` (its points as switch points) with
    an autopilot whose velocity loop follows its command with time constant `lag_s`.

    Each waypoint is an aim point: its switch point moved on along the incoming leg by the distance
    flown in `accept_s` at the leg's speed (at least `min_radius_m`; inside about speed / gain a
    position loop brakes, so the aim keeps the vehicle at speed up to the switch). Its acceptance
    radius is that distance plus the lead flown in `lag_s` (at most half of either leg): the vehicle
    turns to the next leg `lag_s` before the switch point, so its lagging velocity turns *at* the
    point, and the corner is rounded on both sides of it instead of overshot outward (which put two
    vehicles converging in a squeeze 0.2 m closer than planned). Because every change of speed or
    heading is commanded `lag_s` early, each leg flies at its chord speed L / D; only the first one,
    from rest, is commanded L / (D - lag_s) to make up the start.
    """
    points, times = track.points_m, track.times_s
    steps = np.diff(points, axis=0)
    length = np.hypot(*steps.T)
    direction = steps / np.maximum(length, 1e-12)[:, None]
    duration = np.diff(times)
    speeds = length / duration
    speeds[0] = length[0] / max(duration[0] - lag_s, 0.5 * duration[0])
    radius = np.concatenate([[0.0], np.maximum(min_radius_m, accept_s * speeds)])
    radius[-1] = 0.0
    waypoints = points + radius[:, None] * np.concatenate([[np.zeros(2)], direction])
    accept = radius.copy()
    accept[1:-1] += np.minimum(lag_s * speeds[:-1], 0.5 * np.minimum(length[:-1], length[1:]))
    return LegSchedule(points, times, waypoints, radius, speeds, accept)
