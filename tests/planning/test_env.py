import dataclasses
import math
import warnings

import numpy as np
import pytest

from rlsar.config import Settings, load_settings
from rlsar.errors import ConfigError
from rlsar.planner import PlannerState
from rlsar.planning.env import ScanEnv, bound_gap, scan_penalty
from rlsar.planning.observation import action_to_setpoint, build_observation
from rlsar.records import Scene, SceneTag
from rlsar.sar.localizer import TagEstimate

TINY = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2, los=False)))


def _est(epc, pos, interval=(0.3, 0.6, 0.4), converged=False):
    return TagEstimate(epc, pos, interval, 0.05, converged, 10, 10)


def test_observation_of_a_hand_built_state():
    s = Settings()
    estimates = [
        _est("far", (2.9, 1.9, 0.5)),
        _est("near", (1.5, 1.0, 0.5), interval=(0.3, 0.4, 0.4)),
        _est("done", (1.0, 1.0, 0.5), converged=True),
        _est("lost", None, interval=(np.inf, np.inf, np.inf)),
    ]
    flown = ((0.0, 0.0), (3.0, 0.0), (1.5, 0.5))
    obs = build_observation(PlannerState(tuple(estimates), (1.5, 0.5), 36.0, 3, s, path=flown),
                            n_tags=5)
    expected = np.array([
        0.0, 0.0, 0.1, 0.2, 0.0,           # near: x 1.5 -> 0, y 1.0 -> 0, cx 0.3/3, cy 0.4/2
        14 / 15, 0.9, 0.1, 0.3, 0.0,       # far
        0.0, 0.0, 1.0, 1.0, 0.0,           # never located: centre, widest interval
        0.0, -0.5, 0.0, 0.0, 1.0,          # padding: at the antenna, localized
        0.0, -0.5, 0.0, 0.0, 1.0,
        0.2, 0.0, -0.5,                    # s_total 36/180, antenna (1.5, 0.5)
        0.75, 0.25, 0.85,                  # 3 of 4 open, 1 never located, 17 of 20 steps left
        # version 3: log2(size / bound) / 3 against the interval bounds 0.3, 0.3, 0.6 and DoP 0.008
        0.0, np.log2(4 / 3) / 3, np.log2(2 / 3) / 3, np.log2(6.25) / 3,     # near
        0.0, 1 / 3, np.log2(2 / 3) / 3, np.log2(6.25) / 3,                  # far
        1.0, 1.0, 1.0, 1.0,                                                 # never located
        -1.0, -1.0, -1.0, -1.0,                                             # padding
        -1.0, -1.0, -1.0, -1.0,
    ], dtype=np.float32)
    np.testing.assert_allclose(obs[:len(expected)], expected, atol=1e-6)
    # version 4: 8 x 4 cells of 0.375 x 0.5 m, x-major; an open tag fills half a cell
    tags_map, flown_map = (obs[len(expected) + 32 * i: len(expected) + 32 * (i + 1)].reshape(8, 4)
                           for i in range(2))
    want_tags = np.zeros((8, 4))
    want_tags[4, 2] = want_tags[7, 3] = 0.5  # near (1.5, 1.0) and far (2.9, 1.9)
    np.testing.assert_allclose(tags_map, want_tags, atol=1e-6)
    # 0.375 m along y = 0 in every bottom cell, of 0.875 m; the way back crosses cells 4..7 then 4
    assert np.all(flown_map[:4, 0] == pytest.approx(0.375 / 0.875, abs=0.02))
    back = math.hypot(1.5, 0.5)  # (3, 0) -> (1.5, 0.5): 1.58 m over cells x 4..7, y 0
    assert flown_map[4:, 0].sum() * 0.875 == pytest.approx(4 * 0.375 + back, abs=0.02)
    assert flown_map[:, 1:].sum() == pytest.approx(0.0, abs=1e-3)
    assert len(obs) == len(expected) + 64
    assert action_to_setpoint(np.array([-1.0, 1.0]), s) == (0.0, 2.0)


def test_observation_measures_the_box_that_decides_convergence():
    s = load_settings("realistic")  # box = "region", DoP bound 0.1
    tall = TagEstimate("tall", (1.5, 1.0, 0.5), (0.1, 0.1, 0.1), 0.0125, False, 10, 10,
                       region=(0.15, 0.3, 4.8))
    obs = build_observation(PlannerState((tall,), (1.5, 1.0), 0.0, 0, s), n_tags=1)
    # the interval is small (c_x = 0.1 / 3), but the region is 8x the height bound
    np.testing.assert_allclose(obs[5 + 6: 5 + 6 + 4], [-1 / 3, 0.0, 1.0, -1.0], atol=1e-6)


