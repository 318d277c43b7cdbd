"""Reading settings from TOML: every key optional, every bad one named as ``section.key``."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_type_hints

from rlsar.config.checks import Span
from rlsar.config.sections import Settings, SimConfig
from rlsar.errors import ConfigError, shown
from rlsar.limits import MAX_SETTING

PACKAGED_CONFIGS = ("calibrated", "realistic", "rough")  # data/NAME.toml, given by name instead of a path


DEFAULT_CONFIG = "calibrated"  # what a command uses without --config, and what a file builds on
BUILT_IN_CONFIGS = ("thesis", *PACKAGED_CONFIGS)
DATA = Path(__file__).resolve().parent.parent / "data"


@dataclass(frozen=True)
class Layer:
    """One configuration in a chain: where it came from and its parsed tables."""

    source: str  # a built-in name or the file's path
    table: dict[str, Any]


def load_settings(path: str | Path | None = None, *, base: str = DEFAULT_CONFIG) -> Settings:
    """The settings of a configuration: a built-in name or a TOML file, over what it extends.

    ``None`` or ``"thesis"`` gives the thesis defaults. ``"calibrated"`` is the
    packaged simulator calibration (``data/calibrated.toml``, docs/calibration.md):
    the thesis defaults with a DoP bound the simulated read rate can reach and
    the region as the box of eq. 3.13; ``"realistic"`` the same for a
    frequency-hopping reader in the realistic simulator preset. A file names
    what it builds on with a top-level ``extends`` (a built-in name or a path,
    relative to the file); a file that names nothing builds on ``base``, the
    configuration its command uses without ``--config`` (:data:`DEFAULT_CONFIG`
    for every command but ``localize``, whose default is ``thesis``).

    Raises:
        ConfigError: a file is missing or unreadable, a key is unknown, mistyped or
            out of range, or the chain of ``extends`` loops.
    """
    return settings_with_sources(path, base=base)[0]


def settings_with_sources(path: str | Path | None = None, *,
                          base: str = DEFAULT_CONFIG) -> tuple[Settings, dict[str, str]]:
    """The settings and, for every ``section.key`` a layer set, the layer that set it last."""
    settings, sources = Settings(), {}
    layers = config_layers(path, base=base) if path is not None else []
    for layer in layers:
        try:
            settings = _apply(settings, layer.table)
        except ConfigError as exc:
            raise ConfigError(f"{layer.source}: {exc}") from None
        sources.update({f"{name}.{key}": layer.source
                        for name, values in layer.table.items() for key in values})
        given = layer.table.get("sim", {})
        implied = SimConfig.preset_defaults({"preset": given.get("preset")}).keys() - {"preset"}
        sources.update({f"sim.{key}": f"{layer.source} (its preset)" for key in implied
                        if key not in given})
    try:
        settings.check()
    except ConfigError as exc:  # named by the layer that set the key the message starts with
        if not layers:
            raise
        key = re.match(r"[a-z_]+\.[a-z_]+", str(exc))
        where = sources.get(key.group(0), layers[-1].source) if key else layers[-1].source
        raise ConfigError(f"{where}: {exc}") from None
    return settings, sources


def config_layers(name_or_path: str | Path, *, base: str = DEFAULT_CONFIG) -> list[Layer]:
    """The configurations from the bottom of the ``extends`` chain up to this one (thesis excluded)."""
    chain: list[Layer] = []
    seen: list[str] = []
    current: str | Path = name_or_path
    relative_to = Path.cwd()
    while str(current) != "thesis":
        path, default_base = _locate(current, relative_to, base)
        key = str(path.resolve())
        if key in seen:
            raise ConfigError(f"{path}: extends itself ({' -> '.join([*seen, key])})")
        seen.append(key)
        table = _read_toml(path)
        parent = table.pop("extends", default_base)
        if not isinstance(parent, str) or not parent:
            raise ConfigError(f"{path}: extends must name a configuration (a built-in name: "
                              f"{', '.join(BUILT_IN_CONFIGS)}, or a file), got {shown(parent)}")
        source = str(current) if str(current) in PACKAGED_CONFIGS else str(path)
        chain.append(Layer(source, table))
        current, relative_to = parent, path.parent
    return chain[::-1]


def _locate(name: str | Path, relative_to: Path, base: str) -> tuple[Path, str]:
    """A configuration's file and the base it takes when it names none."""
    if str(name) in PACKAGED_CONFIGS:
        return DATA / f"{name}.toml", "thesis"
    path = Path(name)
    if not path.is_absolute():
        path = relative_to / path
    if not path.exists():
        raise ConfigError(f"{name}: configuration file not found (built-in configurations: "
                          f"{', '.join(BUILT_IN_CONFIGS)})")
    return path, base


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except (ValueError, RecursionError):  # an integer of 4,300+ digits, arrays nested too deep
        raise ConfigError(f"{path}: not a usable configuration (a number too long to read or "
                          f"arrays nested too deep)") from None


def settings_from_dict(table: dict[str, Any]) -> Settings:
    """Build validated :class:`Settings` from a parsed TOML table over the thesis defaults."""
    settings = _apply(Settings(), table)
    settings.check()
    return settings


def _apply(base: Settings, table: dict[str, Any]) -> Settings:
    """``base`` with the keys of ``table`` set (unchecked: a chain is checked once, at its top)."""
    sections = {f.name for f in dataclasses.fields(Settings)}
    built: dict[str, Any] = {}
    for name, values in table.items():
        if name not in sections:
            raise ConfigError(f"unknown section [{name}] (known: {', '.join(sorted(sections))})")
        if not isinstance(values, dict):
            raise ConfigError(f"{name}: expected a [{name}] table")
        built[name] = _section_from_dict(name, getattr(base, name), values)
    return dataclasses.replace(base, **built)


def settings_to_dict(settings: Settings) -> dict[str, dict[str, Any]]:
    """The settings as plain TOML-like tables (for metadata and records)."""
    return {
        f.name: {k: (list(v) if isinstance(v, tuple) else v)
                 for k, v in dataclasses.asdict(getattr(settings, f.name)).items()}
        for f in dataclasses.fields(settings)
    }


def toml_value(value: object) -> str:
    """One setting's value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple | list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def settings_to_toml(settings: Settings, comments: tuple[str, ...] = ()) -> str:
    """Every setting as a TOML file that reproduces them whatever it builds on, comments first."""
    lines = [f"# {c}" for c in comments]
    for section, values in settings_to_dict(settings).items():
        lines += ["", f"[{section}]", *(f"{k} = {toml_value(v)}" for k, v in values.items())]
    return "\n".join(lines).lstrip("\n") + "\n"


def _section_from_dict(section: str, base: Any, values: dict[str, Any]) -> Any:
    cls = type(base)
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
    return dataclasses.replace(base, **kwargs)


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


UNBOUNDED_KEYS = frozenset({"sar.read_range_m"})  # where inf means "no limit" (their default)


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name}: expected a number, got {shown(value)}")
    _in_range(name, value)
    if not math.isfinite(value) and not (name in UNBOUNDED_KEYS and value == math.inf):
        raise ConfigError(f"{name}: must be finite, got {shown(value)}")
    return float(value)


def _in_range(name: str, value: int | float) -> None:
    """Refuse a number beyond :data:`~rlsar.limits.MAX_SETTING` (a 400-digit integer, 1e300)."""
    if (isinstance(value, int) or math.isfinite(value)) and not abs(value) <= MAX_SETTING:
        raise ConfigError(f"{name}: {shown(value)} is out of range (at most {MAX_SETTING:g} in size)")
