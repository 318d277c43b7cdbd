"""The small value checks every settings section uses, each naming its key."""

from __future__ import annotations

from rlsar.errors import ConfigError
from rlsar.limits import MAX_COORDINATE_M

Span = tuple[float, float]


def _span(lo: float, hi: float) -> Span:
    return (float(lo), float(hi))


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{name}: must be positive, got {value}")


def _fraction(name: str, value: float) -> None:
    if not 0 <= value < 1:
        raise ConfigError(f"{name}: must be in [0, 1), got {value}")


def _increasing(name: str, span: Span) -> None:
    if not span[1] > span[0]:
        raise ConfigError(f"{name}: upper bound {span[1]} must exceed lower bound {span[0]}")


def _choice(name: str, value: str, options: tuple[str, ...]) -> None:
    if value not in options:
        raise ConfigError(f"{name}: must be one of {', '.join(options)}, got {value!r}")


def _coordinate(name: str, *values: float) -> None:
    """Refuse a position, bound or height no store can have (beyond ±MAX_COORDINATE_M)."""
    for value in values:
        if not abs(value) <= MAX_COORDINATE_M:
            raise ConfigError(f"{name}: {value:g} m is beyond ±{MAX_COORDINATE_M:g} m; positions "
                              f"and bounds are metres on the store floor")
