"""stable-baselines3 callbacks of ``rlsar train`` (imported only when training: the ``rl`` extra)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class ProgressCallback(BaseCallback):
    """Reports progress and records each finished episode's (interactions, return, length).

    Args:
        total: the training's interactions, passed to ``progress`` with the count so far.
        progress: called after every environment step, or ``None``.
    """

    def __init__(self, total: int, progress: Callable[[int, int], None] | None = None) -> None:
        super().__init__()
        self.total = total
        self.progress = progress
        self.curve: list[tuple[int, float, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            episode = info.get("episode")
            if episode is not None:
                self.curve.append((self.num_timesteps, float(episode["r"]), float(episode["l"])))
        if self.progress is not None:
            self.progress(self.num_timesteps, self.total)
        return True


class PolicyCheckpoints(BaseCallback):
    """Saves the policy every ``every`` interactions as ``policy_N_steps.zip`` with its ``.json``.

    Each checkpoint flies as ``ppo:PATH`` and starts a new training with
    ``--init-from``, so a training cut short loses at most ``every`` interactions.

    Args:
        folder: where the checkpoints go.
        every: interactions between checkpoints (all workers together).
        meta: the ``policy.json`` content; ``timesteps`` is set to the checkpoint's count.
    """

    def __init__(self, folder: Path, every: int, meta: dict[str, Any]) -> None:
        super().__init__()
        self.folder, self.every, self.meta = folder, every, meta
        self._next = every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            self.folder.mkdir(parents=True, exist_ok=True)
            path = self.folder / f"policy_{self.num_timesteps}_steps.zip"
            self.model.save(path)
            meta = {**self.meta, "timesteps": self.num_timesteps}
            path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
        return True


class CriticWarmup(BaseCallback):
    """Trains only the value function for the first ``until`` interactions, then everything.

    A policy warm-started from another training (``--init-from``) brings a
    critic fitted to that training's reward and worlds; its advantages are
    then wrong, and the first PPO updates move the actor by them. Freezing
    the actor (its layers, action head and log σ) while the critic refits
    to the new returns keeps the warm start's behaviour until the
    advantages mean something.
    """

    def __init__(self, until: int) -> None:
        super().__init__()
        self.until = until
        self.frozen = False

    def _actor_parameters(self) -> list[Any]:
        """The MLP's actor layers, action head and log σ; the candidate scorer's actor."""
        policy = self.model.policy
        extractor = policy.mlp_extractor
        actor = extractor.policy_net if hasattr(extractor, "policy_net") else extractor.actor
        log_std = [policy.log_std] if hasattr(policy, "log_std") else []
        return [*actor.parameters(), *policy.action_net.parameters(), *log_std]

    def _set_frozen(self, frozen: bool) -> None:
        for p in self._actor_parameters():
            p.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set_frozen(self.until > 0)

    def _on_rollout_start(self) -> None:  # a rollout begun after the warm-up updates the actor
        if self.frozen and self.num_timesteps >= self.until:
            self._set_frozen(False)

    def _on_step(self) -> bool:
        return True
