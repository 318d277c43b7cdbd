"""SAR RF hologram of thesis §3.2.3: eq. 3.8 per coherent group over a voxel grid.

For a group of N reads with antenna positions a_i, compared phases φ_i and
wavenumbers k_i = 4π/λ_i (round trip, so k_i·|a_i − v| = 2π d_i/λ_i of
eq. 3.8), the likelihood of voxel v is

    P(v) = | S(v) | / N,   S(v) = Σ_i w_i exp(j (k_i |a_i − v| − φ_i))

with w_i = 1 for raw reads. The kernels return the complex sums S, so that a
cluster that grows over several scans is updated by adding the new reads'
sums. Two kernels pass the same tests: :func:`holograms_reference` (plain
numpy) and :func:`holograms_fast` (numba, single precision, parallel over voxels).

:func:`grow_cluster` and :func:`add_likelihood` turn a cluster's sum into its
weighted eq. 3.8 likelihood inside eq. 3.9's global hologram, in compiled
passes without temporaries.

:func:`bin_reads` shrinks the work before the kernel: consecutive reads of one
group whose antenna positions lie within a small fraction of λ are summed
into one row (their phasor sum at their mean position, weight = its
magnitude), which changes every term of S by less than k·b, the phase the
antenna covers within a bin.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from rlsar.config import GridConfig, RegionConfig
from rlsar.sar.floor_image import FloorImage, holograms_floor_numba
from rlsar.sar.groups import CoherentGroups
from rlsar.sar.kernel_math import VOXEL_BLOCK as _VOXEL_BLOCK
from rlsar.sar.kernel_math import sin_cos

_REFERENCE_CHUNK = 4_000_000  # voxel·reads per numpy block, bounds the temporary memory


@dataclass(frozen=True)
class VoxelGrid:
    """The discretised localization volume (thesis §3.2.3, footnote 3).

    Axes start at the region's lower bound and step by the voxel size up to
    the upper bound; a flat axis (low == high) has one level.
    """

    xs: np.ndarray
    ys: np.ndarray
    zs: np.ndarray

    @classmethod
    def from_settings(cls, region: RegionConfig, grid: GridConfig) -> VoxelGrid:
        """The grid of a region at the configured voxel size."""
        return cls(_axis(*region.x, grid.dx), _axis(*region.y, grid.dy), _axis(*region.z, grid.dz))

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels along x, y, z."""
        return (self.xs.shape[0], self.ys.shape[0], self.zs.shape[0])

    @property
    def size(self) -> int:
        """Number of voxels."""
        nx, ny, nz = self.shape
        return nx * ny * nz

    def points(self) -> np.ndarray:
        """Voxel centres, shape (size, 3) [m], x slowest and z fastest (C order of ``shape``)."""
        gx, gy, gz = np.meshgrid(self.xs, self.ys, self.zs, indexing="ij")
        return np.ascontiguousarray(np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()]))

    def point(self, flat_index: int) -> np.ndarray:
        """Centre of one voxel given its flat index [m]."""
        ix, iy, iz = np.unravel_index(flat_index, self.shape)
        return np.array([self.xs[ix], self.ys[iy], self.zs[iz]])


def _axis(lo: float, hi: float, step: float) -> np.ndarray:
    n = int(math.floor((hi - lo) / step + 1e-9)) + 1
    return np.round(lo + step * np.arange(n), 9)


