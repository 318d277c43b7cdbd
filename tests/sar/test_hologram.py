import numpy as np
import pytest

from rlsar.config import GridConfig, RegionConfig, Settings
from rlsar.sar.groups import CoherentGroups
from rlsar.sar.hologram import (
    FloorImage,
    VoxelGrid,
    bin_reads,
    holograms_fast,
    holograms_reference,
)


def test_thesis_grid_has_31_21_9_voxels():
    s = Settings()
    grid = VoxelGrid.from_settings(s.region, s.grid)
    assert grid.shape == (31, 21, 9) and grid.points().shape == (5859, 3)
    flat = VoxelGrid.from_settings(RegionConfig(z=(0.5, 0.5)), GridConfig(dx=0.02, dy=0.02))
    assert flat.shape == (151, 101, 1) and flat.zs.tolist() == [0.5]


@pytest.mark.parametrize(("n_groups", "floor"), [(1, None), (4, None), (4, FloorImage(0.4, 0.0, 1)),
                                                 (2, FloorImage(0.3, -0.1, 2))])
def test_fast_kernel_equals_reference(n_groups, floor):
    rng = np.random.default_rng(3)
    n = 600
    pos = np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 2, n), np.full(n, 2.4)])
    cuts = np.sort(rng.choice(np.arange(5, n - 5), n_groups - 1, replace=False))
    offsets = np.concatenate([[0], cuts, [n]]).astype(np.int64)
    groups = CoherentGroups(pos, rng.uniform(0, 2 * np.pi, n),
                            rng.uniform(37, 39, n), offsets, amplitude=rng.uniform(0.5, 3, n))
    points = VoxelGrid.from_settings(RegionConfig(), GridConfig(0.25, 0.25, 0.4)).points()
    ref = holograms_reference(points, groups, floor)
    fast = holograms_fast(points, groups, floor)
    assert fast.shape == (n_groups, points.shape[0])
    sizes = np.diff(offsets)[:, None]
    np.testing.assert_allclose(fast / sizes, ref / sizes, atol=1e-5, rtol=0)  # complex sums
    np.testing.assert_allclose(np.abs(fast) / sizes, np.abs(ref) / sizes, atol=1e-5, rtol=0)


def test_noise_free_group_peaks_at_one_at_the_tag():
    tag = np.array([1.2, 0.8, 0.6])
    x = np.linspace(0.5, 1.5, 200)
    pos = np.column_stack([x, np.full(200, 0.5), np.full(200, 2.4)])
    k = 4 * np.pi / 0.3276
    phase = k * np.linalg.norm(pos - tag, axis=1) + 0.4
    groups = CoherentGroups(pos, phase, np.full(200, k), np.array([0, 200]))
    value = holograms_fast(tag[None, :], groups)
    assert abs(value[0, 0]) / 200 == pytest.approx(1.0, abs=1e-5)  # single-precision kernel


def _noisy_scan(rng, n=4000):
    """A 2 m straight scan over a tag with thesis noise: ±1.5 cm on the distance, 5° of phase."""
    tag = np.array([1.3, 1.1, 0.7])
    t = np.sort(rng.uniform(0, 1, n))
    pos = np.column_stack([0.5 + 2.0 * t, np.full(n, 0.6) + 0.3 * t, np.full(n, 2.4)])
    k = 4 * np.pi / 0.3276
    dist = np.linalg.norm(pos - tag, axis=1) + rng.uniform(-0.015, 0.015, n)
    phase = k * dist + rng.normal(0, 0.087, n)
    cut = n // 3
    return tag, CoherentGroups(pos, phase, np.full(n, k), np.array([0, cut, n]))


def test_binned_reads_give_the_same_hologram_within_a_percent():
    tag, groups = _noisy_scan(np.random.default_rng(5))
    binned = bin_reads(groups, 0.3276 / 16)
    assert binned.n_groups == 2 and binned.n_reads < groups.n_reads / 10
    np.testing.assert_allclose(binned.weights().sum() <= groups.n_reads, True)
    points = VoxelGrid.from_settings(RegionConfig(), GridConfig(0.05, 0.05, 0.1)).points()
    exact = np.abs(holograms_fast(points, groups)) / groups.sizes[:, None]
    approx = np.abs(holograms_fast(points, binned)) / groups.sizes[:, None]
    assert np.max(np.abs(approx - exact)) < 0.01  # P of eq. 3.8 is in [0, 1]
    total_exact, total_approx = exact.sum(axis=0), approx.sum(axis=0)
    assert np.argmax(total_approx) == np.argmax(total_exact)
    assert np.linalg.norm(points[np.argmax(total_exact)] - tag) < 0.15


def test_binning_never_crosses_a_group_or_a_wavenumber_and_zero_is_off():
    tag, groups = _noisy_scan(np.random.default_rng(6), n=300)
    assert bin_reads(groups, 0.0) is groups
    k = groups.wavenumber.copy()
    k[150:] *= 1.01  # a channel change inside the second group
    hopped = CoherentGroups(groups.positions, groups.phase_rad, k, groups.offsets)
    binned = bin_reads(hopped, 10.0)  # a bin as long as the whole scan
    assert binned.sizes.tolist() == [1, 2]  # group 0 whole; group 1 split at the channel change
    np.testing.assert_allclose(binned.weights(), [np.abs(np.exp(1j * groups.phase_rad[a:b]).sum())
                                                   for a, b in [(0, 100), (100, 150), (150, 300)]])


@pytest.mark.parametrize("multiple", [1, 2])
def test_the_floor_image_in_the_steering_phase_makes_bounced_reads_coherent_at_the_tag(multiple):
    """Reads with a floor bounce (Γ = 0.35, a cos^3.5 antenna) sum coherently only under the model."""
    tag = np.array([1.23, 0.87, 0.55])
    gx, gy = np.meshgrid(np.linspace(0.3, 2.3, 40), np.linspace(0.0, 1.8, 30))
    pos = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 2.4)])
    lam, q = 0.3276, 3.5
    r0 = np.linalg.norm(pos - tag, axis=1)
    rp = np.linalg.norm(pos - tag * [1, 1, -1], axis=1)
    gain = (((2.4 + tag[2]) / rp) / ((2.4 - tag[2]) / r0)) ** (q / 2)
    h = 1 + 0.35 * gain * r0 / rp * np.exp(-1j * 2 * np.pi / lam * (rp - r0))
    phase = multiple * (4 * np.pi / lam * r0 - np.angle(h * h))
    groups = CoherentGroups(pos, phase, np.full(pos.shape[0], multiple * 4 * np.pi / lam),
                            np.array([0, pos.shape[0]]))
    at_tag = tag[None, :]
    n = pos.shape[0]
    plain = abs(holograms_reference(at_tag, groups)[0, 0]) / n
    model = FloorImage(0.35, 0.0, multiple, q)
    assert abs(holograms_reference(at_tag, groups, model)[0, 0]) / n == pytest.approx(1.0, abs=1e-9)
    assert abs(holograms_fast(at_tag, groups, model)[0, 0]) / n == pytest.approx(1.0, abs=1e-4)
    assert plain < 0.99  # the bounce does decohere the direct-path sum
    wrong = abs(holograms_reference(at_tag, groups, FloorImage(0.1, 0.0, multiple, q))[0, 0]) / n
    assert plain < wrong < 0.999  # a coefficient that is off helps less
