"""Read-only float arrays for frozen value types: one helper instead of a copy per module."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def frozen_array(value: object, name: str, *, shape_tail: tuple[int, ...] | None = None,
                 finite: bool = True) -> FloatArray:
    """A read-only float64 copy of `value`.

    `shape_tail` checks every axis after the first, e.g. `(2,)` for (K, 2) points, `()` for (K,);
    `finite` rejects NaN and infinities. Errors are ValueErrors that name `name`.
    """
    out = np.array(value, dtype=np.float64, copy=True)
    if shape_tail is not None and (out.ndim != 1 + len(shape_tail) or out.shape[1:] != shape_tail):
        expected = ", ".join(["K", *map(str, shape_tail)])
        raise ValueError(f"{name}: expected shape ({expected}), got {out.shape}")
    if finite and not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: contains non-finite values")
    out.setflags(write=False)
    return out