def holograms_reference(points: np.ndarray, groups: CoherentGroups,
                        floor: FloorImage | None = None) -> np.ndarray:
    """The sums S_g(v) of eq. 3.8 for every group, plain numpy.

    Args:
        points: voxel centres, shape (M, 3) [m].
        groups: the tag's coherent groups.
        floor: the floor image in the steering phase, or ``None`` for the direct path alone.

    Returns:
        Complex sums, shape (G, M), complex128; P_g = |S_g| / N_g.
    """
    out = np.zeros((groups.n_groups, points.shape[0]), dtype=np.complex128)
    for g in range(groups.n_groups):
        a, b = groups.offsets[g], groups.offsets[g + 1]
        acc = np.zeros(points.shape[0], dtype=np.complex128)
        step = max(1, _REFERENCE_CHUNK // max(1, points.shape[0]))
        for lo in range(a, b, step):
            hi = min(b, lo + step)
            diff = groups.positions[lo:hi, None, :] - points[None, :, :]
            dist = np.sqrt(np.einsum("rvk,rvk->rv", diff, diff))
            k = groups.wavenumber[lo:hi, None]
            arg = k * dist - groups.phase_rad[lo:hi, None]
            term = groups.weights()[lo:hi, None] * np.exp(1j * arg)
            if floor is not None and floor.reflection > 0:
                image = points * np.array([1.0, 1.0, -1.0]) + np.array([0.0, 0.0, 2.0 * floor.z])
                d_img = groups.positions[lo:hi, None, :] - image[None, :, :]
                r_img = np.sqrt(np.einsum("rvk,rvk->rv", d_img, d_img))
                k1 = k / (2 * floor.phase_multiple)
                az = groups.positions[lo:hi, None, 2]
                # the antenna's cos^q power pattern: amplitude (cos θ_image / cos θ_direct)^(q/2)
                cos_ratio = ((az - image[None, :, 2]) / r_img
                             / np.maximum((az - points[None, :, 2]) / dist, 1e-6))
                amplitude = floor.reflection * cos_ratio ** (floor.pattern_exponent / 2) * dist / r_img
                h = 1.0 + amplitude * np.exp(-1j * k1 * (r_img - dist))
                term *= (np.conj(h) / np.abs(h)) ** (2 * floor.phase_multiple)
            acc += term.sum(axis=0)
        out[g] = acc
    return out


def holograms_fast(points: np.ndarray, groups: CoherentGroups,
                   floor: FloorImage | None = None) -> np.ndarray:
    """The sums of eq. 3.8, compiled with numba in single precision (complex64 out).

    Equal to the reference to about 1e-5 of the group's read count: the phase of
    each term is off by about 1e-5 rad, against 0.087 rad of reader noise.
    With a ``floor``, the steering phase includes the floor image (:class:`FloorImage`).
    """
    if groups.n_groups == 0:
        return np.zeros((0, points.shape[0]), dtype=np.complex64)
    f32 = np.float32
    args = (
        *(np.ascontiguousarray(points[:, i], dtype=f32) for i in range(3)),
        *(np.ascontiguousarray(groups.positions[:, i], dtype=f32) for i in range(3)),
        np.ascontiguousarray(groups.phase_rad, dtype=f32),
        np.ascontiguousarray(groups.wavenumber, dtype=f32),
        np.ascontiguousarray(groups.weights(), dtype=f32),
        np.ascontiguousarray(groups.offsets, dtype=np.int64),
    )
    if floor is None or floor.reflection <= 0:
        return _holograms_numba(*args)
    return holograms_floor_numba(*args, f32(floor.reflection), f32(floor.z),
                                 int(floor.phase_multiple), f32(floor.pattern_exponent / 2))


def bin_reads(groups: CoherentGroups, bin_m: float) -> CoherentGroups:
    """The same groups with runs of nearby reads summed into one row each.

    A bin starts at a read and takes the following reads of its group on the
    same wavenumber while they lie within ``bin_m`` of that first read. Its
    row is the mean antenna position, the argument ψ and weight |C| of the
    phasor sum C = Σ exp(jφ_i), so that w·exp(j(k|ā − v| − ψ)) is the sum of
    the bin's eq. 3.8 terms up to a phase error below k·``bin_m`` each.
    Group boundaries, keys and order are kept; ``bin_m <= 0`` returns ``groups``.
    """
    if bin_m <= 0 or groups.n_reads == 0:
        return groups
    pos = np.ascontiguousarray(groups.positions, dtype=np.float64)
    out_pos, phase, k, amp, offsets = _bin_numba(
        pos, np.ascontiguousarray(groups.phase_rad, dtype=np.float64),
        np.ascontiguousarray(groups.wavenumber, dtype=np.float64),
        np.ascontiguousarray(groups.weights(), dtype=np.float64),
        np.ascontiguousarray(groups.offsets, dtype=np.int64), float(bin_m))
    return CoherentGroups(out_pos, phase, k, offsets, groups.keys, groups.continues, amp)


@numba.njit(cache=True)
def _bin_numba(pos, phase, wavenumber, weight, offsets, bin_m):  # pragma: no cover - jitted
    n = phase.shape[0]
    out_pos = np.empty((n, 3))
    out_phase = np.empty(n)
    out_k = np.empty(n)
    out_amp = np.empty(n)
    out_offsets = np.empty_like(offsets)
    out_offsets[0] = 0
    limit = bin_m * bin_m
    m = 0
    for g in range(offsets.shape[0] - 1):
        i = offsets[g]
        end = offsets[g + 1]
        while i < end:
            sx = sy = sz = re = im = 0.0
            j = i
            while j < end and wavenumber[j] == wavenumber[i]:
                dx = pos[j, 0] - pos[i, 0]
                dy = pos[j, 1] - pos[i, 1]
                dz = pos[j, 2] - pos[i, 2]
                if dx * dx + dy * dy + dz * dz > limit:
                    break
                sx += pos[j, 0]
                sy += pos[j, 1]
                sz += pos[j, 2]
                re += weight[j] * math.cos(phase[j])
                im += weight[j] * math.sin(phase[j])
                j += 1
            count = j - i
            out_pos[m, 0] = sx / count
            out_pos[m, 1] = sy / count
            out_pos[m, 2] = sz / count
            out_phase[m] = math.atan2(im, re)
            out_k[m] = wavenumber[i]
            out_amp[m] = math.hypot(re, im)
            m += 1
            i = j
        out_offsets[g + 1] = m
    return out_pos[:m].copy(), out_phase[:m].copy(), out_k[:m].copy(), out_amp[:m].copy(), \
        out_offsets


@numba.njit(cache=True, fastmath=True)
def grow_cluster(total, new_sum, has_new, n, hologram, old_scale, counted):  # pragma: no cover - jitted
    """A cluster's share of P_m, put in or renewed in two passes (eq. 3.8-3.9).

    The cluster's S is ``total`` (plus ``new_sum`` when ``has_new``, which is
    then added in place); its n reads give P = |S|/n, w = max P, and its share
    w·P = (w/n)·|S|. If ``counted``, the old share, ``old_scale``·|S_old|, is
    first taken out of ``hologram``: it is recomputed from the old sum, so no
    voxel-sized copy of it is kept. Returns (w, w/n).
    """
    peak = 0.0  # the largest |S|², one square root after the loop
    if has_new:
        for v in range(total.shape[0]):
            peak = max(peak, _squared_modulus(total[v] + new_sum[v]))
    else:
        for v in range(total.shape[0]):
            peak = max(peak, _squared_modulus(total[v]))
    peak = math.sqrt(peak)
    w = peak / n
    scale = w / n
    for v in range(total.shape[0]):
        t = total[v]
        share = -old_scale * _modulus(t) if counted else 0.0
        if has_new:
            t += new_sum[v]
            total[v] = t
        hologram[v] += share + scale * _modulus(t)
    return w, scale


@numba.njit(cache=True, fastmath=True)
def add_likelihood(out, sums, scale):  # pragma: no cover - jitted
    """``out += scale · |sums|``: a cluster's weighted eq. 3.8 likelihood, without temporaries."""
    for v in range(out.shape[0]):
        out[v] += scale * _modulus(sums[v])


@numba.njit(inline="always")
def _squared_modulus(z):  # pragma: no cover - jitted
    return z.real * z.real + z.imag * z.imag


@numba.njit(inline="always")
def _modulus(z):  # pragma: no cover - jitted
    """|z| as sqrt(re² + im²), which vectorises (complex abs is a scalar hypot call)."""
    return math.sqrt(_squared_modulus(z))


KERNELS = {"reference": holograms_reference, "fast": holograms_fast}


def floor_kernel(kernel, settings, gamma=None):
    """``kernel`` with a floor image bound, if any: Γ = ``gamma``, else ``[sar] floor_reflection``."""
    gamma = settings.sar.floor_reflection if gamma is None else gamma
    if gamma <= 0:
        return kernel
    doubled = settings.sar.combine != "clusters" and settings.radio.phase_range == "pi"
    floor = FloorImage(gamma, settings.region.floor_z, 2 if doubled else 1,
                       settings.sar.floor_pattern_exponent)
    return functools.partial(kernel, floor=floor)


# the kernel's blocks and single-precision arithmetic: rlsar.sar.kernel_math
@numba.njit(parallel=True, cache=True, fastmath=True)
def _holograms_numba(vx, vy, vz, px, py, pz, phase, wavenumber, weight, offsets):  # pragma: no cover - jitted
    n_groups = offsets.shape[0] - 1
    n_vox = vx.shape[0]
    out = np.empty((n_groups, n_vox), dtype=np.complex64)  # the sums are single precision
    n_blocks = (n_vox + _VOXEL_BLOCK - 1) // _VOXEL_BLOCK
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
                for v in range(v1 - v0):
                    dx = ax - bx[v]
                    dy = ay - by[v]
                    dz = az - bz[v]
                    s, c = sin_cos(k * math.sqrt(dx * dx + dy * dy + dz * dz) - phi)
                    re[v] += w * c
                    im[v] += w * s
            for v in range(v1 - v0):
                out[g, v0 + v] = complex(re[v], im[v])
    return out
