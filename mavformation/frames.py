"""Frame conversions: planar core frame (x east, y north, altitude up) <-> MAVLink LOCAL_NED, and
geodetic <-> local tangent plane around a home point (equirectangular, good to ~1 cm over 1 km).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius


def enu_to_ned(xy_m: FloatArray, altitude_m: float | FloatArray) -> FloatArray:
    """(N, 2) core-frame positions (x east, y north) at altitude(s) -> (N, 3) LOCAL_NED."""
    xy = np.atleast_2d(np.asarray(xy_m, dtype=np.float64))
    alt = np.broadcast_to(np.asarray(altitude_m, dtype=np.float64), (xy.shape[0],))
    return np.stack([xy[:, 1], xy[:, 0], -alt], axis=1)


def ned_to_enu(ned_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(N, 3) LOCAL_NED -> ((N, 2) core-frame x east / y north, (N,) altitude up)."""
    ned = np.atleast_2d(np.asarray(ned_m, dtype=np.float64))
    return np.stack([ned[:, 1], ned[:, 0]], axis=1), -ned[:, 2]


def planar_to_ned(vec_xy: FloatArray, vertical_up: float | FloatArray = 0.0) -> FloatArray:
    """Velocities/accelerations: the same axis swap as positions (up becomes -down)."""
    return enu_to_ned(vec_xy, vertical_up)


def geodetic_to_ned(
    lat_deg: float | FloatArray, lon_deg: float | FloatArray, alt_m: float | FloatArray,
    home: tuple[float, float, float],
) -> FloatArray:
    """Geodetic (deg, deg, m AMSL) -> LOCAL_NED metres relative to `home` (lat, lon, alt AMSL)."""
    lat0, lon0, alt0 = home
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    north = np.radians(lat - lat0) * EARTH_RADIUS_M
    east = np.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    down = -(np.asarray(alt_m, dtype=np.float64) - alt0)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)


def ned_to_geodetic(ned_m: FloatArray, home: tuple[float, float, float]) -> FloatArray:
    """LOCAL_NED metres relative to `home` -> (..., 3) geodetic (lat deg, lon deg, alt m AMSL)."""
    lat0, lon0, alt0 = home
    ned = np.asarray(ned_m, dtype=np.float64)
    lat = lat0 + np.degrees(ned[..., 0] / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(ned[..., 1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return np.stack([lat, lon, alt0 - ned[..., 2]], axis=-1)
