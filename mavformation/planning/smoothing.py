"""Path post-processing (docs/algorithms.md §3): shortcut, certified cubic B-spline, the path tape.

Pipeline (`postprocess`):
1. `shortcut`: the greedy shortcut of §3.1 (farthest visible point by galloping search, exact checks).
2. `tighten` (beyond the spec, for the length targets): a few rounds of "densify the polyline, shortcut
   again" (with a galloping search for the farthest visible point). Each round pulls the corners toward
   the taut string of the same homotopy class; every accepted segment is exactly checked, so validity is
   kept. It stops as soon as a round shortens the path by less than 0.1%.
3. Smoothing (`approx`, default): the polyline is the control polygon of a clamped uniform cubic
   B-spline. Certificate: each polynomial piece lies in the convex hull of its 4 control points, so the
   curve is free if every window's hull is (exact: two cheap sufficient tests, a disc and a capsule that
   hold the window, then the world's exact hull test). Failing windows are repaired by inserting the
   midpoints of their control-polygon segments, up to 6 rounds; then a 0.05 m sampled check
   (certificate 'sampled'); then the polyline with exactly certified circular-arc corner fillets
   (certificate 'polyline').
   `interp` fits an interpolating spline through the waypoints (paper-literal) and checks it by sampling.
4. `curve_tape` / `polyline_tape`: resampling at uniform arc length (spacing L / ceil(L / Δs) <= Δs),
   heading and curvature from the spline derivatives, clearance to the RAW obstacles (§3.3).
`raw_tape` is the paper-faithful baseline-B / baseline-A variant (§3.4): the raw polyline, resampled only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline, splprep

from mavformation.config import PlannerConfig
from mavformation.tape import Certificate, PathTape
from mavformation.world import FreeSpace

FloatArray = NDArray[np.float64]

_REPAIR_ROUNDS = 6
_SAMPLED_SPACING_M = 0.05
_FILLET_RADII_M = (2.0, 1.0, 0.5, 0.25, 0.125, 0.0625)
_TIGHTEN_SPACINGS_M = (2.0, 1.0, 0.5, 0.25)


@dataclass(frozen=True, slots=True)
class Smoothed:
    """The result of post-processing one planned path.

    pruned_xy_m: (P, 2) the polyline after shortcut (+ tightening), the control polygon's source.
    tape:        the certified, uniformly resampled tape.
    repair_rounds: hull-repair rounds used (0 = the first spline was certified).
    prune_s, smooth_s, tape_s: stage times (shortcut + tightening; spline + certificate; resampling with
                   clearance), 0 when no clock was given.
    """

    pruned_xy_m: FloatArray
    tape: PathTape
    repair_rounds: int
    prune_s: float = 0.0
    smooth_s: float = 0.0
    tape_s: float = 0.0


def polyline_length(points: ArrayLike) -> float:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T))) if p.shape[0] > 1 else 0.0


# ---- pruning ---------------------------------------------------------------------------------------

def shortcut(path: ArrayLike, space: FreeSpace) -> FloatArray:
    """§3.1 greedy shortcut: from each kept point jump to the farthest point still visible.

    The farthest visible index is found by galloping (i+2, i+4, i+8, ...) and bisection with exact scalar
    checks, O(log n) per kept point instead of the spec's O(n) scan from the end; when visibility along
    the path is not monotone this may keep a point the full scan would skip (never an invalid segment).
    """
    return _gallop_shortcut(np.asarray(path, dtype=np.float64).reshape(-1, 2), space)


def _densify(p: FloatArray, spacing_m: float) -> FloatArray:
    seg = np.diff(p, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing_m).astype(np.int64))
    t = np.concatenate([np.arange(k) / k for k in n])
    idx = np.repeat(np.arange(len(n)), n)
    return np.vstack([p[idx] + t[:, None] * seg[idx], p[-1:]])


def _gallop_shortcut(p: FloatArray, space: FreeSpace) -> FloatArray:
    """Greedy shortcut whose farthest visible point is found by galloping + bisection (O(log n) checks)."""
    xs, ys = p[:, 0].tolist(), p[:, 1].tolist()
    free = space.segment_free_xy
    last = len(xs) - 1
    out = [0]
    i = 0
    while i < last:
        lo, hi, step = i + 1, last + 1, 1  # [i, lo] free (a sub-segment of the input); hi: blocked
        while lo < last:
            probe = min(i + 2 * step, last)
            if free(xs[i], ys[i], xs[probe], ys[probe]):
                lo, step = probe, 2 * step
            else:
                hi = probe
                break
        while hi - lo > 1 and hi <= last:
            mid = (lo + hi) // 2
            if free(xs[i], ys[i], xs[mid], ys[mid]):
                lo = mid
            else:
                hi = mid
        i = lo
        out.append(i)
    return np.asarray(p[out])


def tighten(path: ArrayLike, space: FreeSpace) -> FloatArray:
    """Rounds of densify + galloping shortcut at 2, 1, 0.5, 0.25 m; stop when a round gains < 0.1%.

    Forward passes only: their vertices stay on the input path, so a corner that only a point beyond it
    can see past survives (up to ~8% on a few U-trap BI-RRT paths). A backward pass per round cuts it,
    but the tauter path needs more hull repairs: measured -0.8% mean tape length, +75% post-processing
    time on the random maps (+25% with one backward pass at 2 m), against a 10 ms budget, so it is not
    done. No local shortening moves a path to the other side of an obstacle: a tree path in a longer
    homotopy class stays longer than the optimum whatever the post-processing.
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    length = polyline_length(p)
    for spacing in _TIGHTEN_SPACINGS_M:
        q = _gallop_shortcut(_densify(p, spacing), space)
        new_length = polyline_length(q)
        if new_length < length:
            p, gained = q, (length - new_length) / length
            length = new_length
            if gained < 1e-3:
                break
    return p


