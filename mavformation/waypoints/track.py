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


def chord_positions(times_s: FloatArray, points_m: FloatArray, keep: IntArray) -> FloatArray:
    """(T, 2) where the time-aligned legs through the kept samples put the vehicle at every sample."""
    t = times_s[keep]
    return np.stack([np.interp(times_s, t, points_m[keep, c]) for c in (0, 1)], axis=1)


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
        flown = np.stack([chord_positions(times_s, points_m[:, v], keeps[v]) for v in range(n)], axis=1)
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
    moved on along the leg by its acceptance radius (an aim point; the last one is flown onto).

    switch_m (K, 2), times_s (K,): the switch points and when the reference is there; waypoints_m
    (K, 2), radius_m (K,): the waypoints and their acceptance radii; speeds_m_s (K-1,): the commanded
    speed of the leg toward waypoint k+1.
    """

    switch_m: FloatArray
    times_s: FloatArray
    waypoints_m: FloatArray
    radius_m: FloatArray
    speeds_m_s: FloatArray


def leg_speeds(lengths_m: FloatArray, durations_s: FloatArray, turn_cos: FloatArray, lag_s: float
               ) -> FloatArray:
    """Commanded leg speeds for a velocity loop that follows its command with time constant `lag_s`.

    After a switch from speed v' to v with a turn of angle θ, such a loop's progress along the new leg
    falls (v - v' cos θ) lag behind v t; so the leg of length L and duration D is commanded
    v = (L - lag v' cos θ) / (D - lag), and it ends on time (the first leg starts from rest: v' = 0).
    A leg not longer than the lag keeps its chord speed L / D.
    """
    speeds = np.empty_like(lengths_m)
    previous = 0.0
    for k, (length, duration) in enumerate(zip(lengths_m, durations_s, strict=True)):
        chord = length / duration
        v = (length - lag_s * previous * turn_cos[k]) / (duration - lag_s) if duration > 2.0 * lag_s \
            else chord
        speeds[k] = previous = float(np.clip(v, 0.0, 2.0 * chord))
    return speeds


def leg_schedule(track: TimedTrack, *, accept_s: float, min_radius_m: float, lag_s: float) -> LegSchedule:
    """The waypoints and speeds that fly `track` (its points as switch points). Acceptance radius:
    the distance flown in `accept_s` at the leg's speed, at least `min_radius_m` (inside about
    speed / gain an autopilot's position loop brakes: the radius keeps it at speed up to the switch)."""
    points, times = track.points_m, track.times_s
    steps = np.diff(points, axis=0)
    length = np.hypot(*steps.T)
    direction = steps / np.maximum(length, 1e-12)[:, None]
    turn_cos = np.concatenate([[1.0], np.sum(direction[1:] * direction[:-1], axis=1)])
    speeds = leg_speeds(length, np.diff(times), turn_cos, lag_s)
    radius = np.concatenate([[0.0], np.maximum(min_radius_m, accept_s * speeds)])
    radius[-1] = 0.0
    waypoints = points + radius[:, None] * np.concatenate([[np.zeros(2)], direction])
    return LegSchedule(points, times, waypoints, radius, speeds)
