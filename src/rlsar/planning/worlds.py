"""Training worlds: one draw per episode from the ``[train]`` ranges (:mod:`rlsar.config.training`).

A world is a configuration (its simulator preset and the SAR settings that
preset needs) on the run's track, with the read rate, the reader's phase
and RSSI noise, the share of hidden tags and the tag count drawn uniformly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from rlsar.config import Settings, load_settings
from rlsar.errors import ConfigError


@dataclass(frozen=True)
class World:
    """One episode's world: its settings, and the random scene's tag count and hidden share."""

    settings: Settings
    n_tags: int
    hidden_share: float


class TrainingWorlds:
    """Draws training worlds from ``settings.train`` on ``settings``' track, region and grid.

    Raises:
        ConfigError: a world in ``train.worlds`` cannot be loaded (named with the key).
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.ranges = settings.train
        bases = []
        for world in self.ranges.worlds:
            try:
                loaded = load_settings(world)
            except ConfigError as exc:
                raise ConfigError(f"train.worlds: {exc}") from None
            bases.append(dataclasses.replace(loaded, track=settings.track, region=settings.region,
                                             grid=settings.grid, site=settings.site,
                                             train=settings.train))
        self.bases = tuple(bases) or (settings,)
        self.names = tuple(self.ranges.worlds) or ("own",)

    def draw(self, rng: np.random.Generator) -> World:
        """One world; every quantity from ``rng`` alone, in a fixed order."""
        r = self.ranges
        base = self.bases[int(rng.integers(len(self.bases)))]
        rate, phase, rssi, hidden = (float(rng.uniform(*span)) for span in (
            r.read_rate_hz, r.phase_noise_rad, r.rssi_noise_db, r.hidden_share))
        n_tags = int(rng.integers(int(r.tags[0]), int(r.tags[1]) + 1))
        settings = base.replace("sim", read_rate_hz=rate, phase_noise_rad=phase, rssi_noise_db=rssi)
        return World(settings, n_tags, hidden)