# ---- the hull certificate ----------------------------------------------------------------------------

def window_free(c: FloatArray, space: FreeSpace) -> bool:
    """Exact: the convex hull of the control points c (k, 2) lies in the free space.

    Two cheap sufficient tests first, then the world's exact hull test:
    1. the disc around the points' centroid that holds them all is clear by the grid's lower bound;
    2. the capsule of radius r around segment c0–c_last (r = farthest point from it) is clear — it is
       convex and holds every point, hence the hull (plus all points inside the convex shrunk bounds).
    Both need rho > 0 to be meaningful, which every planner free space has.
    """
    b = space.bounds
    xs, ys = c[:, 0].tolist(), c[:, 1].tolist()
    if not (min(xs) >= b.xmin and max(xs) <= b.xmax and min(ys) >= b.ymin and max(ys) <= b.ymax):
        return False
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    if space.clearance_lb_xy(mx, my) >= max(math.hypot(x - mx, y - my) for x, y in zip(xs, ys, strict=True)):
        return True
    ax, ay, ex, ey = xs[0], ys[0], xs[-1], ys[-1]
    dx, dy = ex - ax, ey - ay
    den = dx * dx + dy * dy
    r = 0.0
    for x, y in zip(xs, ys, strict=True):
        t = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / den)) if den > 0.0 else 0.0
        r = max(r, math.hypot(x - ax - t * dx, y - ay - t * dy))
    if _capsule_clear(space, (ax, ay, ex, ey), r):
        return True
    return space.hull_free(c)


def _capsule_clear(space: FreeSpace, seg: tuple[float, float, float, float], r: float) -> bool:
    """Exact: every point within r of segment seg is free of the inflated obstacles (bounds excluded).

    Traced on the grid's clearance lower bound L(p): the disc of radius L around p holds the capsule's
    cross-sections within sqrt(L² − r²) of p along the line, so the trace jumps that far; where the bound
    gets too small to make progress, the exact scalar capsule test decides the rest.
    """
    ax, ay, bx, by = seg
    length = math.hypot(bx - ax, by - ay)
    ux, uy = ((bx - ax) / length, (by - ay) / length) if length > 0.0 else (0.0, 0.0)
    t, lb = 0.0, space.clearance_lb_xy
    while True:
        px, py = ax + ux * t, ay + uy * t
        clear = lb(px, py)
        reach = math.sqrt(clear * clear - r * r) if clear > r else 0.0
        # the first disc (clear > r at a) also holds a's round cap; b's cap needs the disc at b
        if reach < 0.05 or (t + reach >= length and lb(bx, by) < r):
            # the capsule of [p, b] holds everything not yet covered
            return space.scalar.segment_clear(px, py, bx, by, space.rho_m + r)
        t += reach
        if t >= length:
            return True


