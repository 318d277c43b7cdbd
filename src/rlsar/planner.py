"""The Planner protocol beside the Scanner protocol: given what the session knows, where next?

Planners live in :mod:`rlsar.planning`; the session and the simulator need
only this interface and :mod:`rlsar.paths`, never a planner, so nothing below
``planning`` imports it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, Settings
from rlsar.sar.estimate import TagEstimate

MIN_SCAN_M = 0.5  # [m] scans shorter than this are penalised (thesis eq. 3.16)
PLANNER_NAMES = ("ppo", "greedy", "info", "lookahead", "random", "spiral", "hindsight",
                 "hindsight-distance", "oracle")  # the registry's
PLANNER_HELP = ("ppo (the shipped policy; ppo:POLICY.zip for another), greedy (or info), lookahead, "
                "random, spiral, hindsight (the bound on tags; simulation only), hindsight-distance "
                "(the shortest flight to the bound's tag count; simulation only), oracle (greedy on the "
                "true tag positions, an expert to imitate; simulation only)")


@dataclass(frozen=True)
class PlannerState:
    """What a planner may look at before each step (thesis §3.3).

    Attributes:
        estimates: every target's current estimate and confidence.
        antenna: current antenna (x, y) [m].
        distance_m: total distance travelled so far, τ_init included [m].
        step: planner steps taken so far (0 right after τ_init).
        settings: the session's settings (track bounds, convergence criteria).
        max_steps: planner steps the session allows after τ_init.
        path: every vertex the antenna has flown through, τ_init's start first
            and the current position last [m] (empty where not known).
    """

    estimates: tuple[TagEstimate, ...]
    antenna: tuple[float, float]
    distance_m: float
    step: int
    settings: Settings
    max_steps: int = DEFAULT_MAX_STEPS
    path: tuple[tuple[float, float], ...] = ()


class Planner(Protocol):
    """Chooses the next setpoint; the session scans the straight segment to it."""

    name: str

    def reset(self, settings: Settings, *, rng: np.random.Generator) -> None:
        """Prepare for a new session (bounds from ``settings.track``)."""

    def next_setpoint(self, state: PlannerState) -> tuple[float, float]:
        """The next antenna position (x, y) [m], inside the track bounds."""


@runtime_checkable
class SessionAwarePlanner(Protocol):
    """A planner that plans on the session itself; :meth:`rlsar.session.Session.run` attaches it.

    The hindsight bound needs a simulated session (``rlsar run`` refuses it);
    one that sets ``simulation_only = False`` (the lookahead planner) also flies a real track.
    """

    def attach(self, session: Any) -> None:
        """The session it plans for; refuses any but a simulated one."""
