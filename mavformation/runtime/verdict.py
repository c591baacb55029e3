"""The flight's safety verdict, from what the vehicles reported and nothing else.

Input: every LOCAL_POSITION_NED sample of every vehicle (`Fleet.tracks`), stamped with its own
time_boot. A position is only ever a reported one: a vehicle that went silent has no position until it
speaks again — its last report is not repeated, extrapolated or used.

- Clearance: every sample's disk against the raw obstacles, `World.signed_distance - r_a` (<= 0: the
  disk touched or entered an obstacle; the depth is how far).
- Separation: pairs are compared at the same vehicle time. The time grid is every sample time of the
  flight; each vehicle's track is interpolated linearly onto it, but only between two of its samples at
  most `MAX_GAP_S` apart (at 25 Hz and 30 % loss a gap of 0.5 s happens ~1e-6 of the time); where a
  vehicle has no such pair it is unobserved and no pair with it is judged. Those spans are reported.
- Clocks: the built-in simulator stamps every vehicle with its one clock (`shared_clock`). Real vehicles
  booted apart: each one's offset to the first vehicle's clock is estimated from arrival times (the
  median, over every 5 s of the flight, of its stamp minus the first vehicle's stamp interpolated at the
  same arrival; between those, interpolated, since SITL clocks drift apart under load).

`align` puts the tracks on that grid (the flight's δpf is measured on it too: formation error of
positions taken at the same instant, not of reports of different ages); `judge` returns a `Verdict`;
`Verdict.breaches` name the pair or vehicle, the vehicle time and the depth, and the flight is a success
only if there are none (runtime/flight.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mavformation.world import World

FloatArray = NDArray[np.float64]

MAX_GAP_S = 0.5
OFFSET_WINDOW_S = 5.0  # ground seconds per clock-offset estimate
_MAX_DISTANCES = 4_000_000  # pair distances per block of grid times


@dataclass(frozen=True, slots=True)
class Breach:
    """One violated limit, at its worst."""

    kind: str  # "separation" | "clearance"
    sysids: tuple[int, ...]
    time_s: float
    value_m: float
    limit_m: float

    @property
    def depth_m(self) -> float:
        return self.limit_m - self.value_m

    def reason(self) -> str:
        if self.kind == "separation":
            a, b = self.sysids
            return (f"separation breach: sysids {a} and {b} {self.value_m:.2f} m apart at "
                    f"t = {self.time_s:.2f} s, {self.depth_m:.2f} m inside d_sep {self.limit_m:.2f} m")
        return (f"clearance breach: sysid {self.sysids[0]} {self.depth_m:.2f} m into an obstacle at "
                f"t = {self.time_s:.2f} s")


@dataclass(frozen=True, slots=True)
class Verdict:
    """Safety numbers of one flight from fresh telemetry (None: no sample / no observed pair)."""

    min_separation_m: float | None
    separation_at: tuple[float, int, int] | None  # (vehicle time, sysid, sysid) of the minimum
    min_clearance_m: float | None
    clearance_at: tuple[float, int] | None  # (vehicle time, sysid)
    clearance_by_vehicle_m: tuple[float | None, ...]
    breaches: tuple[Breach, ...]
    unobserved: tuple[tuple[int, float, float], ...]  # (sysid, from, to) vehicle seconds
    samples: int

    @property
    def safe(self) -> bool:
        return not self.breaches

    def as_dict(self) -> dict[str, object]:
        return {"safe": self.safe, "breaches": [b.reason() for b in self.breaches],
                "min_separation_m": _round(self.min_separation_m), "separation_at": self.separation_at,
                "min_clearance_m": _round(self.min_clearance_m), "clearance_at": self.clearance_at,
                "unobserved": [{"sysid": s, "from_s": round(a, 3), "to_s": round(b, 3)}
                               for s, a, b in self.unobserved],
                "samples": self.samples, "max_interpolation_gap_s": MAX_GAP_S}


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


def _clean(track: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(vehicle s, ground s, xy core frame) sorted by vehicle time, duplicate stamps dropped."""
    track = np.asarray(track, dtype=np.float64).reshape(-1, 5)
    t, first = np.unique(track[:, 0], return_index=True)
    rows = track[first]
    return t, rows[:, 1], np.stack([rows[:, 3], rows[:, 2]], axis=1)  # x = east, y = north


