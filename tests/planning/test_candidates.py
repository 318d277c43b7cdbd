"""Candidate scans: greedy's terms per candidate, the candidate observation and its policy."""

import dataclasses
import json

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.planner import PlannerState
from rlsar.planning.candidates import (
    CANDIDATE_FEATURES,
    MAX_CANDIDATES,
    candidate_grid,
    candidate_observation,
    candidate_setpoints,
)
from rlsar.planning.env import ScanEnv
from rlsar.planning.greedy import GreedyPlanner
from rlsar.records import Scene, SceneTag
from rlsar.sar.localizer import TagEstimate
from rlsar.session import Session
from rlsar.sim.scanner import SimScanner

FIVE = Scene(tuple(SceneTag(f"T{i}", x, y, z) for i, (x, y, z) in enumerate(
    [(0.4, 0.5, 0.3), (1.1, 1.6, 0.9), (1.9, 0.7, 0.2), (2.6, 1.4, 0.6), (1.5, 1.0, 1.1)])))
FAST = Settings().replace("grid", dx=0.25, dy=0.25, dz=0.4).replace("sim", read_rate_hz=40.0)


def _rows(obs):
    rows = obs[:MAX_CANDIDATES * CANDIDATE_FEATURES].reshape(MAX_CANDIDATES, CANDIDATE_FEATURES)
    return rows[rows[:, 0] > 0.5]


def test_the_row_that_scores_best_is_greedys_choice_at_every_step():
    """The rows carry greedy's own score: its best is where greedy goes, flown ground included."""
    session = Session(SimScanner(FIVE, FAST, rng=np.random.default_rng(3)), FAST, max_steps=5)
    greedy = GreedyPlanner()
    greedy.reset(FAST, rng=np.random.default_rng(0))
    session.begin()
    checked = 0
    while not (session.all_converged or session.truncated):
        state = session.state()
        obs, setpoints = candidate_observation(state)
        rows = _rows(obs)
        every = candidate_setpoints(state, candidate_grid(FAST))
        away = np.linalg.norm(every - np.array(state.antenna), axis=1) >= 1e-6  # not where it is
        assert len(every) == len(candidate_grid(FAST)) + sum(
            1 for e in state.estimates if not e.converged and e.position is not None)
        assert len(rows) == len(setpoints) == away.sum() and away.sum() < len(every)
        assert np.all((obs >= 0.0) & (obs <= 1.0))
        choice = greedy.next_setpoint(state)
        assert tuple(setpoints[int(np.argmax(rows[:, 2]))]) == pytest.approx(choice)
        assert rows[:, 2].max() == 1.0
        session.advance(choice)
        checked += 1
    assert checked >= 2


def _est(epc, pos, interval, converged=False):
    return TagEstimate(epc, pos, interval, 0.05, converged, 10, 10)


@pytest.mark.parametrize("flip_x,flip_y", [(True, False), (False, True), (True, True)])
def test_a_mirrored_state_gives_the_same_rows_at_the_mirrored_setpoints(flip_x, flip_y):
    s = Settings()
    rng = np.random.default_rng(8)

    def mirror(p):
        return (3.0 - p[0] if flip_x else p[0], 2.0 - p[1] if flip_y else p[1], *p[2:])

    estimates = [_est(f"T{i}", tuple(rng.uniform([0.1, 0.1, 0.1], [2.9, 1.9, 1.5])),
                      tuple(rng.uniform(0.05, 0.8, 3)), converged=i % 4 == 3) for i in range(9)]
    path = ((0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (0.0, 2.0), (1.5, 1.0), (2.0, 0.4), (1.1, 0.7))
    state = PlannerState(tuple(estimates), (1.1, 0.7), 14.0, 3, s, path=path)
    twin = PlannerState(tuple(dataclasses.replace(e, position=mirror(e.position)) for e in estimates),
                        mirror((1.1, 0.7)), 14.0, 3, s, path=tuple(mirror(p) for p in path))
    obs, setpoints = candidate_observation(state)
    twin_obs, twin_setpoints = candidate_observation(twin)
    rows, twin_rows = _rows(obs), _rows(twin_obs)
    assert len(rows) == len(twin_rows) == len(setpoints)
    for row, point in zip(rows, setpoints, strict=True):
        j = int(np.argmin(np.linalg.norm(twin_setpoints - np.array(mirror(point)), axis=1)))
        assert np.linalg.norm(twin_setpoints[j] - np.array(mirror(point))) < 1e-9
        np.testing.assert_allclose(twin_rows[j], row, atol=1e-6)
    np.testing.assert_allclose(obs[MAX_CANDIDATES * CANDIDATE_FEATURES:],
                               twin_obs[MAX_CANDIDATES * CANDIDATE_FEATURES:])


def test_the_candidate_env_flies_a_row_and_refuses_an_index_that_is_none():
    env = ScanEnv(FIVE, settings=FAST, max_steps=3, action="candidate")
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs) and env.action_space.n == MAX_CANDIDATES
    n = len(_rows(obs))
    for index in (0, 7, n - 1):  # (a tag's own point may also be a grid point: the first row)
        assert env.setpoint_of(env.action_for(env.setpoint_of(index))) == env.setpoint_of(index)
    assert env.setpoint_of(env.action_for((0.26, 0.01))) == (0.25, 0.0)  # the nearest row
    with pytest.raises(ValueError, match=f"candidate {n} is not one of the {n} candidate scans"):
        env.setpoint_of(n)
    target = env.setpoint_of(3)
    env.step(3)
    assert env.session.state().antenna == pytest.approx(target)
    with pytest.raises(ValueError, match="action must be one of setpoint, candidate"):
        ScanEnv(FIVE, action="joystick")


