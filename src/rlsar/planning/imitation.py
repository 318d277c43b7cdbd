"""Imitation: the policy network learns an expert planner's choices (behaviour cloning, then DAgger).

Beyond the thesis. PPO from scratch learns slowly where most scans localize
nothing (the realistic preset), while the information-driven planner
(``greedy``) needs no training and localizes within reach of the hindsight
bound there. So the policy is first taught to choose what an expert
chooses: at every state the collector visits, the expert is asked where it
would go, and the same MLP actor-critic that PPO trains is fitted to make
that setpoint its action (the log-likelihood of the expert's action under
the policy's Gaussian). Round 0 lets the expert fly (behaviour cloning);
round k ≥ 1 lets the policy fly each step with probability 1 − β_k,
β_k = 0.5^k, while the expert still labels every state it sees (DAgger:
Ross, Gordon and Bagnell, 2011), so that the policy learns to recover from
states its own mistakes lead to. The critic is fitted to the episodes'
discounted returns (eq. 3.15–3.16), so that a PPO fine-tune from the result
(``train --init-from``) starts from a value function that knows the task.
Both are fitted on every labelled state and on its three mirror images
across the track's centre lines (the problem is symmetric:
:func:`~rlsar.planning.observation.mirrored`).

Episodes draw their worlds from ``[train]`` (both presets, read rates, tag
counts) like PPO's, and run in parallel processes or on a Ray cluster.
The result is an ordinary ``policy.zip`` with its ``policy.json``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, Settings, settings_to_dict
from rlsar.errors import ConfigError, optional_import
from rlsar.planner import SessionAwarePlanner
from rlsar.planning.observation import mirrored
from rlsar.planning.ppo import policy_meta
from rlsar.records import Scene
from rlsar.workers import parallel_map

EXPERTS = ("greedy", "lookahead", "oracle", "hindsight")  # planners an imitation can learn from
PLAN_EXPERTS = ("hindsight",)  # a plan searched once from τ_init: it labels only its own flight
GAMMA = 0.99  # discount of the critic's returns (stable-baselines3's PPO default)
EPOCHS = 40  # passes over the aggregated data after each round ...
MIN_UPDATES = 2000  # ... and at least this many minibatch updates, however little data there is
BATCH = 256
LEARNING_RATE = 1e-3
VALUE_WEIGHT = 0.5  # weight of the critic's squared error against the actor's log-likelihood
EPISODE_SEED = 70_000  # first seed of the imitation episodes (their own stream)
DATA_FILE = "imitation.npz"  # every labelled state so far: obs, the expert's actions, returns


@dataclass(frozen=True)
class ImitationRound:
    """What one round collected and how its episodes went (the mix that flew them)."""

    round: int
    beta: float  # probability that the expert flies a step
    episodes: int
    samples: int
    tags_converged_share: float
    mean_distance_m: float
    seconds: float


def beta(round_index: int) -> float:
    """β_k: the expert flies every step in round 0, half as often in each round after."""
    return 1.0 if round_index == 0 else 0.5 ** round_index


def _episode(job: tuple[Any, ...]) -> dict[str, Any]:
    """One episode: the expert labels every state; the expert or the learner flies it."""
    from rlsar.planning.env import ScanEnv
    from rlsar.planning.ppo import PPOPlanner
    from rlsar.planning.registry import make_planner
    from rlsar.planning.worlds import TrainingWorlds

    settings, scene, expert_name, learner_files, expert_share, seed, max_steps, action = job
    env = ScanEnv(scene, settings=settings, max_steps=max_steps,
                  worlds=TrainingWorlds(settings) if scene is None else None, action=action)
    obs, _ = env.reset(seed=seed)
    session = env.session
    assert session is not None
    coin = np.random.default_rng([seed, 1])
    expert = make_planner(expert_name)
    expert.reset(session.settings, rng=np.random.default_rng([seed, 2]))
    if isinstance(expert, SessionAwarePlanner):
        expert.attach(session)
    learner = None
    if learner_files is not None:  # the policy travels as bytes: a Ray node may not share a disk
        import shutil
        import tempfile

        scratch = Path(tempfile.mkdtemp(prefix="rlsar-learner-"))
        try:
            for name, content in learner_files.items():
                (scratch / name).write_bytes(content)
            learner = PPOPlanner(scratch / "policy.zip")  # loaded: the files may go
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    observations, actions, rewards = [], [], []
    while True:
        state = session.state()
        label = expert.choose(state) if hasattr(expert, "choose") else expert.next_setpoint(state)
        flown = label if learner is None or coin.random() < expert_share else \
            learner.next_setpoint(state)
        observations.append(obs)
        actions.append(env.action_for(label))
        obs, reward, terminated, truncated, _ = env.step(env.action_for(flown))
        if hasattr(expert, "flew"):
            expert.flew(state.antenna, flown)
        rewards.append(reward)
        if terminated or truncated:
            break
    returns = np.zeros(len(rewards), dtype=np.float32)
    running = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        running = rewards[i] + GAMMA * running
        returns[i] = running
    return {"obs": np.asarray(observations, dtype=np.float32),
            "actions": np.asarray(actions, dtype=np.float32), "returns": returns,
            "converged": session.converged, "tags": len(session.estimates),
            "distance_m": session.distance_m}


def _add_earlier(data: dict[str, list[np.ndarray]], path: Path, model: Any) -> None:
    """An earlier run's labelled states, checked against the policy's shapes, into ``data``."""
    try:
        with np.load(path) as kept:
            earlier = {key: kept[key] for key in data}
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"{path}: not an imitation's labelled states ({exc})") from None
    obs_size = model.observation_space.shape[0]
    act_size = model.action_space.shape[0] if model.action_space.shape else 1
    if earlier["obs"].ndim != 2 or earlier["obs"].shape[1] != obs_size or \
            earlier["actions"].reshape(len(earlier["actions"]), -1).shape[1] != act_size:
        raise ConfigError(f"{path}: its states are {earlier['obs'].shape[1:]} and actions "
                          f"{earlier['actions'].shape[1:]}, this policy's {obs_size} and {act_size}")
    for key in data:
        data[key].append(earlier[key])


def _new_model(settings: Settings, scene: Scene | None, max_steps: int, seed: int,
               action: str = "setpoint") -> Any:
    """A fresh PPO actor-critic of the shape ``rlsar train`` makes (minibatch of thesis §4.2)."""
    sb3 = optional_import("stable_baselines3", "PPO")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rlsar.planning.ppo import MINIBATCH, _make_env, policy_class

    env = DummyVecEnv([_make_env(scene, settings, max_steps, seed, 0, action)])
    return sb3.PPO(policy_class(action), env, batch_size=MINIBATCH, seed=seed, verbose=0,
                   device="cpu")


def with_mirrors(obs: np.ndarray, actions: np.ndarray, returns: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The labelled states and their three mirror images across the track's centre lines."""
    views = [mirrored(obs, actions, flip_x=fx, flip_y=fy) for fx in (False, True)
             for fy in (False, True)]
    return (np.concatenate([o for o, _ in views]), np.concatenate([a for _, a in views]),
            np.tile(returns, len(views)))


