"""Geodetic <-> local NED conversion about the shared EKF origin (PX4's azimuthal equidistant projection).

PX4 maps its local frame to latitude/longitude with an azimuthal equidistant projection about the EKF
origin (``map_projection`` in PX4's geo library, Earth radius 6 371 000 m). The sim uses the same so that
GLOBAL_POSITION_INT and LOCAL_POSITION_NED agree the way they do on a real vehicle. Vectorized over
arrays of points; angles in degrees at this edge only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

EARTH_RADIUS_M = 6_371_000.0

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The local NED origin: latitude/longitude in degrees, altitude AMSL in metres (z = 0 there)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    # the origin's trigonometry, computed once: telemetry projects every vehicle at 50 Hz
    _lon0: float = field(init=False, repr=False, compare=False)
    _sin_lat0: float = field(init=False, repr=False, compare=False)
    _cos_lat0: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (-90.0 < self.lat_deg < 90.0) or not (-180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin latitude/longitude out of range: {self.lat_deg}, {self.lon_deg}")
        if not np.isfinite(self.alt_m):
            raise ValueError(f"origin altitude must be finite, got {self.alt_m}")
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        for name, value in (
            ("_lon0", lon0),
            ("_sin_lat0", math.sin(lat0)),
            ("_cos_lat0", math.cos(lat0)),
        ):
            object.__setattr__(self, name, value)

    def to_global(self, north_m: FloatArray, east_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Latitude and longitude in degrees of local points (arrays of the same shape)."""
        lon0, sin_lat0, cos_lat0 = self._lon0, self._sin_lat0, self._cos_lat0
        x = np.asarray(north_m, dtype=np.float64) / EARTH_RADIUS_M
        y = np.asarray(east_m, dtype=np.float64) / EARTH_RADIUS_M
        c = np.hypot(x, y)
        # sin(c)/c -> 1 at the origin itself, where the formulas below become 0/0
        sinc = np.sinc(c / np.pi)
        cos_c = np.cos(c)
        lat = np.arcsin(cos_c * sin_lat0 + x * sinc * cos_lat0)
        lon = lon0 + np.arctan2(y * sinc, cos_lat0 * cos_c - x * sin_lat0 * sinc)
        return np.degrees(lat), np.degrees(lon)

    def to_local(self, lat_deg: FloatArray, lon_deg: FloatArray) -> tuple[FloatArray, FloatArray]:
        """North and east in metres of geodetic points (arrays of the same shape)."""
        lon0, sin_lat0, cos_lat0 = self._lon0, self._sin_lat0, self._cos_lat0
        lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
        dlon = np.radians(np.asarray(lon_deg, dtype=np.float64)) - lon0
        cos_arg = np.clip(sin_lat0 * np.sin(lat) + cos_lat0 * np.cos(lat) * np.cos(dlon), -1.0, 1.0)
        c = np.arccos(cos_arg)
        k = np.where(np.abs(c) > 0.0, c / np.where(np.abs(c) > 0.0, np.sin(c), 1.0), 1.0)
        north = k * (cos_lat0 * np.sin(lat) - sin_lat0 * np.cos(lat) * np.cos(dlon)) * EARTH_RADIUS_M
        east = k * np.cos(lat) * np.sin(dlon) * EARTH_RADIUS_M
        return north, east


def local_origins(spawn_ned_m: FloatArray, mode: str, scatter_m: float, seed: int) -> FloatArray:
    """Each vehicle's EKF origin in the fleet frame: the fleet origin for every vehicle (``fleet``), or
    the vehicle's own spawn point (``vehicle``, as a vehicle booted there), moved by up to
    ``scatter_m / 2`` in a seeded random direction so the origins spread over ``scatter_m`` metres (a
    vehicle powered up elsewhere and carried to its slot). On the ground: z = 0."""
    spawn = np.asarray(spawn_ned_m, dtype=np.float64)
    if mode == "fleet":
        return np.zeros_like(spawn)
    origins = spawn.copy()
    origins[:, :2] += _disc_offsets(np.random.default_rng(seed), len(spawn), scatter_m / 2.0)
    origins[:, 2] = 0.0
    return origins


def _disc_offsets(rng: np.random.Generator, count: int, radius_m: float) -> FloatArray:
    """(count, 2) uniform random offsets in a disc of `radius_m`."""
    radius = radius_m * np.sqrt(rng.random(count))
    angle = rng.uniform(0.0, 2.0 * math.pi, count)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def scatter_spawns(spawn_ned_m: FloatArray, scatter_m: float, spacing_m: float, seed: int) -> FloatArray:
    """The spawn points moved by seeded random offsets of up to ``scatter_m / 2`` (homes scattered as a
    fleet set down anywhere near its slots: the assembly then flies them in), redrawn until every pair
    is at least ``spacing_m`` apart. The caller keeps the scatter clear of obstacles."""
    spawn = np.asarray(spawn_ned_m, dtype=np.float64)
    if scatter_m <= 0.0 or len(spawn) < 2:
        return spawn
    rng = np.random.default_rng(seed + 1)  # not the origins' draw
    while True:
        moved = spawn.copy()
        moved[:, :2] += _disc_offsets(rng, len(spawn), scatter_m / 2.0)
        gaps = np.hypot(*(moved[:, None, :2] - moved[None, :, :2]).transpose(2, 0, 1))
        if np.min(gaps[np.triu_indices(len(spawn), k=1)]) >= spacing_m:
            return moved
