"""The candidate policy's network: one shared scorer per candidate scan (beyond the thesis).

The thesis' policy maps the eq. 3.14 state to a setpoint. The candidate
policy instead reads one row of greedy's expected terms per candidate scan
(:func:`~rlsar.planning.candidates.candidate_observation`) and gives each a
logit from the same small MLP, so its choice does not depend on how many
tags or candidates there are, nor on their order, and a mirrored state is
scored alike. The actor's distribution is a categorical over the rows
(padding rows masked out); the critic pools the rows' embeddings (masked
mean and max) with the global features. It is an ordinary
stable-baselines3 ``ActorCriticPolicy``, so PPO trains it as it trains the MLP.

torch and stable-baselines3 are the ``rl`` extra.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from rlsar.planning.candidates import CANDIDATE_FEATURES, CANDIDATE_GLOBALS, MAX_CANDIDATES

HIDDEN = 64  # width of the scorer's and the critic's layers
MASKED_LOGIT = -1e8  # the logit of a padding row: never chosen


def _mlp(width_in: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width_in, HIDDEN), nn.Tanh(), nn.Linear(HIDDEN, HIDDEN), nn.Tanh())


class CandidateScorer(nn.Module):
    """SB3's ``mlp_extractor``: the actor's latent is the rows' logits, the critic's a pooled one."""

    def __init__(self) -> None:
        super().__init__()
        width = CANDIDATE_FEATURES + CANDIDATE_GLOBALS
        self.actor = nn.Sequential(_mlp(width), nn.Linear(HIDDEN, 1))
        self.critic = _mlp(width)
        self.latent_dim_pi = MAX_CANDIDATES
        self.latent_dim_vf = 2 * HIDDEN + CANDIDATE_GLOBALS

    @staticmethod
    def _rows(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The rows with the globals appended to each, the real-row mask, the globals."""
        rows = obs[:, :MAX_CANDIDATES * CANDIDATE_FEATURES].reshape(-1, MAX_CANDIDATES,
                                                                     CANDIDATE_FEATURES)
        glob = obs[:, MAX_CANDIDATES * CANDIDATE_FEATURES:]
        joined = torch.cat([rows, glob[:, None, :].expand(-1, MAX_CANDIDATES, -1)], dim=2)
        return joined, rows[:, :, 0] > 0.5, glob

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's and the critic's latents."""
        return self.forward_actor(obs), self.forward_critic(obs)

    def forward_actor(self, obs: torch.Tensor) -> torch.Tensor:
        """One logit per candidate row, (B, MAX_CANDIDATES); padding rows get MASKED_LOGIT.

        The network runs on the real rows only (on a 3 × 2 m track fewer than half).
        """
        joined, real, _ = self._rows(obs)
        logits = torch.full(real.shape, MASKED_LOGIT, dtype=obs.dtype, device=obs.device)
        return logits.index_put((real,), self.actor(joined[real]).squeeze(-1))

    def forward_critic(self, obs: torch.Tensor) -> torch.Tensor:
        """The rows' embeddings pooled (masked mean, masked max) beside the globals."""
        joined, real, glob = self._rows(obs)
        h = joined.new_zeros(*real.shape, HIDDEN).index_put((real,), self.critic(joined[real]))
        weight = real.to(h.dtype)[:, :, None]
        mean = h.sum(dim=1) / weight.sum(dim=1).clamp(min=1.0)
        peak = torch.where(real[:, :, None], h, torch.full_like(h, -1.0)).max(dim=1).values
        return torch.cat([mean, peak, glob], dim=1)


class CandidatePolicy(ActorCriticPolicy):
    """PPO's actor-critic over candidate scans: logits from :class:`CandidateScorer`, as they are."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["ortho_init"] = False  # torch's default init; the scorer's logits start near equal
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = CandidateScorer()

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()  # the scorer's latent already is one logit per candidate
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),
                                              **self.optimizer_kwargs)
