import math

import numpy as np
import pytest

from rlsar.config import load_settings
from rlsar.errors import RlsarError
from rlsar.experiments.episode import run_episode
from rlsar.planner import PlannerState
from rlsar.planning.candidates import candidate_grid
from rlsar.planning.greedy import GreedyPlanner
from rlsar.planning.oracle import OraclePlanner
from rlsar.sar.estimate import TagEstimate
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import random_scene

INF3 = (math.inf, math.inf, math.inf)


class _Session:  # what attach looks at
    def __init__(self, scanner):
        self.scanner = scanner


def _state(settings, estimates):
    return PlannerState(tuple(estimates), (0.1, 0.1), 5.0, 1, settings)


def test_the_oracle_moves_every_open_tag_onto_its_truth_and_aims_at_tags_greedy_cannot_see():
    settings = load_settings("realistic")
    scene = random_scene(3, rng=np.random.default_rng(5))
    oracle = OraclePlanner()
    oracle.attach(_Session(SimScanner(scene, settings, rng=np.random.default_rng(0))))
    oracle.reset(settings, rng=np.random.default_rng(0))
    a, b, c = scene.tags
    estimates = [
        TagEstimate(a.epc, None, INF3, math.inf, False, 0, 0),  # never located
        TagEstimate(b.epc, (b.x + 0.4, b.y, b.z), (0.3, 0.3, 0.4), 0.5, False, 900, 900,
                    region=(0.5,) * 3),
        TagEstimate(c.epc, (c.x + 0.2, c.y, c.z), (0.05, 0.05, 0.1), 0.05, True, 900, 900),
    ]
    truth = oracle.true_state(_state(settings, estimates)).estimates
    assert truth[0].position == (a.x, a.y, a.z) and truth[1].position == (b.x, b.y, b.z)
    assert truth[1].dop == 0.5 and truth[2] == estimates[2]  # belief kept; a converged tag as it was
    only_unseen = _state(settings, estimates[:1])
    greedy = GreedyPlanner()
    greedy.reset(settings, rng=np.random.default_rng(0))
    corners = candidate_grid(settings)[[0, -1]]
    assert min(np.linalg.norm(corners - greedy.choose(only_unseen), axis=1)) < 1e-9  # a blind sweep
    aim = np.asarray(oracle.choose(only_unseen))
    assert np.linalg.norm(aim - (a.x, a.y)) < np.linalg.norm(corners - (a.x, a.y), axis=1).min()


def test_the_oracle_needs_the_simulator():
    oracle = OraclePlanner()
    with pytest.raises(RlsarError, match="simulator only"):
        oracle.attach(_Session(object()))
    settings = load_settings("calibrated")
    with pytest.raises(RlsarError, match="simulator only"):
        oracle.choose(_state(settings, []))


def test_an_oracle_episode_is_one_per_seed():
    settings = load_settings("calibrated")
    scene = random_scene(5, rng=np.random.default_rng(9))
    runs = [run_episode(scene, settings, "oracle", 3, max_steps=3, keep_events=False)
            for _ in range(2)]
    first, second = ((r.result.distance_m, tuple(e.position for e in r.result.estimates))
                     for r in runs)
    assert first == second and first[0] > 0
