"""Small array helpers for the hot path: convert only when needed."""

from __future__ import annotations

import numpy as np

__all__ = ["f64", "f64_shaped"]


def f64(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array, without a copy when it already is one."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)


def f64_shaped(a, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` broadcast to ``shape`` as a contiguous float64 array (no work when it already is)."""
    if type(a) is np.ndarray and a.shape == shape and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(np.broadcast_to(a, shape), dtype=np.float64)
