"""Single-precision arithmetic shared by the hologram kernels of eq. 3.8.

The kernels walk blocks of ``VOXEL_BLOCK`` voxels (in parallel), and within a
block each read against every voxel: the innermost loop runs over contiguous
voxel coordinate columns, so LLVM vectorises it whatever the group's length
(a hopping reader's groups hold a handful of rows each), and a block's
accumulators stay in the L1 cache. The arithmetic is single precision (twice
the SIMD lanes of double): the phase k|a - v| - phi is then off by about 1e-5
rad, four orders below the reader's phase noise (0.087 rad), and a block's
sums by about 1e-5 of N. The sine and cosine are branch-free (:func:`sin_cos`)
instead of math.sin/math.cos, which numba cannot vectorise.
"""

from __future__ import annotations

import math

import numba
import numpy as np

VOXEL_BLOCK = 256  # voxels per parallel block
F = np.float32  # every constant of a kernel in single precision: a float64 literal would promote
_TWO_PI = np.float32(2.0 * math.pi)
_INV_TWO_PI = np.float32(1.0 / (2.0 * math.pi))


@numba.njit(inline="always")
def sin_cos(t):  # pragma: no cover - jitted
    """(sin t, cos t) in single precision, branch-free.

    The angle is reduced to [−π, π] with np.floor (which keeps float32;
    math.floor returns an integer and promotes), a Taylor series runs on a
    quarter of it (|u| ≤ π/4), then two double-angle steps.
    """
    t = t - _TWO_PI * np.floor(t * _INV_TWO_PI + F(0.5))
    u = F(0.25) * t
    u2 = u * u
    s = u * (F(1.0) + u2 * (F(-1.0 / 6) + u2 * (F(1.0 / 120) + u2 * F(-1.0 / 5040))))
    c = F(1.0) + u2 * (F(-0.5) + u2 * (F(1.0 / 24) + u2 * (F(-1.0 / 720) + u2 * F(1.0 / 40320))))
    s, c = F(2.0) * s * c, c * c - s * s
    return F(2.0) * s * c, c * c - s * s