def clock_offsets(tracks: Sequence[tuple[FloatArray, FloatArray]]) -> list[FloatArray]:
    """Per vehicle and sample, its clock minus vehicle 0's, from (vehicle s, ground s) pairs (0 without
    overlap): the median of the stamp differences at equal arrival in every `OFFSET_WINDOW_S` of ground
    time, interpolated between windows. Not one constant: SITL vehicles under load run their clocks
    slower than real time, each its own way (7 ArduCopter SITL instances lost 2.2-2.8 s in 140 s, so one
    median offset misaligned pairs by up to 0.3 s — 0.2 m at cruise speed)."""
    offsets = [np.zeros(t.size) for t, _ in tracks]
    ref_t, ref_g = tracks[0] if tracks else (np.zeros(0), np.zeros(0))
    if ref_g.size < 2:
        return offsets
    order = np.argsort(ref_g)
    lo, hi = ref_g[order[0]], ref_g[order[-1]]
    for i, (t, g) in enumerate(tracks[1:], start=1):
        inside = (g >= lo) & (g <= hi)
        if not np.any(inside):
            continue
        diff = t[inside] - np.interp(g[inside], ref_g[order], ref_t[order])
        window = np.floor((g[inside] - lo) / OFFSET_WINDOW_S)
        keys = np.unique(window)
        centres = np.array([np.mean(g[inside][window == k]) for k in keys])
        medians = np.array([np.median(diff[window == k]) for k in keys])
        offsets[i] = _extrapolated(g, centres, medians)
    return offsets