def _knots(n_c: int) -> FloatArray:
    return np.concatenate([np.zeros(4), np.linspace(0.0, 1.0, n_c - 2)[1:-1], np.ones(4)])


def _at_least_four(c: FloatArray) -> FloatArray:
    """Insert segment midpoints until there are >= 4 points (a cubic needs 4 control points)."""
    while c.shape[0] < 4:
        mids = (c[:-1] + c[1:]) / 2.0
        out = np.empty((2 * c.shape[0] - 1, 2))
        out[0::2], out[1::2] = c, mids
        c = out
    return c


def certified_bspline(polyline: FloatArray, space: FreeSpace,
                      control_spacing_m: float) -> tuple[BSpline, int, bool]:
    """§3.2 approx mode: (clamped cubic B-spline, repair rounds used, hull certificate holds)."""
    c = _at_least_four(_densify(polyline, control_spacing_m))
    known: dict[bytes, bool] = {}  # repair leaves most windows untouched: test each distinct one once

    def ok(window: FloatArray) -> bool:
        key = window.tobytes()
        if key not in known:
            known[key] = window_free(window, space)
        return known[key]

    for rounds in range(_REPAIR_ROUNDS + 1):
        bad = [i for i in range(c.shape[0] - 3) if not ok(c[i:i + 4])]
        if not bad:
            return BSpline(_knots(c.shape[0]), c, 3), rounds, True
        if rounds == _REPAIR_ROUNDS:
            break
        split = np.zeros(c.shape[0] - 1, dtype=bool)  # control-polygon segments to halve
        for i in bad:
            split[i:i + 3] = True
        mids = (c[:-1][split] + c[1:][split]) / 2.0
        order = np.concatenate([np.arange(c.shape[0]), np.nonzero(split)[0] + 0.5])
        c = np.vstack([c, mids])[np.argsort(order, kind="stable")]
    return BSpline(_knots(c.shape[0]), c, 3), _REPAIR_ROUNDS, False


def _sampled_free(curve: BSpline, space: FreeSpace, length_m: float) -> bool:
    """Dense check of the curve: every chord between samples <= 0.05 m apart is exactly free."""
    n = max(2, math.ceil(length_m / _SAMPLED_SPACING_M) * 2)
    xy = np.asarray(curve(np.linspace(0.0, 1.0, n)))
    return bool(np.all(space.segments_free(xy[:-1], xy[1:])))


def interp_spline(polyline: FloatArray, space: FreeSpace, spacing_m: float) -> BSpline | None:
    """§3.2 interp mode: interpolating cubic through the waypoints, refit with midpoints where it clips.

    The waypoints are densified to `spacing_m` first: through a few far-apart corners an interpolating
    cubic overshoots by metres (found by the property test: a 14 % longer tape); through points every
    Δ_cp it stays within centimetres of the polyline except right at the corners.
    """
    p = _at_least_four(_densify(polyline, spacing_m))
    for _ in range(_REPAIR_ROUNDS + 1):
        u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
        u /= u[-1]
        (t, coeffs, k), _ = splprep([p[:, 0], p[:, 1]], u=u, k=3, s=0)
        curve = BSpline(t, np.stack(coeffs, axis=1), k)
        n = max(2, math.ceil(polyline_length(p) / _SAMPLED_SPACING_M) * 2)
        s = np.linspace(0.0, 1.0, n)
        xy = np.asarray(curve(s))
        ok = space.segments_free(xy[:-1], xy[1:])
        if np.all(ok):
            return curve
        seg = np.unique(np.clip(np.searchsorted(u, s[:-1][~ok], side="right") - 1, 0, len(p) - 2))
        mids = (p[seg] + p[seg + 1]) / 2.0
        order = np.concatenate([np.arange(len(p)), seg + 0.5])
        p = np.vstack([p, mids])[np.argsort(order, kind="stable")]
    return None


