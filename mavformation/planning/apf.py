"""The classic APF force model of docs/algorithms.md §2.1, shared by pure APF (baseline A) and BI-APF-RRT.

Attraction is quadratic within d* of the target and conic beyond (bounded magnitude k_att·d*); repulsion
is Khatib's FIRAS term summed over the inflated obstacles within ρ0. Distances to the *inflated*
obstacles are the raw distances minus ρ_infl; the push direction is from each obstacle's nearest point
to q (unchanged by the inflation). Map bounds are not force sources (§8.4).

Two evaluators of the static repulsion, both returning (F_rep,x, F_rep,y, ρ) with ρ the clearance to the
nearest inflated obstacle:
* `Repulsion` is exact at every call (scalar bbox-culled obstacle queries); baseline A uses it.
* `GriddedRepulsion` samples the exact field once per free space on a regular grid and interpolates
  bilinearly (~1 µs per call instead of tens). The force only *guides* the RRT extension (every step is
  still collision-checked exactly), so an interpolated direction is harmless; its one-off build cost is
  reported separately as setup time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mavformation.config import PlannerConfig
from mavformation.world import FreeSpace

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ApfGains:
    """k_att, d* (m), k_rep (m^3), ρ0 (m) of §2.1."""

    k_att: float
    attraction_cap_m: float
    k_rep: float
    influence_m: float

    @classmethod
    def from_config(cls, config: PlannerConfig) -> ApfGains:
        return cls(config.k_att, config.attraction_cap_m, config.k_rep, config.influence_m)


def attraction(qx: float, qy: float, tx: float, ty: float, gains: ApfGains) -> tuple[float, float]:
    """F_att(q; target): k_att·e within d*, k_att·d*·e/|e| beyond."""
    ex, ey = tx - qx, ty - qy
    d = math.hypot(ex, ey)
    if d > gains.attraction_cap_m:
        scale = gains.k_att * gains.attraction_cap_m / d
        return ex * scale, ey * scale
    return gains.k_att * ex, gains.k_att * ey


class NearObstacles(Protocol):
    """The slice of FreeSpace the force model needs (exact, scalar)."""

    @property
    def rho_m(self) -> float: ...

    def obstacles_near_xy(self, x: float, y: float,
                          max_m: float) -> list[tuple[int, float, float, float]]: ...


class RepulsionField(Protocol):
    def __call__(self, x: float, y: float) -> tuple[float, float, float]: ...


class Repulsion:
    """Exact FIRAS repulsion over the inflated obstacles within ρ0, in plain float math.

    Calling it at (x, y) returns (F_rep,x, F_rep,y, ρ), where ρ is the clearance to the nearest inflated
    obstacle (math.inf when none is within ρ0; bounds are not sources).
    """

    __slots__ = ("_k_rep", "_rho0", "_space")

    def __init__(self, space: NearObstacles, gains: ApfGains) -> None:
        self._space = space
        self._k_rep = gains.k_rep
        self._rho0 = gains.influence_m

    def __call__(self, x: float, y: float) -> tuple[float, float, float]:
        rho_infl, rho0, k_rep = self._space.rho_m, self._rho0, self._k_rep
        fx = fy = 0.0
        clearance = math.inf
        for _, d, qx, qy in self._space.obstacles_near_xy(x, y, rho_infl + rho0):
            rho = d - rho_infl
            clearance = min(clearance, max(rho, 0.0))
            if rho <= 0.0 or d <= 0.0:
                continue  # inside an inflated obstacle: no defined push direction (nodes never are)
            mag = k_rep * (1.0 / rho - 1.0 / rho0) / (rho * rho * d)
            fx += mag * (x - qx)
            fy += mag * (y - qy)
        return fx, fy, clearance


class GriddedRepulsion:
    """The repulsion field and clearance sampled on a regular grid over the free bounds, bilinearly
    interpolated. Queries outside the grid are clamped to its edge."""

    __slots__ = ("_cl", "_fx", "_fy", "_h", "_nx", "_ny", "_x0", "_y0")

    def __init__(self, space: FreeSpace, gains: ApfGains, spacing_m: float = 0.5) -> None:
        b = space.bounds
        h = float(spacing_m)
        x0, y0 = b.xmin - h, b.ymin - h
        nx = math.ceil((b.xmax - b.xmin) / h) + 3
        ny = math.ceil((b.ymax - b.ymin) / h) + 3
        rho_infl, rho0 = space.rho_m, gains.influence_m
        fx = np.zeros((ny, nx))
        fy = np.zeros((ny, nx))
        cl = np.full((ny, nx), math.inf)
        reach = rho_infl + rho0
        for obstacle in space.world.obstacles:
            bx0, by0, bx1, by1 = obstacle.bbox
            i0 = max(0, math.floor((bx0 - reach - x0) / h))
            i1 = min(nx - 1, math.ceil((bx1 + reach - x0) / h))
            j0 = max(0, math.floor((by0 - reach - y0) / h))
            j1 = min(ny - 1, math.ceil((by1 + reach - y0) / h))
            if i0 > i1 or j0 > j1:
                continue
            gx, gy = np.meshgrid(x0 + h * np.arange(i0, i1 + 1), y0 + h * np.arange(j0, j1 + 1))
            pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
            d, near = obstacle.distance_and_nearest(pts)
            away = pts - near
            rho = d - rho_infl
            # grid nodes inside the inflation band keep a large outward push (ρ floored at one cell), so
            # interpolation next to the boundary does not dilute the repulsion; raw-interior nodes push 0
            r = np.maximum(rho, h)
            firas = gains.k_rep * (1.0 / r - 1.0 / rho0) / r**2
            mag = np.where((d > 0.0) & (rho <= rho0), firas / np.maximum(d, 1e-12), 0.0)
            win = (slice(j0, j1 + 1), slice(i0, i1 + 1))
            fx[win] += (mag * away[:, 0]).reshape(gx.shape)
            fy[win] += (mag * away[:, 1]).reshape(gx.shape)
            np.minimum(cl[win], np.maximum(rho, 0.0).reshape(gx.shape), out=cl[win])
        self._x0, self._y0, self._h, self._nx, self._ny = x0, y0, h, nx, ny
        # flat Python lists: scalar list indexing is several times cheaper than numpy item access
        self._fx: list[float] = fx.ravel().tolist()
        self._fy: list[float] = fy.ravel().tolist()
        self._cl: list[float] = np.minimum(cl, 1e9).ravel().tolist()

    def __call__(self, x: float, y: float) -> tuple[float, float, float]:
        gx = min(max((x - self._x0) / self._h, 0.0), self._nx - 1.000001)
        gy = min(max((y - self._y0) / self._h, 0.0), self._ny - 1.000001)
        i, j = int(gx), int(gy)
        tx, ty = gx - i, gy - j
        k = j * self._nx + i
        k2 = k + self._nx
        w00, w01, w10, w11 = (1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty
        fx, fy, cl = self._fx, self._fy, self._cl
        return (w00 * fx[k] + w01 * fx[k + 1] + w10 * fx[k2] + w11 * fx[k2 + 1],
                w00 * fy[k] + w01 * fy[k + 1] + w10 * fy[k2] + w11 * fy[k2 + 1],
                w00 * cl[k] + w01 * cl[k + 1] + w10 * cl[k2] + w11 * cl[k2 + 1])