pytest.importorskip("stable_baselines3")


def test_the_scorer_never_picks_padding_and_scores_rows_alike_in_any_order():
    import torch

    from rlsar.planning.imitation import _new_model
    from rlsar.planning.scorer import MASKED_LOGIT

    model = _new_model(FAST, FIVE, 3, seed=0, action="candidate")
    env = ScanEnv(FIVE, settings=FAST, max_steps=3, action="candidate")
    obs, _ = env.reset(seed=2)
    n = len(_rows(obs))
    extractor = model.policy.mlp_extractor
    logits = extractor.forward_actor(torch.as_tensor(obs[None]))[0]
    assert torch.all(logits[n:] == MASKED_LOGIT) and torch.all(logits[:n] > MASKED_LOGIT / 2)
    order = np.random.default_rng(0).permutation(n)
    shuffled = obs.copy()
    block = shuffled[:n * CANDIDATE_FEATURES].reshape(n, CANDIDATE_FEATURES)
    shuffled[:n * CANDIDATE_FEATURES] = block[order].ravel()
    again = extractor.forward_actor(torch.as_tensor(shuffled[None]))[0]
    torch.testing.assert_close(again[:n], logits[:n][order])
    value = model.policy.predict_values(torch.as_tensor(obs[None]))
    torch.testing.assert_close(model.policy.predict_values(torch.as_tensor(shuffled[None])), value)
    sampled = [int(model.predict(obs, deterministic=False)[0]) for _ in range(50)]
    assert max(sampled) < n


@pytest.mark.slow  # about 20 s: 2 rounds of 2 episodes and their fits
def test_a_candidate_policy_imitates_greedy_and_flies_as_ppo(tmp_path):
    from rlsar.planning.imitation import _new_model, imitate
    from rlsar.planning.ppo import PPOPlanner

    path = imitate(tmp_path, expert="greedy", settings=FAST, scene=FIVE, rounds=2, episodes=2,
                   max_steps=5, workers=1, action="candidate")
    meta = json.loads((tmp_path / "policy.json").read_text())
    assert meta["action"] == "candidate" and meta["candidate_layout"] == 1
    data = np.load(tmp_path / "imitation.npz")
    learner = PPOPlanner(path)
    taught = learner.model.predict(data["obs"], deterministic=True)[0]
    untrained = _new_model(FAST, FIVE, 5, seed=0, action="candidate").predict(
        data["obs"], deterministic=True)[0]
    assert np.mean(taught == data["actions"]) >= 0.9 > 0.5 > np.mean(untrained == data["actions"])
    # flown through the session, it goes where greedy goes on a state it was not taught
    session = Session(SimScanner(FIVE, FAST, rng=np.random.default_rng(11)), FAST, max_steps=3)
    session.begin()
    state = session.state()
    greedy = GreedyPlanner()
    greedy.reset(FAST, rng=np.random.default_rng(0))
    assert learner.next_setpoint(state) == pytest.approx(greedy.choose(state))
