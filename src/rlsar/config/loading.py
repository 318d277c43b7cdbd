"""Reading settings from TOML: every key optional, every bad one named as ``section.key``."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, get_type_hints

from rlsar.config.checks import Span
from rlsar.config.sections import Settings, SimConfig
from rlsar.errors import ConfigError, shown
from rlsar.limits import MAX_SETTING

PACKAGED_CONFIGS = ("calibrated", "realistic")  # data/NAME.toml, given by name instead of a path


def load_settings(path: str | Path | None = None) -> Settings:
    """Read a TOML configuration file; ``None`` or ``"thesis"`` gives the thesis defaults.

    ``"calibrated"`` is the packaged simulator calibration (``data/calibrated.toml``,
    docs/calibration.md): the thesis defaults with a DoP bound the simulated
    read rate can reach and the region as the box of eq. 3.13. ``"realistic"``
    (``data/realistic.toml``) is the same for a frequency-hopping reader in
    the realistic simulator preset.

    Raises:
        ConfigError: the file is unreadable, or a key is unknown, mistyped or out of range.
    """
    if path is None or str(path) == "thesis":
        settings = Settings()
        settings.check()
        return settings
    if str(path) in PACKAGED_CONFIGS:
        path = Path(__file__).resolve().parent.parent / "data" / f"{path}.toml"
    path = Path(path)
    try:
        with path.open("rb") as fh:
            table = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except (ValueError, RecursionError):  # an integer of 4,300+ digits, arrays nested too deep
        raise ConfigError(f"{path}: not a usable configuration (a number too long to read or "
                          f"arrays nested too deep)") from None
    try:
        return settings_from_dict(table)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def settings_from_dict(table: dict[str, Any]) -> Settings:
    """Build validated :class:`Settings` from a parsed TOML table."""
    sections = {f.name: f for f in dataclasses.fields(Settings)}
    built: dict[str, Any] = {}
    for name, values in table.items():
        if name not in sections:
            raise ConfigError(f"unknown section [{name}] (known: {', '.join(sections)})")
        if not isinstance(values, dict):
            raise ConfigError(f"{name}: expected a [{name}] table")
        cls = sections[name].default_factory  # type: ignore[misc]
        built[name] = _section_from_dict(name, cls, values)
    settings = Settings(**built)
    settings.check()
    return settings


def settings_to_dict(settings: Settings) -> dict[str, dict[str, Any]]:
    """The settings as plain TOML-like tables (for metadata and records)."""
    return {
        f.name: {k: (list(v) if isinstance(v, tuple) else v)
                 for k, v in dataclasses.asdict(getattr(settings, f.name)).items()}
        for f in dataclasses.fields(settings)
    }


def _section_from_dict(section: str, cls: type, values: dict[str, Any]) -> Any:
    hints = get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{section}.{key}"
        if key not in known:
            raise ConfigError(f"unknown key {name} (known: {', '.join(sorted(known))})")
        kwargs[key] = _coerce(name, hints[key], value)
    if cls is SimConfig:  # a preset implies keys the file did not give
        kwargs = SimConfig.preset_defaults(kwargs)
    return cls(**kwargs)


def _coerce(name: str, hint: Any, value: Any) -> Any:
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true or false, got {shown(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected an integer, got {shown(value)}")
        _in_range(name, value)
        return value
    if hint is float:
        return _number(name, value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {shown(value)}")
        return value
    if hint == tuple[str, ...]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{name}: expected a list of strings, got {shown(value)}")
        return tuple(value)
    if hint == tuple[float, ...]:
        if not isinstance(value, list):
            raise ConfigError(f"{name}: expected a list of numbers, got {shown(value)}")
        return tuple(_number(name, v) for v in value)
    if hint == Span:
        if not isinstance(value, list) or len(value) != 2:
            raise ConfigError(f"{name}: expected [low, high], got {shown(value)}")
        return (_number(name, value[0]), _number(name, value[1]))
    raise ConfigError(f"{name}: unsupported setting type")  # pragma: no cover


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name}: expected a number, got {shown(value)}")
    _in_range(name, value)
    if not math.isfinite(value):
        raise ConfigError(f"{name}: must be finite, got {shown(value)}")
    return float(value)


def _in_range(name: str, value: int | float) -> None:
    """Refuse a number beyond :data:`~rlsar.limits.MAX_SETTING` (a 400-digit integer, 1e300)."""
    if (isinstance(value, int) or math.isfinite(value)) and not abs(value) <= MAX_SETTING:
        raise ConfigError(f"{name}: {shown(value)} is out of range (at most {MAX_SETTING:g} in size)")
