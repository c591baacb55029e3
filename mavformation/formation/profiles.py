"""One-dimensional profiles along the tape: safe smoothing of shape scales and the speed profile.

Shape scales must never exceed what the geometry allows, so every smoother here returns a profile that is
pointwise <= its input (docs/algorithms.md §5.3). The speed profile imposes the rate limits of §5.5.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import minimum_filter1d, uniform_filter1d

from mavformation.config import MotionConfig

FloatArray = NDArray[np.float64]


def lipschitz_envelope(values: FloatArray, slope_per_m: float, spacing_m: float) -> FloatArray:
    """Largest slope-limited profile below `values`: min over σ' of values(σ') + k|σ - σ'|."""
    out = np.array(values, dtype=np.float64, copy=True)
    step = slope_per_m * spacing_m
    for k in range(1, out.size):
        out[k] = min(out[k], out[k - 1] + step)
    for k in range(out.size - 2, -1, -1):
        out[k] = min(out[k], out[k + 1] + step)
    return out


def erode_then_average(values: FloatArray, window_m: float, spacing_m: float) -> FloatArray:
    """Moving minimum over ±w/2 then moving average over w: smooth and still <= the input everywhere."""
    width = max(1, round(window_m / spacing_m))
    width += 1 - width % 2  # odd, so both filters are centred
    eroded = minimum_filter1d(values, size=width, mode="nearest")
    averaged: FloatArray = np.asarray(uniform_filter1d(eroded, size=width, mode="nearest"), dtype=np.float64)
    return averaged


def safe_scale_profile(required: FloatArray, lower: float, motion: MotionConfig, spacing_m: float,
                       window_m: float = 2.0) -> FloatArray:
    """§5.3: slope limit k_s = ṡ_max / v_ref, erode-then-average, clip to [lower, 1]."""
    slope = motion.max_scale_rate_1_s / motion.cruise_speed_m_s
    enveloped = lipschitz_envelope(np.clip(required, lower, 1.0), slope, spacing_m)
    return np.clip(erode_then_average(enveloped, window_m, spacing_m), lower, 1.0)


def speed_profile(sigma_m: FloatArray, curvature_1_m: FloatArray, rotation_rate_per_m: FloatArray,
                  scale_rate_per_m: FloatArray, motion: MotionConfig) -> FloatArray:
    """§5.5 speed v(σ): per-sample caps, then forward/backward acceleration passes, v = 0 at both ends.

    rotation_rate_per_m is |dθ/dσ| (the tape curvature when θ = ψ); scale_rate_per_m is
    max(|ds⊥/dσ|, |ds∥/dσ|).
    """
    tiny = 1e-9
    cap = np.full(sigma_m.shape, motion.cruise_speed_m_s)
    cap = np.minimum(cap, np.sqrt(motion.max_lateral_accel_m_s2 / np.maximum(np.abs(curvature_1_m), tiny)))
    cap = np.minimum(cap, motion.max_rotation_rate_rad_s / np.maximum(rotation_rate_per_m, tiny))
    cap = np.minimum(cap, motion.max_scale_rate_1_s / np.maximum(scale_rate_per_m, tiny))
    v: FloatArray = np.array(cap, dtype=np.float64, copy=True)
    v[0] = v[-1] = 0.0
    ds = np.diff(sigma_m)
    two_a = 2.0 * motion.max_accel_m_s2
    for k in range(1, v.size):
        v[k] = min(v[k], float(np.sqrt(v[k - 1] ** 2 + two_a * ds[k - 1])))
    for k in range(v.size - 2, -1, -1):
        v[k] = min(v[k], float(np.sqrt(v[k + 1] ** 2 + two_a * ds[k])))
    return v


def time_table(sigma_m: FloatArray, speed_m_s: FloatArray) -> FloatArray:
    """Arrival time at each station for the speed profile (trapezoidal in 1/v, exact for constant accel)."""
    ds = np.diff(sigma_m)
    mean_v = 0.5 * (speed_m_s[1:] + speed_m_s[:-1])
    if np.any(mean_v <= 0.0):
        raise ValueError("speed profile is zero over a whole tape segment; the tape is too short")
    return np.concatenate([[0.0], np.cumsum(ds / mean_v)])
