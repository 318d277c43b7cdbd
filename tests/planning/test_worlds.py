"""Training across worlds: the [train] ranges, the draws, the env, and the warm start."""

import numpy as np
import pytest

from rlsar.config import load_settings, settings_from_dict
from rlsar.errors import ConfigError
from rlsar.planning.env import ScanEnv
from rlsar.planning.observation import observation_size
from rlsar.planning.worlds import TrainingWorlds

SMALL = {"train": {"tags": [3, 6], "read_rate_hz": [100, 200]}}


def test_draws_cover_both_presets_inside_the_ranges_and_repeat_for_a_seed():
    settings = load_settings("calibrated")
    worlds = TrainingWorlds(settings)
    draws = [worlds.draw(np.random.default_rng([7, i])) for i in range(40)]
    assert {d.settings.sim.preset for d in draws} == {"thesis", "realistic"}
    for d in draws:
        sim = d.settings.sim
        assert 5 <= d.n_tags <= 50 and 0.0 <= d.hidden_share <= 0.5
        assert 100 <= sim.read_rate_hz <= 750 and 0.05 <= sim.phase_noise_rad <= 0.15
        assert 0.5 <= sim.rssi_noise_db <= 2.0
        assert d.settings.track == settings.track and d.settings.grid == settings.grid
        # a world brings the SAR settings its preset needs: hopping needs channel sums
        assert d.settings.sar.combine == ("channels" if sim.preset == "realistic" else "clusters")
    again = [worlds.draw(np.random.default_rng([7, i])) for i in range(40)]
    assert again == draws


def test_bad_ranges_are_named_by_key():
    with pytest.raises(ConfigError, match=r"train\.tags: expected \[low, high\]"):
        settings_from_dict({"train": {"tags": [20, 5]}})
    with pytest.raises(ConfigError, match=r"train\.tags: expected whole numbers"):
        settings_from_dict({"train": {"tags": [2.5, 5]}})
    with pytest.raises(ConfigError, match=r"train\.worlds: 'store'"):
        settings_from_dict({"train": {"worlds": ["store"]}})
    with pytest.raises(ConfigError, match=r"train\.worlds: .*missing\.toml: configuration file not found"):
        TrainingWorlds(settings_from_dict({"train": {"worlds": ["missing.toml"]}}))


def test_an_env_over_worlds_changes_preset_and_tag_count_between_episodes():
    settings = settings_from_dict(SMALL)
    env = ScanEnv(settings=settings, worlds=TrainingWorlds(settings), max_steps=1)
    seen = set()
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        assert obs.shape == (observation_size(),) and np.all(np.abs(obs) <= 1.0)
        seen.add((env.session.settings.sim.preset, len(env.session.estimates)))
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        assert term or trunc
    assert {p for p, _ in seen} == {"thesis", "realistic"}
    assert len({n for _, n in seen}) >= 2


def test_a_warm_start_from_an_older_layout_acts_as_the_old_policy(tmp_path):
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import PPO

    from rlsar.planning.ppo import warm_start

    class Old(gym.Env):  # a policy of observation version 1: 5N + 3 entries
        observation_space = gym.spaces.Box(-1.0, 1.0, (observation_size() - 3,), dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    old = PPO("MlpPolicy", Old(), seed=1, device="cpu")
    old.save(tmp_path / "old.zip")
    settings = settings_from_dict(SMALL)
    new = PPO("MlpPolicy", ScanEnv(settings=settings), seed=2, device="cpu")
    warm_start(new, tmp_path / "old.zip")
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.uniform(-1, 1, observation_size()).astype(np.float32)
        a_old, _ = old.predict(obs[:-3], deterministic=True)
        a_new, _ = new.predict(obs, deterministic=True)  # the new entries weigh nothing yet
        np.testing.assert_allclose(a_new, a_old, atol=1e-6)
    with pytest.raises(ConfigError, match="no trained policy to start from"):
        warm_start(new, tmp_path / "none.zip")


def test_train_with_a_missing_start_policy_or_bad_ranges_is_one_line(tmp_path, capsys):
    from rlsar.cli import main

    assert main(["train", "--out", str(tmp_path), "--init-from", str(tmp_path / "none.zip")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nread_rate_hz = [750, 100]\n")
    assert main(["train", "--out", str(tmp_path), "--config", str(bad), "--timesteps", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--init-from" in err[-2] and "does not exist" in err[-2]
    assert err[-1].startswith("rlsar: error: ") and "train.read_rate_hz" in err[-1]
