"""The floor image in the steering phase of eq. 3.8 (``[sar] floor_reflection``; docs/pipeline.md).

Tried as the estimate against the floor bounce of the realistic preset and not
on in any packaged configuration (docs/pipeline.md, "The floor image in the
steering phase"); the region's floor rival sums with it
(:mod:`rlsar.sar.floor_rival`); :func:`rlsar.sar.hologram.holograms_reference`
holds its numpy form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from rlsar.sar.kernel_math import VOXEL_BLOCK as _VOXEL_BLOCK
from rlsar.sar.kernel_math import F as _F
from rlsar.sar.kernel_math import sin_cos


@dataclass(frozen=True)
class FloorImage:
    """The floor bounce in the steering phase of eq. 3.8 (docs/pipeline.md, "Floor image").

    A tag at v over a reflecting floor at height ``z`` is also seen through its
    image v' = (x, y, 2z − v_z): one way, the channel is
    h = 1 + Γ (r0/r') e^{−j k1 (r' − r0)} (r0 = |a − v|, r' = |a − v'|,
    k1 = 2π/λ), and the reader's round-trip phase is 2 k1 r0 − arg(h²). The
    kernels then compare each read with that phase instead of 2 k1 r0:
    the term of eq. 3.8 is multiplied by (h̄/|h|)^(2m), where m = 2 when the
    compared phase is doubled (π-ambiguous reader in channel mode), else 1.

    Γ is scaled by the reader antenna's amplitude pattern, (cos θ'/cos θ0)^(q/2)
    for a cos^q power pattern pointing down (q = 0: an isotropic antenna).

    Attributes:
        reflection: Γ, the floor's amplitude reflection coefficient, in [0, 0.7].
        z: the floor's height [m].
        phase_multiple: m above (1, or 2 for doubled phases).
        pattern_exponent: q of the antenna's power pattern.
    """

    reflection: float
    z: float = 0.0
    phase_multiple: int = 1
    pattern_exponent: float = 0.0


@numba.njit(parallel=True, cache=True, fastmath=True)
def holograms_floor_numba(vx, vy, vz, px, py, pz, phase, wavenumber, weight, offsets,
                          gamma, floor_z, multiple, half_q):  # pragma: no cover - jitted
    """The hologram kernel of :mod:`rlsar.sar.hologram` with the floor image in each term."""
    n_groups = offsets.shape[0] - 1
    n_vox = vx.shape[0]
    out = np.empty((n_groups, n_vox), dtype=np.complex64)  # single precision, as summed
    n_blocks = (n_vox + _VOXEL_BLOCK - 1) // _VOXEL_BLOCK
    inv_2m = _F(0.5) / _F(multiple)
    two_floor = _F(2.0) * floor_z
    for blk in numba.prange(n_blocks):
        v0 = blk * _VOXEL_BLOCK
        v1 = min(n_vox, v0 + _VOXEL_BLOCK)
        bx, by, bz = vx[v0:v1], vy[v0:v1], vz[v0:v1]
        re = np.empty(v1 - v0, dtype=np.float32)
        im = np.empty(v1 - v0, dtype=np.float32)
        for g in range(n_groups):
            re[:] = 0.0
            im[:] = 0.0
            for i in range(offsets[g], offsets[g + 1]):
                ax, ay, az = px[i], py[i], pz[i]
                k, phi, w = wavenumber[i], phase[i], weight[i]
                k1 = k * inv_2m
                for v in range(v1 - v0):
                    dx = ax - bx[v]
                    dy = ay - by[v]
                    dz = az - bz[v]
                    dzi = az + bz[v] - two_floor
                    h2 = dx * dx + dy * dy
                    r0 = math.sqrt(h2 + dz * dz)
                    rp = math.sqrt(h2 + dzi * dzi)
                    s, c = sin_cos(k * r0 - phi)
                    sb, cb = sin_cos(k1 * (rp - r0))
                    cos_ratio = (dzi * r0) / (max(dz, _F(1e-3)) * rp)
                    amp = gamma * r0 / rp * math.exp(half_q * math.log(cos_ratio))
                    # conj(h) / |h| with h = 1 + amp·e^{-jβ}: (1 + amp cos β, amp sin β) / |h|
                    hr = _F(1.0) + amp * cb
                    hi = amp * sb
                    norm = _F(1.0) / (hr * hr + hi * hi)
                    # (conj(h)/|h|)^2 = conj(h)^2 / |h|^2
                    ur = (hr * hr - hi * hi) * norm
                    ui = _F(2.0) * hr * hi * norm
                    if multiple == 2:
                        ur, ui = ur * ur - ui * ui, _F(2.0) * ur * ui
                    re[v] += w * (c * ur - s * ui)
                    im[v] += w * (c * ui + s * ur)
            for v in range(v1 - v0):
                out[g, v0 + v] = complex(re[v], im[v])
    return out
