import json

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.errors import ConfigError
from rlsar.experiments.episode import run_episode
from rlsar.planning.registry import make_planner
from rlsar.records import Scene, SceneTag

pytest.importorskip("stable_baselines3")

TINY = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2)))
# a coarse, sparse, never-converging setting: every episode runs its 5 steps, quickly
FAST = Settings().replace("grid", dx=0.25, dy=0.25, dz=0.4).replace("sim", read_rate_hz=20.0)


@pytest.mark.slow  # over 5 s
def test_a_2000_step_training_saves_a_policy_that_loads_and_acts(tmp_path):
    from rlsar.planning.ppo import train

    path = train(tmp_path, timesteps=2000, envs=1, seed=0, scene=TINY, settings=FAST,
                 max_steps=5, n_steps=256, eval_every=1000)
    meta = json.loads((tmp_path / "policy.json").read_text())
    assert meta["observation_version"] == 1 and meta["timesteps"] == 2000
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000
    planner = make_planner(f"ppo:{path}")
    ep = run_episode(TINY, FAST, f"ppo:{path}", seed=0, max_steps=3)
    assert ep.result.steps >= 1 and all(p is not None for p in ep.errors()[:, 0])
    for event in ep.result.events[1:]:
        x, y = event.path[-1]
        assert 0.0 <= x <= 3.0 and 0.0 <= y <= 2.0
    assert planner.name == "ppo"


def test_ppo_without_a_policy_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="no trained policy"):
        make_planner(f"ppo:{tmp_path / 'none.zip'}")


def test_training_twice_with_one_seed_gives_the_same_policy(tmp_path):
    from stable_baselines3 import PPO

    from rlsar.planning.ppo import train

    params = []
    for run in ("a", "b"):
        path = train(tmp_path / run, timesteps=256, envs=1, seed=3, scene=TINY, settings=FAST,
                     max_steps=5, n_steps=128, eval_every=10_000)
        params.append(PPO.load(path, device="cpu").policy.state_dict())
    assert params[0].keys() == params[1].keys()
    for key in params[0]:
        np.testing.assert_array_equal(params[0][key].numpy(), params[1][key].numpy(), err_msg=key)


def test_the_shipped_policy_flies_the_store_scene_within_the_track():
    from rlsar.experiments.episode import load_scene
    from rlsar.planning.ppo import SHIPPED_POLICY

    meta = json.loads(SHIPPED_POLICY.with_suffix(".json").read_text())
    assert meta["observation_version"] == 1 and meta["timesteps"] == 150_000
    ep = run_episode(load_scene("store"), Settings(), "ppo", seed=0, max_steps=2)
    assert ep.result.steps == 2
    for event in ep.result.events[1:]:
        x, y = event.path[-1]
        assert 0.0 <= x <= 3.0 and 0.0 <= y <= 2.0
        assert event.step_distance_m > 0.0
