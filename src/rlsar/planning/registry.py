"""Planners by name, for the CLI, the evaluation and the twin."""

from __future__ import annotations

from collections.abc import Callable

from rlsar.errors import ConfigError
from rlsar.planning.base import Planner
from rlsar.planning.baselines import RandomPlanner, SpiralPlanner
from rlsar.planning.greedy import GreedyPlanner

_FACTORIES: dict[str, Callable[[], Planner]] = {
    "random": RandomPlanner,
    "spiral": SpiralPlanner,
    "greedy": GreedyPlanner,
    "info": GreedyPlanner,
}


def planner_names() -> list[str]:
    """Every planner name that :func:`make_planner` accepts."""
    return sorted(_FACTORIES)


def make_planner(name: str) -> Planner:
    """A new planner of the given name.

    Raises:
        ConfigError: the name is unknown (the message lists the known ones).
    """
    factory = _FACTORIES.get(name)
    if factory is None:
        raise ConfigError(f"unknown planner {name!r} (known: {', '.join(planner_names())})")
    return factory()
