"""The path tape: the certified centroid reference both the planner and the formation share.

Planning produces it (smoothing.py), formation consumes it (maneuver.py); living here keeps the two
packages independent of each other (docs/architecture.md §1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mavformation.arrays import frozen_array

Certificate = Literal["hull", "sampled", "polyline", "none"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PathTape:
    """A planar path resampled at uniform arc length (core frame: x east, y north, metres).

    Attributes (K samples):
        s_m:            (K,) arc length from the start, s_m[0] == 0, uniform spacing.
        xy_m:           (K, 2) positions.
        heading_rad:    (K,) tangent heading from +x, counter-clockwise, unwrapped.
        curvature_1_m:  (K,) signed curvature.
        clearance_m:    (K,) distance of each sample to the raw (uninflated) obstacles.
        certificate:    how collision freedom of the continuous curve was established.
    """

    s_m: FloatArray
    xy_m: FloatArray
    heading_rad: FloatArray
    curvature_1_m: FloatArray
    clearance_m: FloatArray
    certificate: Certificate

    def __post_init__(self) -> None:
        for name, tail in (("s_m", ()), ("xy_m", (2,)), ("heading_rad", ()), ("curvature_1_m", ()),
                           ("clearance_m", ())):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name, shape_tail=tail))
        k = self.s_m.shape[0]
        for name in ("xy_m", "heading_rad", "curvature_1_m", "clearance_m"):
            if getattr(self, name).shape[0] != k:
                raise ValueError(f"{name}: has {getattr(self, name).shape[0]} samples, s_m has {k}")
        if k < 2 or np.any(np.diff(self.s_m) <= 0.0) or self.s_m[0] != 0.0:
            raise ValueError("s_m: must start at 0 and increase strictly, with at least 2 samples")

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def position_at(self, s_m: float | FloatArray) -> FloatArray:
        """Linearly interpolated position(s) at arc length s (clamped to the tape)."""
        s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, self.length_m)
        x = np.interp(s, self.s_m, self.xy_m[:, 0])
        y = np.interp(s, self.s_m, self.xy_m[:, 1])
        return np.stack([x, y], axis=-1)

    def heading_at(self, s_m: float | FloatArray) -> FloatArray:
        """Interpolated (unwrapped) tangent heading at arc length s (clamped to the tape)."""
        s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, self.length_m)
        return np.asarray(np.interp(s, self.s_m, self.heading_rad), dtype=np.float64)
