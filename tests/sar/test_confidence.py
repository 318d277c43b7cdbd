import math

import numpy as np
import pytest

from rlsar.config import ConvergenceConfig, GridConfig, RegionConfig
from rlsar.sar.confidence import confidence_interval, dilution_of_precision, is_converged
from rlsar.sar.hologram import VoxelGrid


def test_dop_matches_hand_computation_on_three_points():
    est = np.array([0.0, 0.0, 0.0])
    ants = np.array([[3.0, 0.0, 4.0], [0.0, 3.0, 4.0], [-3.0, 0.0, 4.0]])
    # rows of A: (0.6, 0), (0, 0.6), (-0.6, 0): AᵀA = diag(0.72, 0.36)
    expected = math.sqrt(1 / 0.72 + 1 / 0.36)
    assert dilution_of_precision(ants, est) == pytest.approx(expected, rel=1e-12)


def test_dop_of_a_straight_line_through_the_tag_is_infinite():
    x = np.linspace(0, 3, 50)
    ants = np.column_stack([x, np.full(50, 1.0), np.full(50, 2.4)])
    assert dilution_of_precision(ants, np.array([1.0, 1.0, 0.5])) == math.inf
    assert dilution_of_precision(ants[:1], np.array([1.0, 1.0, 0.5])) == math.inf


def test_interval_of_a_synthetic_hologram():
    grid = VoxelGrid.from_settings(RegionConfig(), GridConfig())
    cube = np.full(grid.shape, 0.1)
    cube[10, 5, 3] = 1.0
    cube[12, 5, 3] = 0.95   # inside -0.75 dB amplitude (0.917)
    cube[10, 4, 5] = 0.93
    cube[10, 9, 3] = 0.90   # outside
    ratio = 10 ** (-0.75 / 20)
    cx, cy, cz = confidence_interval(cube.ravel(), grid, ratio)
    assert (cx, cy, cz) == pytest.approx((0.2, 0.1, 0.4))
    # read as power (-0.75 dB -> 0.841) the 0.90 voxel enters
    assert confidence_interval(cube.ravel(), grid, 10 ** (-0.075))[1] == pytest.approx(0.5)


def test_convergence_bounds_are_strict():
    c = ConvergenceConfig()
    assert is_converged((0.2, 0.2, 0.4), 0.007, c)
    assert not is_converged((0.3, 0.2, 0.4), 0.007, c)
    assert not is_converged((0.2, 0.2, 0.4), 0.008, c)
    assert not is_converged((0.2, 0.2, 0.4), math.inf, c)