def fit(model: Any, obs: np.ndarray, actions: np.ndarray, returns: np.ndarray, *,
        epochs: int = EPOCHS, seed: int = 0) -> float:
    """Fit the actor to the expert's actions and the critic to the returns; the last epoch's loss."""
    import torch

    policy = model.policy
    policy.set_training_mode(True)
    optimiser = torch.optim.Adam(policy.parameters(), lr=LEARNING_RATE)
    o, a, r = (torch.as_tensor(v) for v in (obs, actions, returns))
    generator = torch.Generator().manual_seed(seed)
    loss_value = float("nan")
    batches = -(-len(o) // BATCH)
    for _ in range(max(epochs, -(-MIN_UPDATES // batches))):
        order = torch.randperm(len(o), generator=generator)
        total = 0.0
        for start in range(0, len(o), BATCH):
            idx = order[start:start + BATCH]
            values, log_prob, _ = policy.evaluate_actions(o[idx], a[idx])
            loss = -log_prob.mean() + VALUE_WEIGHT * torch.mean((values.flatten() - r[idx]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        loss_value = total / len(o)
    policy.set_training_mode(False)
    return loss_value


def imitate(out: str | Path, *, expert: str = "greedy", settings: Settings, rounds: int = 4,
            episodes: int = 48, seed: int = 0, scene: Scene | None = None,
            max_steps: int = DEFAULT_MAX_STEPS, workers: int | None = None,
            ray_address: str | None = None, action: str = "setpoint",
            init_from: str | Path | None = None, data_from: str | Path | None = None,
            progress: Callable[[int, int], None] | None = None) -> Path:
    """Behaviour cloning, then ``rounds − 1`` DAgger rounds; writes ``policy.zip``, ``policy.json``.

    Every round flies ``episodes`` episodes (the first with the expert alone),
    adds their labelled states to the data (kept in ``imitation.npz``), and
    refits the policy on all of it. ``action``: a setpoint policy learns the
    expert's setpoint (with the mirror images); a candidate policy learns which
    candidate row is nearest the expert's setpoint (its rows name no position,
    so a mirror image is the same data). ``oracle`` and ``hindsight`` see the
    truth, the policy only the session's belief (asymmetric imitation);
    ``hindsight`` plans once from τ_init, so it labels only states of its own
    flight: behaviour cloning, one round. ``init_from``: start from this
    policy's weights (:func:`~rlsar.planning.ppo.warm_start`); ``data_from``: an earlier
    run's labelled states (its ``imitation.npz``, of the same action), fitted with this run's.
    """
    if expert not in EXPERTS:
        raise ConfigError(f"--imitate {expert!r}: the expert must be one of {', '.join(EXPERTS)}")
    if expert in PLAN_EXPERTS and rounds != 1:
        raise ConfigError(f"--imitate {expert}: its plan is searched once from τ_init and labels "
                          f"only its own flight, so it takes --imitation-rounds 1 (behaviour "
                          f"cloning), got {rounds}")
    import torch

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    model = _new_model(settings, scene, max_steps, seed, action)
    if init_from is not None:
        from rlsar.planning.ppo import warm_start

        warm_start(model, init_from)
    data: dict[str, list[np.ndarray]] = {"obs": [], "actions": [], "returns": []}
    if data_from is not None:
        _add_earlier(data, Path(data_from), model)
    history: list[ImitationRound] = []
    learner: dict[str, bytes] | None = None
    done, total = 0, rounds * episodes
    meta: dict[str, Any] = {}
    for k in range(rounds):
        started = time.monotonic()
        share = beta(k)
        first = EPISODE_SEED + 1000 * seed + k * episodes
        jobs = [(settings, scene, expert, learner, share, first + i, max_steps, action)
                for i in range(episodes)]

        def step(i: int, n: int, done: int = done) -> None:
            if progress:
                progress(done + i, total)

        results = parallel_map(_episode, jobs, workers=workers, ray_address=ray_address,
                               progress=step)
        done += episodes
        for key in data:
            data[key].extend(r[key] for r in results)
        arrays = tuple(np.concatenate(data[key]) for key in ("obs", "actions", "returns"))
        loss = fit(model, *(with_mirrors(*arrays) if action == "setpoint" else arrays),
                   seed=seed + k)
        history.append(ImitationRound(
            k, share, episodes, int(sum(len(r["returns"]) for r in results)),
            float(sum(r["converged"] for r in results) / max(1, sum(r["tags"] for r in results))),
            float(np.mean([r["distance_m"] for r in results])), time.monotonic() - started))
        model.save(out / "policy.zip")
        np.savez_compressed(out / DATA_FILE, **{k: np.concatenate(v) for k, v in data.items()})
        meta = {**policy_meta(action),
                "imitation": {"expert": expert, "rounds": rounds, "episodes": episodes,
                              "seed": seed, "loss": loss,
                              "init_from": None if init_from is None else Path(init_from).name,
                              "history": [r.__dict__ for r in history]},
                "max_steps": max_steps,
                "scene": None if scene is None else scene.extra.get("name", "fixed"),
                "settings": settings_to_dict(settings)}
        (out / "policy.json").write_text(json.dumps(meta, indent=2) + "\n")
        learner = {name: (out / name).read_bytes() for name in ("policy.zip", "policy.json")}
    return out / "policy.zip"
