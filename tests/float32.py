"""Comparing float32 results (a numpy policy against SB3's torch one, ...) within float32 precision.

Two float32 computations of the same formula differ by rounding that grows with the size of the values
and with how the sums were ordered (threads, BLAS kernels, the order tests ran in); a fixed absolute
tolerance is too tight for large values and too loose for tiny ones. Here the tolerance is a number of
float32 ulps of the larger of the value's own size and `scale` (the size of the terms it was summed
from, for values near zero)."""

from __future__ import annotations

from typing import Any

import numpy as np

EPS = float(np.finfo(np.float32).eps)
"""float32 machine epsilon, 2**-23 (~1.2e-7)."""
ULPS = 128
"""Default: 128 ulps (~1.5e-5 relative), the rounding of a few dozen float32 operations."""


def assert_f32_close(
    actual: Any, expected: Any, *, ulps: int = ULPS, scale: float = 1.0, err_msg: str = ""
) -> None:
    """|actual - expected| <= ulps * EPS * max(|expected|, scale), element by element."""
    tolerance = ulps * EPS
    np.testing.assert_allclose(actual, expected, rtol=tolerance, atol=tolerance * scale, err_msg=err_msg)
