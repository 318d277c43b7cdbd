"""The ``[train]`` section: the worlds PPO training episodes are drawn from (thesis §4.2, widened).

The thesis trains in one simulated world. Here each training episode draws
a configuration from ``worlds`` (a packaged name such as ``calibrated`` or
``realistic``, or a TOML path; the run's own track, region and grid are
kept), then the read rate, the reader's phase and RSSI noise, the share of
hidden tags and the number of tags uniformly from the ranges below, so that
one policy serves both simulator presets and any tag count. A range of one
value, ``[x, x]``, fixes that quantity; an empty ``worlds`` uses the run's
own configuration.

``reward`` picks the terminal term of the training reward
(:mod:`rlsar.planning.env`): ``"thesis"`` pays the success reward once, when
every tag has converged (eq. 3.15); ``"per_tag"`` pays the same total in
shares, one per tag as it converges, so that an episode that ends at the
step limit still tells the policy which flights localized tags;
``"shaped"`` adds to ``"per_tag"`` a potential-based term that pays a scan
for bringing open tags' boxes and DoP closer to eq. 3.13's bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

from rlsar.errors import ConfigError

Span = tuple[float, float]
NAMED_WORLDS = ("thesis", "calibrated", "realistic", "rough")
REWARDS = ("thesis", "per_tag", "shaped")
DEFAULT_SCENE_POOL = 256  # drawn scenes kept per training worker (rlsar train --scene-pool)


@dataclass(frozen=True)
class TrainConfig:
    """Ranges of the training worlds; each episode draws one value of each, uniformly."""

    worlds: tuple[str, ...] = ("calibrated", "realistic")  # configurations, equally likely
    tags: Span = (5.0, 50.0)  # tags per random scene, integers, both ends included
    read_rate_hz: Span = (100.0, 750.0)  # [reads/s] the reader's total read rate
    phase_noise_rad: Span = (0.05, 0.15)  # [rad] σ of the reported phase (3°–9°)
    rssi_noise_db: Span = (0.5, 2.0)  # [dB] σ of the reported RSSI
    hidden_share: Span = (0.0, 0.5)  # share of tags hidden in shelf compartments
    reward: str = "thesis"  # "thesis": at the end; "per_tag": per converged tag; "shaped": + progress

    def check(self) -> None:
        """Raise ConfigError, naming the key, if a range is empty or out of bounds."""
        if self.reward not in REWARDS:
            raise ConfigError(f"train.reward: must be one of {', '.join(REWARDS)}, "
                              f"got {self.reward!r}")
        for world in self.worlds:
            if world not in NAMED_WORLDS and not world.endswith(".toml"):
                raise ConfigError(f"train.worlds: {world!r} is neither one of "
                                  f"{', '.join(NAMED_WORLDS)} nor a .toml path")
        for key in ("tags", "read_rate_hz", "phase_noise_rad", "rssi_noise_db", "hidden_share"):
            lo, hi = getattr(self, key)
            if not lo <= hi:
                raise ConfigError(f"train.{key}: expected [low, high] with low <= high, "
                                  f"got [{lo}, {hi}]")
        lo, hi = self.tags
        if lo < 1 or lo != int(lo) or hi != int(hi):
            raise ConfigError(f"train.tags: expected whole numbers of at least 1, got [{lo}, {hi}]")
        if self.read_rate_hz[0] <= 0:
            raise ConfigError(f"train.read_rate_hz: must be positive, got {self.read_rate_hz[0]}")
        for key in ("phase_noise_rad", "rssi_noise_db"):
            if getattr(self, key)[0] < 0:
                raise ConfigError(f"train.{key}: must not be negative, got {getattr(self, key)[0]}")
        if not 0 <= self.hidden_share[0] <= self.hidden_share[1] <= 1:
            raise ConfigError(f"train.hidden_share: must lie in [0, 1], got {list(self.hidden_share)}")
