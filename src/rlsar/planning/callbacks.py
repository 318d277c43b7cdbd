"""stable-baselines3 callbacks of ``rlsar train`` (imported only when training: the ``rl`` extra)."""

from __future__ import annotations

from collections.abc import Callable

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
