"""The small value checks every settings section uses, each naming its key."""

from __future__ import annotations

from rlsar.errors import ConfigError

Span = tuple[float, float]


def _span(lo: float, hi: float) -> Span:
    return (float(lo), float(hi))


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{name}: must be positive, got {value}")


def _increasing(name: str, span: Span) -> None:
    if not span[1] > span[0]:
        raise ConfigError(f"{name}: upper bound {span[1]} must exceed lower bound {span[0]}")


def _choice(name: str, value: str, options: tuple[str, ...]) -> None:
    if value not in options:
        raise ConfigError(f"{name}: must be one of {', '.join(options)}, got {value!r}")