def raw_distance(space: FreeSpace, points: FloatArray) -> FloatArray:
    """Exact distance of each point to the raw obstacles, culled per obstacle by bounding box.

    Each obstacle is evaluated only at the points whose best distance so far could still be beaten by it
    (bbox gap < best): the same numbers as `World.distance`, a fraction of the work on long tapes. An
    obstacle-free world reports the workspace diagonal (tapes store finite clearances).
    """
    p = points
    w, h = space.world.bounds.size_m
    cap = math.hypot(w, h)
    boxes = np.array([o.bbox for o in space.world.obstacles], dtype=np.float64).reshape(-1, 4)
    if boxes.shape[0] == 0:
        return np.full(p.shape[0], cap)
    gx = np.maximum(np.maximum(boxes[:, None, 0] - p[None, :, 0], p[None, :, 0] - boxes[:, None, 2]), 0.0)
    gy = np.maximum(np.maximum(boxes[:, None, 1] - p[None, :, 1], p[None, :, 1] - boxes[:, None, 3]), 0.0)
    gap = np.hypot(gx, gy)  # (M, P) lower bounds on the distance to each obstacle
    # start from the grid's exact upper bound d(node) + |p - node| (finite within the grid's cap), else
    # from the obstacle with the nearest bbox; then evaluate an obstacle only where its bbox is closer
    g = space.grid
    i = np.clip(np.floor((p[:, 0] - g.x0) * g.inv_h + 0.5).astype(np.int64), 0, g.nx - 1)
    j = np.clip(np.floor((p[:, 1] - g.y0) * g.inv_h + 0.5).astype(np.int64), 0, g.ny - 1)
    dn = g.array[j, i]
    e = np.hypot(p[:, 0] - (g.x0 + i * g.h), p[:, 1] - (g.y0 + j * g.h))
    best = np.where(dn < g.cap_m, dn + e, np.inf)
    first = np.where(np.isinf(best), np.argmin(gap, axis=0), -1)
    for k, o in enumerate(space.world.obstacles):
        rows = np.nonzero(first == k)[0]
        if rows.size:
            best[rows] = np.maximum(o.signed_distance(p[rows]), 0.0)
    # the nearest obstacle's bbox gap is <= its distance <= the bound, so it is always evaluated here
    for k, o in enumerate(space.world.obstacles):
        rows = np.nonzero((gap[k] <= best) & (first != k))[0]
        if rows.size:
            best[rows] = np.minimum(best[rows], np.maximum(o.signed_distance(p[rows]), 0.0))
    return np.asarray(best)


# ---- tapes ---------------------------------------------------------------------------------------

def _uniform_s(length_m: float, spacing_m: float) -> FloatArray:
    n = max(1, math.ceil(length_m / spacing_m - 1e-9))
    return np.asarray(np.linspace(0.0, length_m, n + 1))


def curve_tape(curve: BSpline, space: FreeSpace, spacing_m: float, certificate: Certificate) -> PathTape:
    """§3.3: arc-length resampling of a parametric curve on [0, 1] with derivative heading/curvature."""
    approx_len = polyline_length(np.asarray(curve(np.linspace(0.0, 1.0, 200))))
    u = np.linspace(0.0, 1.0, max(2000, math.ceil(50 * approx_len)))
    xy = np.asarray(curve(u))
    sigma = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    s = _uniform_s(float(sigma[-1]), spacing_m)
    uk = np.interp(s, sigma, u)
    pts = np.asarray(curve(uk))
    pts[0], pts[-1] = xy[0], xy[-1]
    d1 = np.asarray(curve(uk, 1))
    d2 = np.asarray(curve(uk, 2))
    speed2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
    heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(speed2, 1e-18) ** 1.5
    return PathTape(s, pts, heading, kappa, raw_distance(space, pts), certificate)


def polyline_tape(polyline: FloatArray, space: FreeSpace, spacing_m: float,
                  certificate: Certificate) -> PathTape:
    """Uniform resampling of a polyline: heading of the segment, curvature = dψ/ds of the samples."""
    p = polyline
    seg_len = np.hypot(*np.diff(p, axis=0).T)
    keep = np.concatenate([[True], seg_len > 1e-12])
    p = p[keep]
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    s = _uniform_s(float(cum[-1]), spacing_m)
    pts = np.stack([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])], axis=1)
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, p.shape[0] - 2)
    d = p[seg + 1] - p[seg]
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    kappa = np.gradient(heading, s) if s.shape[0] > 1 else np.zeros_like(s)
    return PathTape(s, pts, heading, kappa, raw_distance(space, pts), certificate)


