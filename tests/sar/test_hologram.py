import numpy as np
import pytest

from rlsar.config import GridConfig, RegionConfig, Settings
from rlsar.sar.hologram import VoxelGrid, holograms_fast, holograms_reference
from rlsar.sar.preprocess import CoherentGroups


def test_thesis_grid_has_31_21_9_voxels():
    s = Settings()
    grid = VoxelGrid.from_settings(s.region, s.grid)
    assert grid.shape == (31, 21, 9) and grid.points().shape == (5859, 3)
    flat = VoxelGrid.from_settings(RegionConfig(z=(0.5, 0.5)), GridConfig(dx=0.02, dy=0.02))
    assert flat.shape == (151, 101, 1) and flat.zs.tolist() == [0.5]


@pytest.mark.parametrize("n_groups", [1, 4])
def test_fast_kernel_equals_reference(n_groups):
    rng = np.random.default_rng(3)
    n = 600
    pos = np.column_stack([rng.uniform(0, 3, n), rng.uniform(0, 2, n), np.full(n, 2.4)])
    cuts = np.sort(rng.choice(np.arange(5, n - 5), n_groups - 1, replace=False))
    offsets = np.concatenate([[0], cuts, [n]]).astype(np.int64)
    groups = CoherentGroups(pos, rng.uniform(0, 2 * np.pi, n),
                            rng.uniform(37, 39, n), offsets)
    points = VoxelGrid.from_settings(RegionConfig(), GridConfig(0.25, 0.25, 0.4)).points()
    ref = holograms_reference(points, groups)
    fast = holograms_fast(points, groups)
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
    assert abs(value[0, 0]) / 200 == pytest.approx(1.0, abs=1e-9)
