"""PPO training of the trajectory planner (thesis §3.3, §4.2) and the planner that runs a policy.

Training uses stable-baselines3's PPO with an MLP actor-critic and Adam,
minibatch 64 (thesis §4.2), over vectorised :class:`~rlsar.planning.env.ScanEnv`
copies. Evaluation, progress and the learning curve are SB3 callbacks. A
trained policy is saved as ``policy.zip`` with ``policy.json`` beside it:
the observation layout version, N, the settings and the training run.

stable-baselines3 and torch are the ``rl`` extra (``pip install 'rlsar[rl]'``).
"""

from __future__ import annotations

import functools
import json
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, Settings, load_settings, settings_to_dict
from rlsar.config.training import DEFAULT_SCENE_POOL
from rlsar.errors import ConfigError, optional_import
from rlsar.planner import PlannerState
from rlsar.planning.candidates import (
    CANDIDATE_LAYOUT,
    candidate_observation,
    candidate_observation_size,
)
from rlsar.planning.observation import (
    N_TAGS,
    OBSERVATION_SIZES,
    OBSERVATION_VERSION,
    action_to_setpoint,
    build_observation,
)
from rlsar.records import Scene
from rlsar.workers import single_threaded_children

SHIPPED_POLICY = Path(__file__).resolve().parent.parent / "data" / "policy.zip"
MINIBATCH = 64  # thesis §4.2
CHECKPOINTS = "checkpoints"  # folder of a training's intermediate policies, under its output


def _sb3() -> Any:
    return optional_import("stable_baselines3", "PPO")


def _make_env(scene: Scene | None, settings: Settings, max_steps: int, seed: int,
              scene_pool: int = 0, action: str = "setpoint") -> Callable:
    def make() -> Any:
        from stable_baselines3.common.monitor import Monitor

        from rlsar.planning.env import ScanEnv
        from rlsar.planning.worlds import TrainingWorlds

        worlds = TrainingWorlds(settings) if scene is None else None
        env = Monitor(ScanEnv(scene, settings=settings, max_steps=max_steps,
                              scene_pool=scene_pool, worlds=worlds, action=action))
        env.reset(seed=seed)
        return env

    return make


def policy_class(action: str) -> Any:
    """The actor-critic for an action kind: SB3's MLP for setpoints, the shared scorer for candidates."""
    if action == "candidate":
        from rlsar.planning.scorer import CandidatePolicy

        return CandidatePolicy
    return "MlpPolicy"


def policy_meta(action: str) -> dict[str, Any]:
    """What ``policy.json`` says of a policy's inputs and outputs, for :class:`PPOPlanner`."""
    if action == "candidate":
        return {"action": "candidate", "candidate_layout": CANDIDATE_LAYOUT}
    return {"action": "setpoint", "observation_version": OBSERVATION_VERSION, "n_tags": N_TAGS}


def train(
    out: str | Path,
    *,
    timesteps: int = 150_000,
    envs: int = 1,
    seed: int = 0,
    scene: Scene | None = None,
    settings: Settings | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    n_steps: int = 512,
    eval_every: int = 10_000,
    scene_pool: int = DEFAULT_SCENE_POOL,
    init_from: str | Path | None = None,
    critic_warmup: int = 0,
    action: str = "setpoint",
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Train a policy and write ``policy.zip``, ``policy.json``, ``learning_curve.png`` to ``out``.

    Random scenes draw their world from ``settings.train`` (both presets, read
    rate, noise, hidden share, tag count: :mod:`rlsar.planning.worlds`).
    Each of the ``envs`` worker processes keeps ``scene_pool`` drawn scenes with
    their τ_init scans (:class:`~rlsar.planning.env.ScanEnv`) and runs its
    hologram kernel on one thread, so that the workers share the cores
    instead of competing for them. Evaluation uses fresh scenes. Every
    ``eval_every`` interactions the policy is also saved under
    ``out/checkpoints/`` (:class:`~rlsar.planning.callbacks.PolicyCheckpoints`),
    so that a training cut short goes on from there. ``init_from`` starts from a trained policy's
    weights (:func:`warm_start`); for its first ``critic_warmup`` interactions only the
    critic learns (:class:`~rlsar.planning.callbacks.CriticWarmup`).
    """
    sb3 = _sb3()
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from rlsar.planning.callbacks import CriticWarmup, PolicyCheckpoints, ProgressCallback

    settings = settings or load_settings("calibrated")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    makers = [_make_env(scene, settings, max_steps, seed + i, scene_pool, action)
              for i in range(envs)]
    if envs > 1:  # spawn: the parent's numba thread pool does not survive a fork
        with single_threaded_children():
            vec = SubprocVecEnv(makers, start_method="spawn")
    else:
        vec = DummyVecEnv(makers)
    vec.seed(seed)
    recorder = ProgressCallback(timesteps, progress)
    meta = {**policy_meta(action), "timesteps": timesteps, "envs": envs, "seed": seed, "max_steps": max_steps,
            "scene_pool": scene_pool, "n_steps": n_steps,
            "init_from": None if init_from is None else Path(init_from).name,
            "critic_warmup": critic_warmup,
            "scene": None if scene is None else scene.extra.get("name", "fixed"),
            "settings": settings_to_dict(settings)}
    eval_env = DummyVecEnv([_make_env(scene, settings, max_steps, seed + 10_000, 0, action)])
    callbacks = CallbackList([
        recorder,
        EvalCallback(eval_env, n_eval_episodes=3, eval_freq=max(1, eval_every // envs),
                     log_path=str(out), deterministic=True, verbose=0),
        PolicyCheckpoints(out / CHECKPOINTS, eval_every, meta),
        CriticWarmup(critic_warmup),
    ])
    import torch

    torch.set_num_threads(1)  # the workers own the cores; the MLP updates are small
    model = sb3.PPO(policy_class(action), vec, n_steps=max(MINIBATCH, n_steps // envs),
                    batch_size=MINIBATCH, seed=seed, verbose=0, device="cpu")
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's own leaves /tmp/SB3-* folders
    if init_from is not None:
        warm_start(model, init_from)
    with warnings.catch_warnings():  # a subprocess training env beside an in-process eval env
        warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
        model.learn(total_timesteps=timesteps, callback=callbacks)
    model.save(out / "policy.zip")
    vec.close()
    eval_env.close()
    (out / "policy.json").write_text(json.dumps(meta, indent=2) + "\n")
    _learning_curve(recorder.curve, out / "learning_curve.png")
    return out / "policy.zip"


def warm_start(model: Any, path: str | Path) -> None:
    """Copy a trained policy's weights into ``model``, whose observation may be longer.

    Observation layouts only ever append entries, so an older policy's input
    weights fill the first columns and the new entries' columns start at zero:
    the warm-started policy acts exactly as the old one until training moves it.

    Raises:
        ConfigError: ``path`` is not a policy of the same network shape.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no trained policy to start from")
    old = _sb3().PPO.load(path, device="cpu").policy.state_dict()
    new = model.policy.state_dict()
    for key, value in new.items():
        source = old.get(key)
        if source is None:
            raise ConfigError(f"{path}: has no {key}; not a policy of this network")
        if source.shape == value.shape:
            new[key] = source.clone()
        elif (source.dim() == 2 and source.shape[0] == value.shape[0]
              and source.shape[1] < value.shape[1]):
            grown = value.new_zeros(value.shape)
            grown[:, :source.shape[1]] = source
            new[key] = grown
        else:
            raise ConfigError(f"{path}: {key} is {tuple(source.shape)}, this network needs "
                              f"{tuple(value.shape)}")
    model.policy.load_state_dict(new)


def _learning_curve(curve: list[tuple[int, float, float]], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.6))
    ax = fig.subplots()
    if curve:
        steps, returns, _ = (np.array(c) for c in zip(*curve, strict=True))
        ax.plot(steps, returns, ".", ms=3, alpha=0.4, label="episode return")
        window = max(1, len(returns) // 20)
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1:], smooth, label=f"mean of {window}")
        ax.legend()
    ax.set(xlabel="interactions", ylabel="return", title="PPO learning curve")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


