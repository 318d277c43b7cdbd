import json

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.errors import ConfigError
from rlsar.experiments.episode import run_episode
from rlsar.planning.observation import OBSERVATION_SIZES, OBSERVATION_VERSION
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
    assert meta["observation_version"] == OBSERVATION_VERSION and meta["timesteps"] == 2000
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000
    checkpoints = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert checkpoints == ["policy_1000_steps.json", "policy_1000_steps.zip",
                           "policy_2000_steps.json", "policy_2000_steps.zip"]
    half = tmp_path / "checkpoints" / "policy_1000_steps.zip"  # a run cut short flies and goes on
    assert json.loads(half.with_suffix(".json").read_text())["timesteps"] == 1000
    assert run_episode(TINY, FAST, f"ppo:{half}", seed=0, max_steps=2).result.steps >= 1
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
    from rlsar.planning.candidates import CANDIDATE_LAYOUT
    from rlsar.planning.ppo import SHIPPED_POLICY
    from rlsar.sim.scene import load_scene

    meta = json.loads(SHIPPED_POLICY.with_suffix(".json").read_text())
    assert (meta.get("candidate_layout") == CANDIDATE_LAYOUT if meta.get("action") == "candidate"
            else meta["observation_version"] in OBSERVATION_SIZES)  # a layout this rlsar reads
    ep = run_episode(load_scene("store"), Settings(), "ppo", seed=0, max_steps=2)
    assert ep.result.steps == 2
    for event in ep.result.events[1:]:
        x, y = event.path[-1]
        assert 0.0 <= x <= 3.0 and 0.0 <= y <= 2.0
        assert event.step_distance_m > 0.0


def test_a_policy_of_an_older_layout_still_flies_and_an_unknown_one_is_refused(tmp_path):
    import shutil

    import gymnasium as gym
    from stable_baselines3 import PPO

    class V1(gym.Env):  # the thesis layout, 5N + 3 entries
        observation_space = gym.spaces.Box(-1.0, 1.0, (28,), dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    PPO("MlpPolicy", V1(), seed=0, device="cpu").save(tmp_path / "v1.zip")
    (tmp_path / "v1.json").write_text(json.dumps({"observation_version": 1, "n_tags": 5}))
    ep = run_episode(TINY, FAST, f"ppo:{tmp_path / 'v1.zip'}", seed=0, max_steps=2)
    assert ep.result.steps == 2
    shutil.copyfile(tmp_path / "v1.zip", tmp_path / "v9.zip")
    (tmp_path / "v9.json").write_text(json.dumps({"observation_version": 9, "n_tags": 5}))
    with pytest.raises(ConfigError, match="observation version 9 is not one this rlsar reads"):
        make_planner(f"ppo:{tmp_path / 'v9.zip'}")
    (tmp_path / "v2.json").write_text(json.dumps({"observation_version": 2, "n_tags": 5}))
    shutil.copyfile(tmp_path / "v1.zip", tmp_path / "v2.zip")
    with pytest.raises(ConfigError, match=r"takes \(28,\) observations, version 2 has 31"):
        make_planner(f"ppo:{tmp_path / 'v2.zip'}")
    for name, meta, needle in (
            ("act", {"action": "joystick"}, "action 'joystick' is not one this rlsar flies"),
            ("c9", {"action": "candidate", "candidate_layout": 9},
             "candidate layout 9 is not the one this rlsar reads"),
            ("c1", {"action": "candidate", "candidate_layout": 1},
             r"takes \(28,\) observations, candidate layout 1 has 3461 entries")):
        shutil.copyfile(tmp_path / "v1.zip", tmp_path / f"{name}.zip")
        (tmp_path / f"{name}.json").write_text(json.dumps(meta))
        with pytest.raises(ConfigError, match=needle):
            make_planner(f"ppo:{tmp_path / name}.zip")


@pytest.mark.slow  # over 5 s: three short trainings
def test_critic_warmup_refits_the_value_function_and_leaves_the_warm_started_actor(tmp_path):
    from stable_baselines3 import PPO

    from rlsar.planning.ppo import train

    start = train(tmp_path / "start", timesteps=128, envs=1, seed=1, scene=TINY, settings=FAST,
                  max_steps=5, n_steps=64, eval_every=10_000)
    before = PPO.load(start, device="cpu").policy.state_dict()

    def changed(run, warmup):
        path = train(tmp_path / run, timesteps=256, envs=1, seed=2, scene=TINY, settings=FAST,
                     max_steps=5, n_steps=64, eval_every=10_000, init_from=start,
                     critic_warmup=warmup)
        after = PPO.load(path, device="cpu").policy.state_dict()
        assert json.loads((tmp_path / run / "policy.json").read_text())["critic_warmup"] == warmup
        return {k for k in before if not np.array_equal(before[k].numpy(), after[k].numpy())}

    warm = changed("warm", 256)  # every update inside the warm-up: only the critic moves
    assert warm and all(k.startswith(("mlp_extractor.value_net", "value_net")) for k in warm)
    cold = changed("cold", 128)  # the updates after it move the actor too
    assert {"log_std", "action_net.weight"} <= cold


@pytest.mark.slow  # over 5 s: a PPO fine-tune of a candidate policy
def test_a_candidate_policy_fine_tunes_with_its_actor_frozen_through_the_critic_warmup(tmp_path):
    from stable_baselines3 import PPO

    from rlsar.planning.ppo import train

    def run(name, warmup, init_from=None):
        return train(tmp_path / name, timesteps=128, envs=1, seed=4, scene=TINY, settings=FAST,
                     max_steps=4, n_steps=64, eval_every=10_000, action="candidate",
                     init_from=init_from, critic_warmup=warmup)

    start = run("start", 0)
    meta = json.loads((tmp_path / "start" / "policy.json").read_text())
    assert meta["action"] == "candidate" and "observation_version" not in meta
    before = PPO.load(start, device="cpu").policy.state_dict()
    after = PPO.load(run("warm", 128, start), device="cpu").policy.state_dict()
    moved = {k for k in before if not np.array_equal(before[k].numpy(), after[k].numpy())}
    assert moved and all(k.startswith(("mlp_extractor.critic", "value_net")) for k in moved)
    assert any(k.startswith("mlp_extractor.actor") for k in before)