def _extrapolated(x: FloatArray, xp: FloatArray, fp: FloatArray) -> FloatArray:
    """np.interp, continued linearly past both ends (a drifting clock keeps drifting there)."""
    y = np.interp(x, xp, fp)
    if xp.size < 2:
        return y
    before, after = x < xp[0], x > xp[-1]
    y[before] = fp[0] + (x[before] - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
    y[after] = fp[-1] + (x[after] - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return y


def _by_time(t: FloatArray, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A track on the first vehicle's clock, in time order (a changing offset could swap two stamps)."""
    order = np.argsort(t, kind="stable")
    return t[order], xy[order]


def _on_grid(t: FloatArray, xy: FloatArray, grid: FloatArray, max_gap_s: float) -> FloatArray:
    """(G, 2) positions at the grid times, NaN where the track has no samples <= max_gap_s around."""
    out = np.full((grid.size, 2), np.nan)
    if t.size == 0:
        return out
    j = np.searchsorted(t, grid, side="right")  # t[j-1] <= grid < t[j]
    left = np.clip(j - 1, 0, t.size - 1)
    right = np.clip(j, 0, t.size - 1)
    exact = (j >= 1) & (t[left] == grid)
    bridged = (j >= 1) & (j < t.size) & (t[right] - t[left] <= max_gap_s)
    ok = exact | bridged
    out[ok, 0] = np.interp(grid[ok], t, xy[:, 0])
    out[ok, 1] = np.interp(grid[ok], t, xy[:, 1])
    return out


def _gaps(sysid: int, t: FloatArray, start_s: float, end_s: float, max_gap_s: float
          ) -> list[tuple[int, float, float]]:
    edges = np.concatenate([[start_s], t, [end_s]])
    wide = np.flatnonzero(np.diff(edges) > max_gap_s)
    return [(sysid, float(edges[k]), float(edges[k + 1])) for k in wide]


@dataclass(frozen=True, slots=True)
class Aligned:
    """Every vehicle's reported track on one vehicle-time grid.

    samples: per vehicle, its own (times, (K, 2) xy) inside the window, on vehicle 0's clock.
    grid: (G,) every sample time; positions: (G, N, 2), NaN where that vehicle is unobserved.
    """

    samples: tuple[tuple[FloatArray, FloatArray], ...]
    grid: FloatArray
    positions: FloatArray
    window_s: tuple[float, float]

    def fully_observed(self) -> tuple[FloatArray, FloatArray]:
        """(times, (T, N, 2) positions) of the grid points where every vehicle is observed."""
        keep = np.all(np.isfinite(self.positions[..., 0]), axis=1) if self.positions.size else \
            np.zeros(self.grid.size, dtype=bool)
        return self.grid[keep], self.positions[keep]


def align(tracks: Sequence[FloatArray], *, window_s: tuple[float, float] | None = None,
          shared_clock: bool = False, max_gap_s: float = MAX_GAP_S) -> Aligned:
    """`tracks` (per formation index, `Fleet.tracks` rows) on one grid, limited to `window_s` (vehicle
    seconds on vehicle 0's clock; None = everything recorded)."""
    cleaned = [_clean(track) for track in tracks]
    offsets = [np.zeros(t.size) for t, _, _ in cleaned] if shared_clock \
        else clock_offsets([(t, g) for t, g, _ in cleaned])
    aligned = [_by_time(t - off, xy) for (t, _, xy), off in zip(cleaned, offsets, strict=True)]
    all_t = np.concatenate([t for t, _ in aligned]) if aligned else np.zeros(0)
    if window_s is None:
        window_s = (float(all_t.min()), float(all_t.max())) if all_t.size else (0.0, 0.0)
    start, end = window_s
    inside = tuple((t[(t >= start) & (t <= end)], xy[(t >= start) & (t <= end)]) for t, xy in aligned)
    grid = np.unique(np.concatenate([t for t, _ in inside])) if inside else np.zeros(0)
    positions = np.stack([_on_grid(t, xy, grid, max_gap_s) for t, xy in inside], axis=1) \
        if inside else np.zeros((0, 0, 2))
    return Aligned(samples=inside, grid=grid, positions=positions, window_s=window_s)


def judge(aligned: Aligned, sysids: Sequence[int], world: World, *, vehicle_radius_m: float,
          separation_m: float, max_gap_s: float = MAX_GAP_S) -> Verdict:
    """The verdict over the aligned tracks (see the module docstring)."""
    breaches: list[Breach] = []
    # clearance: every sample as reported
    per_vehicle: list[float | None] = []
    worst_clear: tuple[float, float, int] | None = None  # (clearance, t, sysid)
    for (t, xy), sysid in zip(aligned.samples, sysids, strict=True):
        if t.size == 0:
            per_vehicle.append(None)
            continue
        clearance = world.signed_distance(xy) - vehicle_radius_m
        k = int(np.argmin(clearance))
        per_vehicle.append(float(clearance[k]))
        if worst_clear is None or clearance[k] < worst_clear[0]:
            worst_clear = (float(clearance[k]), float(t[k]), sysid)
    if worst_clear is not None and worst_clear[0] <= 0.0:
        breaches.append(Breach("clearance", (worst_clear[2],), worst_clear[1], worst_clear[0], 0.0))
    # separation: pairs at the same vehicle time
    worst_sep: tuple[float, float, int, int] | None = None
    grid, positions = aligned.grid, aligned.positions
    if len(aligned.samples) >= 2 and grid.size:
        i, j = np.triu_indices(len(aligned.samples), k=1)
        step = max(1, _MAX_DISTANCES // i.size)  # blocks of grid times: bounded memory at 100+ vehicles
        for first in range(0, grid.size, step):
            block = positions[first:first + step]
            d = np.hypot(block[:, i, 0] - block[:, j, 0], block[:, i, 1] - block[:, j, 1])  # NaN: unobserved
            if not np.any(np.isfinite(d)):
                continue
            g, pair = divmod(int(np.nanargmin(d)), d.shape[1])
            if worst_sep is None or d[g, pair] < worst_sep[0]:
                worst_sep = (float(d[g, pair]), float(grid[first + g]), sysids[int(i[pair])],
                             sysids[int(j[pair])])
    if worst_sep is not None and worst_sep[0] < separation_m:
        breaches.append(Breach("separation", worst_sep[2:], worst_sep[1], worst_sep[0], separation_m))
    start, end = aligned.window_s
    unobserved = [gap for (t, _), sysid in zip(aligned.samples, sysids, strict=True)
                  for gap in _gaps(sysid, t, start, end, max_gap_s)]
    return Verdict(
        min_separation_m=None if worst_sep is None else worst_sep[0],
        separation_at=None if worst_sep is None else (round(worst_sep[1], 3), worst_sep[2], worst_sep[3]),
        min_clearance_m=None if worst_clear is None else worst_clear[0],
        clearance_at=None if worst_clear is None else (round(worst_clear[1], 3), worst_clear[2]),
        clearance_by_vehicle_m=tuple(per_vehicle), breaches=tuple(breaches), unobserved=tuple(unobserved),
        samples=int(sum(t.size for t, _ in aligned.samples)))