@functools.lru_cache(maxsize=4)
def _load_model(path: str, mtime_ns: int) -> Any:
    """A policy loaded once per process (an evaluation worker runs many rounds with it)."""
    return _sb3().PPO.load(path, device="cpu")


class PPOPlanner:
    """A trained policy as a planner (``--planner ppo``): the eq. 3.14 state in, a setpoint out.

    Layouts only ever append entries, so a policy trained on an older
    version (1: the thesis' 5N + 3 entries) is given the first entries of
    the current state; a newer or unknown version is refused. A candidate
    policy (``"action": "candidate"`` in ``policy.json``) is given the
    candidate rows and flies the row it scores highest.

    Args:
        path: ``policy.zip`` with its ``policy.json`` (the observation version).
    """

    name = "ppo"

    def __init__(self, path: str | Path | None = None) -> None:
        path = Path(path) if path is not None else SHIPPED_POLICY
        if not path.exists():
            raise ConfigError(
                f"{path}: no trained policy (none ships yet; train one with rlsar train)")
        meta_path = path.with_suffix(".json")
        meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
        self.action = meta.get("action", "setpoint")
        self.model = None
        if self.action == "candidate":
            layout = meta.get("candidate_layout")
            if layout != CANDIDATE_LAYOUT:
                raise ConfigError(f"{path}: candidate layout {layout} is not the one this rlsar "
                                  f"reads ({CANDIDATE_LAYOUT}); retrain the policy or update rlsar")
            self._load(path, candidate_observation_size(), f"candidate layout {layout}")
            return
        if self.action != "setpoint":
            raise ConfigError(f"{path}: action {self.action!r} is not one this rlsar flies "
                              f"(setpoint, candidate)")
        version = meta.get("observation_version")
        if version not in OBSERVATION_SIZES:
            raise ConfigError(
                f"{path}: observation version {version} is not one this rlsar reads "
                f"({', '.join(map(str, OBSERVATION_SIZES))}); retrain the policy or update rlsar")
        self.n_tags = int(meta.get("n_tags", N_TAGS))
        self.size = OBSERVATION_SIZES[version](self.n_tags)
        self._load(path, self.size, f"version {version}")

    def _load(self, path: Path, size: int, layout: str) -> None:
        self.model = _load_model(str(path.resolve()), path.stat().st_mtime_ns)
        if self.model.observation_space.shape != (size,):
            raise ConfigError(f"{path}: the policy takes {self.model.observation_space.shape} "
                              f"observations, {layout} has {size} entries")

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Nothing to prepare: the policy is deterministic."""

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The policy's action for the eq. 3.14 state, mapped onto the track (or its best candidate)."""
        if self.action == "candidate":
            obs, setpoints = candidate_observation(state)
            index, _ = self.model.predict(obs, deterministic=True)
            x, y = setpoints[int(index)]
            return (float(x), float(y))
        obs = build_observation(state, self.n_tags)[:self.size]
        action, _ = self.model.predict(obs, deterministic=True)
        return action_to_setpoint(action, state.settings)
