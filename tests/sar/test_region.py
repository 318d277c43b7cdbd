"""The region: a box around each estimate that holds the true position (docs/pipeline.md)."""

import math

import numpy as np
import pytest

from rlsar.config import SarConfig, load_settings
from rlsar.experiments.evaluate import RoundSpec, run_round
from rlsar.experiments.results import box_score, converged_errors, coverage_summary
from rlsar.sar.confidence import region_scale, region_sizes, voxel_box
from rlsar.sar.hologram import VoxelGrid
from rlsar.sim.scene import evaluation_scenes

VOXEL = (0.1, 0.1, 0.2)


def _grid():
    return VoxelGrid(np.arange(5) * 0.1, np.arange(4) * 0.1, np.arange(3) * 0.2)


def test_a_lone_peak_voxel_gives_a_box_of_that_voxel_not_of_size_zero():
    grid = _grid()
    h = np.full(grid.shape, 0.1)
    h[2, 1, 1] = 1.0
    centre = np.array([0.2, 0.1, 0.2])
    assert voxel_box(h.ravel(), grid, 0.9, centre, VOXEL) == pytest.approx((0.05, 0.05, 0.1))
    # a refined estimate off the voxel centre: the box reaches the farther edge
    assert voxel_box(h.ravel(), grid, 0.9, centre + [0.03, 0, 0], VOXEL)[0] == pytest.approx(0.08)
    h[3, 1, 1] = 0.95  # a second voxel within the level widens x only
    assert voxel_box(h.ravel(), grid, 0.9, centre, VOXEL) == pytest.approx((0.15, 0.05, 0.1))


def test_the_default_region_is_the_voxel_box_and_sigma_scales_it():
    assert region_scale(SarConfig()) == pytest.approx(1.0, abs=1e-3)
    wide = SarConfig(region_sigma=2 * 0.473)
    assert region_sizes((0.05, 0.05, 0.1), wide) == pytest.approx((0.2, 0.2, 0.4), rel=1e-3)
    assert region_scale(SarConfig(region_level=0.99)) > region_scale(SarConfig(region_level=0.9))


def test_box_score_says_whether_a_box_holds_the_tag():
    assert box_score((0.05, 0.0, 0.1), (0.2, 0.2, 0.4)) == pytest.approx(0.5)
    assert box_score((0.15, 0.0, 0.0), (0.2, 0.2, 0.4)) == pytest.approx(1.5)
    assert box_score((0.01, 0.0, 0.0), (0.0, 0.0, 0.0)) > 1  # a box of size 0 holds nothing
    assert box_score((5.0, 5.0, 5.0), (math.inf,) * 3) == 0.0


def _rounds(config: str, rounds: int, max_steps: int, planner: str = "greedy"):
    settings = load_settings(config)
    scenes = evaluation_scenes(rounds, 900)  # tags off the grid points, no scene tuned for
    return [run_round(RoundSpec(planner, i, 900 + i), scenes[i], settings, max_steps)
            for i in range(rounds)]


@pytest.mark.slow  # over 5 s
@pytest.mark.parametrize("planner", ["ppo", "greedy", "random", "spiral"])
@pytest.mark.parametrize("config", ["calibrated", "realistic"])
def test_the_region_holds_the_tag_at_every_step_where_the_thesis_interval_does_not(config, planner):
    if planner == "ppo":
        pytest.importorskip("stable_baselines3")
    rounds = _rounds(config, 4, 8 if config == "calibrated" else 20, planner)
    cover = coverage_summary(rounds)
    assert cover["region_every_step"] >= 0.9, cover
    assert cover["region_converged"] >= 0.9, cover
    # the same measure catches the one-voxel thesis interval
    assert cover["interval_every_step"] < 0.6, cover
    if config == "realistic":  # hopping and multipath: most tags converge, with a small error
        errors = converged_errors(rounds)
        assert errors.size >= 50  # of 60 (measured 57-60; 37 with greedy and spiral before the candidates)
        assert errors.mean() <= 0.07 and np.percentile(errors, 90) <= 0.15, errors