def filleted_polyline(polyline: FloatArray, space: FreeSpace) -> FloatArray:
    """The polyline with circular-arc corner fillets (radius 2 m, halved until certified free).

    An arc tangent to both legs lies in the triangle (T1, V, T2) of its tangent points and the corner,
    so `window_free` on that triangle certifies it exactly. Returned densely sampled (arcs every ~5°).
    """
    p = polyline
    out = [p[0]]
    start = p[0]
    for k in range(1, p.shape[0] - 1):
        v, a, b = p[k], start, p[k + 1]
        u1, u2 = (a - v), (b - v)
        l1, l2 = float(np.hypot(*u1)), float(np.hypot(*u2))
        u1, u2 = u1 / l1, u2 / l2
        half = math.acos(max(-1.0, min(1.0, float(u1 @ u2)))) / 2.0  # half the interior angle
        arc = None
        if 1e-6 < half < math.pi / 2 - 1e-6:
            for r in _FILLET_RADII_M:
                tan_len = r / math.tan(half)
                if tan_len > 0.5 * min(l1, l2):
                    continue
                t1, t2 = v + tan_len * u1, v + tan_len * u2
                if window_free(np.stack([t1, v, t2]), space):
                    arc = _arc(t1, t2, v, r, half)
                    break
        if arc is None:
            out.append(v)
            start = v
        else:
            out.extend(arc)
            start = arc[-1]
    out.append(p[-1])
    return np.asarray(out)


def _arc(t1: FloatArray, t2: FloatArray, v: FloatArray, r: float, half: float) -> list[FloatArray]:
    bis = (t1 + t2) / 2.0 - v
    center = v + bis / float(np.hypot(*bis)) * (r / math.sin(half))
    a1 = math.atan2(t1[1] - center[1], t1[0] - center[0])
    a2 = math.atan2(t2[1] - center[1], t2[0] - center[0])
    sweep = (a2 - a1 + math.pi) % (2.0 * math.pi) - math.pi
    n = max(2, math.ceil(abs(sweep) / math.radians(5.0)))
    ang = a1 + sweep * np.linspace(0.0, 1.0, n + 1)
    return list(center + r * np.stack([np.cos(ang), np.sin(ang)], axis=1))


def _smooth(pruned: FloatArray, space: FreeSpace,
            config: PlannerConfig) -> tuple[Certificate, BSpline | None, FloatArray, int]:
    """(certificate, curve or None, polyline used when no curve, repair rounds) per §3.2."""
    if config.smoothing == "none":
        return "polyline", None, pruned, 0
    if config.smoothing == "approx":
        curve, rounds, certified = certified_bspline(pruned, space, config.control_spacing_m)
        if certified:
            return "hull", curve, pruned, rounds
        if _sampled_free(curve, space, polyline_length(pruned)):
            return "sampled", curve, pruned, rounds
    else:
        fitted = interp_spline(pruned, space, config.control_spacing_m)
        if fitted is not None:
            return "sampled", fitted, pruned, 0
    return "polyline", None, filleted_polyline(pruned, space), _REPAIR_ROUNDS


def postprocess(path: ArrayLike, space: FreeSpace, config: PlannerConfig,
                clock: Callable[[], float] | None = None) -> Smoothed:
    """§3.1–§3.3 for a planned (valid) path: prune, smooth with a certificate, resample into a tape.

    With a `clock`, the three stage times are recorded in the result (else they are 0). A path of zero
    length (start == goal) has no tape: ValueError.
    """
    tick = clock if clock is not None else _no_clock
    t0 = tick()
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if polyline_length(p) <= 0.0:
        raise ValueError("path: zero length (start == goal), there is no tape to resample")
    pruned = tighten(shortcut(p, space), space) if config.prune else p
    t1 = tick()
    certificate, curve, polyline, rounds = _smooth(pruned, space, config)
    t2 = tick()
    spacing = config.tape_spacing_m
    tape = (curve_tape(curve, space, spacing, certificate) if curve is not None
            else polyline_tape(polyline, space, spacing, certificate))
    return Smoothed(pruned, tape, rounds, prune_s=t1 - t0, smooth_s=t2 - t1, tape_s=tick() - t2)


def _no_clock() -> float:
    return 0.0


def raw_tape(path: ArrayLike, space: FreeSpace, config: PlannerConfig) -> PathTape:
    """§3.4 paper-faithful variant: the raw polyline, resampled only (no pruning, no smoothing)."""
    return polyline_tape(np.asarray(path, dtype=np.float64).reshape(-1, 2), space,
                         config.tape_spacing_m, "polyline")