def test_scan_penalty_of_eq_3_16():
    assert scan_penalty(0.0) == -1.0 and scan_penalty(0.25) == -0.5 and scan_penalty(2.0) == 0.0


def test_gymnasium_and_sb3_checkers_pass_without_warnings():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(ScanEnv(TINY, max_steps=2), skip_render_check=True)
        sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
        sb3.check_env(ScanEnv(TINY, max_steps=2), warn=True)


def test_a_seeded_rollout_is_identical_twice():
    def rollout(seed):  # thesis criteria: no tag converges at once, so every read shows
        env = ScanEnv(n_tags=6, max_steps=3, settings=load_settings("thesis"))
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        rng = np.random.default_rng(0)
        for _ in range(3):
            obs, reward, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            trace += [obs, np.array([reward])]
            if term or trunc:
                break
        return np.concatenate(trace)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_registered_id_makes_the_env():
    import gymnasium as gym

    import rlsar.planning.env  # noqa: F401 - registers rlsar/Scan-v0

    env = gym.make("rlsar/Scan-v0", scene=TINY, max_steps=1)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (115,)  # 5 tags × 5 + 6, 5 tags × 4 (version 3), two 8 × 4 maps (4)
    _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
    assert term or trunc


def test_scene_pool_keeps_tau_init_scans_and_stays_deterministic():
    def episodes(seed):  # thesis criteria: no tag converges, so every step reads again
        env = ScanEnv(n_tags=4, max_steps=1, scene_pool=2, settings=load_settings("thesis"))
        out = []
        for i in range(5):
            obs, _ = env.reset(seed=seed if i == 0 else None)
            truth = tuple((t.x, t.y) for t in env.session.scanner.scene.tags)
            env.step(np.array([0.5, -0.5], dtype=np.float32))
            after = tuple(e.dop for e in env.session.estimates)  # depends on every read time
            out.append((truth, obs.tobytes(), after))
        return out, len(env._pool)

    first, kept = episodes(7)
    scenes = {truth for truth, _, _ in first}
    assert kept == len(scenes) <= 2  # 5 episodes over at most 2 kept τ_init scans
    for scene in scenes:
        runs = [(obs, after) for truth, obs, after in first if truth == scene]
        assert len({obs for obs, _ in runs}) == 1  # the kept τ_init state
        assert len({after for _, after in runs}) == len(runs)  # fresh reads after it
    assert episodes(7) == (first, kept)  # one seed, the same episodes


def test_per_tag_reward_pays_the_success_reward_in_shares_as_tags_converge():
    def episode(reward):
        settings = load_settings("calibrated").replace("train", reward=reward)
        env = ScanEnv(n_tags=8, max_steps=6, settings=settings)
        env.reset(seed=4)
        start, steps = env.session.converged, []
        for action in ([-1, -1], [1, 1], [-1, 1], [1, -1], [0, 0], [-1, -1]):
            _, r, term, trunc, _ = env.step(np.array(action, dtype=np.float32))
            steps.append((r, env.session.converged, term, trunc))
            if term or trunc:
                break
        return start, steps

    start, thesis = episode("thesis")
    same, shares = episode("per_tag")
    assert same == start and len(shares) == len(thesis)
    open_tags, before, localized_somewhere = 8 - start, start, False
    for (r_thesis, n, term, trunc), (r_share, n2, term2, trunc2) in zip(thesis, shares, strict=True):
        assert (n, term, trunc) == (n2, term2, trunc2)  # the reward never changes the episode
        paid = (n - before) / open_tags - (1.0 if term else 0.0)
        assert r_share - r_thesis == pytest.approx(paid, abs=1e-12)
        localized_somewhere |= n > before
        before = n
    assert localized_somewhere and 0 < open_tags
    with pytest.raises(ConfigError, match="train.reward"):
        load_settings("calibrated").replace("train", reward="bonus")


