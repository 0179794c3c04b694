"""One finiteness test for the hot paths (the codec's arrays, the policies' inputs and actions)."""

from __future__ import annotations

import math

import numpy as np


def all_finite(x: np.ndarray) -> bool:
    """Whether every element of a float array is finite, at the cost of one numpy call when it is:
    the sum of squares (one BLAS dot) is finite when every value is, as NaN and inf propagate; it may
    also overflow for huge finite values (beyond ~1e19 in float32), so a non-finite sum is confirmed
    element-wise."""
    return math.isfinite(np.vdot(x, x)) or bool(np.isfinite(x).all())
