"""Planners by name, for the CLI, the evaluation and the twin."""

from __future__ import annotations

from collections.abc import Callable

from rlsar.errors import ConfigError
from rlsar.planner import Planner
from rlsar.planning.baselines import RandomPlanner, SpiralPlanner
from rlsar.planning.greedy import GreedyPlanner

_FACTORIES: dict[str, Callable[[], Planner]] = {
    "random": RandomPlanner,
    "spiral": SpiralPlanner,
    "greedy": GreedyPlanner,
    "info": GreedyPlanner,
}


def _ppo(path: str | None = None) -> Planner:
    from rlsar.planning.ppo import PPOPlanner

    return PPOPlanner(path)


def _hindsight() -> Planner:
    from rlsar.planning.hindsight import HindsightPlanner

    return HindsightPlanner(make_planner)


def _distance_bound() -> Planner:
    from rlsar.planning.hindsight import HindsightPlanner

    return HindsightPlanner(make_planner, objective="distance")


def _oracle() -> Planner:
    from rlsar.planning.oracle import OraclePlanner

    return OraclePlanner()


def _lookahead() -> Planner:
    from rlsar.planning.lookahead import LookaheadPlanner

    return LookaheadPlanner()


_FACTORIES["ppo"] = _ppo
_FACTORIES["hindsight"] = _hindsight
_FACTORIES["hindsight-distance"] = _distance_bound
_FACTORIES["lookahead"] = _lookahead
_FACTORIES["oracle"] = _oracle


def planner_names() -> list[str]:
    """Every planner name that :func:`make_planner` accepts (and ``ppo:PATH`` for a trained policy)."""
    return sorted(_FACTORIES)


def make_planner(name: str) -> Planner:
    """A new planner of the given name.

    Raises:
        ConfigError: the name is unknown (the message lists the known ones).
    """
    if name.startswith("ppo:"):
        return _ppo(name[4:])
    factory = _FACTORIES.get(name)
    if factory is None:
        raise ConfigError(f"unknown planner {name!r} (known: {', '.join(planner_names())})")
    return factory()