def test_shaped_reward_adds_the_change_of_the_open_tags_mean_bound_gap():
    def episode(reward):
        settings = load_settings("realistic").replace("train", reward=reward)
        env = ScanEnv(n_tags=8, max_steps=4, settings=settings)
        env.reset(seed=4)
        open_tags = 8 - env.session.converged

        def potential():
            return -sum(bound_gap(e, settings.convergence) for e in env.session.estimates) / open_tags

        phis, rewards = [potential()], []
        for action in ([-1, -1], [1, 1], [-1, 1], [1, -1]):
            _, r, term, trunc, _ = env.step(np.array(action, dtype=np.float32))
            rewards.append(r)
            phis.append(potential())
            if term or trunc:
                break
        return np.array(rewards), np.array(phis)

    per_tag, _ = episode("per_tag")
    shaped, phis = episode("shaped")
    assert len(shaped) == len(per_tag)  # the reward never changes the episode
    np.testing.assert_allclose(shaped - per_tag, np.diff(phis), atol=1e-12)
    assert np.all(phis <= 0) and np.all(phis >= -1)
    assert np.abs(np.diff(phis)).max() > 0.01  # the scans moved the open tags' boxes (realistic: height)


def test_bound_gap_is_zero_at_convergence_one_when_never_located_and_counts_only_excess():
    criteria = load_settings("realistic").convergence
    never = TagEstimate("A", None, (math.inf,) * 3, math.inf, False, 0, 0)
    assert bound_gap(never, criteria) == 1.0
    tall = TagEstimate("B", (1.0, 1.0, 0.5), (0.0, 0.0, 0.0), 0.0, False, 50, 50,
                       region=(criteria.cx / 2, criteria.cy / 2, 2 * criteria.cz))
    tall = dataclasses.replace(tall, dop=criteria.dop / 2)
    if criteria.box == "interval":
        tall = dataclasses.replace(tall, interval=tall.region)
    assert bound_gap(tall, criteria) == pytest.approx((1 / 3) / 4)  # only z: log2(2) / 3
    assert bound_gap(dataclasses.replace(tall, converged=True), criteria) == 0.0


@pytest.mark.parametrize("flip_x,flip_y", [(True, False), (False, True), (True, True)])
def test_a_mirrored_state_gives_the_mirrored_observation(flip_x, flip_y):
    """Imitation's augmentation: mirroring the observation equals observing the mirrored state.

    The path runs along the track's border and along inner cell edges (x = 1.5, y = 1.0).
    """
    from rlsar.planning.observation import mirrored, setpoint_to_action

    s = Settings()
    rng = np.random.default_rng(5)

    def mirror(p):
        x, y = p[0], p[1]
        return (3.0 - x if flip_x else x, 2.0 - y if flip_y else y, *p[2:])

    estimates = [_est(f"T{i}", tuple(rng.uniform([0.1, 0.1, 0.1], [2.9, 1.9, 1.5])),
                      interval=tuple(rng.uniform(0.05, 0.8, 3)), converged=i % 4 == 3)
                 for i in range(9)] + [_est("lost", None, interval=(np.inf,) * 3)]
    path = ((0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (1.5, 2.0), (1.5, 1.0), (2.0, 1.0), (1.1, 0.7))
    state = PlannerState(tuple(estimates), (1.1, 0.7), 14.0, 2, s, path=path)
    twin = PlannerState(tuple(dataclasses.replace(e, position=None if e.position is None
                                                  else mirror(e.position)) for e in estimates),
                        mirror((1.1, 0.7)), 14.0, 2, s, path=tuple(mirror(p) for p in path))
    action = setpoint_to_action((2.4, 0.3), s)
    obs, act = mirrored(build_observation(state)[None], action[None], flip_x=flip_x, flip_y=flip_y)
    np.testing.assert_allclose(obs[0], build_observation(twin), atol=1e-5)
    np.testing.assert_allclose(act[0], setpoint_to_action(mirror((2.4, 0.3)), s), atol=1e-6)


def test_random_training_scenes_fill_the_configured_track():
    """A 6 x 2 m track's episodes draw 6 x 2 m stores (the tracks stores have), not the thesis'."""
    base = load_settings("calibrated")
    wide = dataclasses.replace(base, track=dataclasses.replace(base.track, x=(0.0, 6.0)),
                               region=dataclasses.replace(base.region, x=(0.0, 6.0)))
    env = ScanEnv(n_tags=30, max_steps=1, settings=wide)
    env.reset(seed=4)
    xs = [t.x for t in env.session.scanner.scene.tags]
    assert env.session.settings.track.x == (0.0, 6.0) and max(xs) > 3.0 and max(xs) <= 6.0
    thesis = ScanEnv(n_tags=30, max_steps=1, settings=base)
    thesis.reset(seed=4)
    assert max(t.x for t in thesis.session.scanner.scene.tags) <= 3.0
