"""One exception family, so the CLI can turn every expected failure into one line.

Each error's message is complete on its own: it names the file, row or key at
fault. The CLI prints ``rlsar: error: <message>`` and exits with status 2.
"""

from __future__ import annotations

import importlib
from typing import Any


class RlsarError(Exception):
    """Base of every error rlsar raises on purpose."""


class ConfigError(RlsarError):
    """A configuration file or key is missing, misspelt or out of range."""


class InputDataError(RlsarError):
    """A log, trajectory or scene file cannot be used as it is."""


class TrackError(RlsarError):
    """The track refused a move, raised an alarm or lost its link."""


class ReaderError(RlsarError):
    """The RFID reader failed, timed out or is not installed."""


class LinkError(RlsarError):
    """The edge-to-server link failed or timed out."""


class DependencyNotInstalled(RlsarError):
    """An optional library is missing; the message gives the pip line of the extra that has it."""


EXTRAS = {  # module → the extra of pyproject.toml that installs it
    "numba": "server", "matplotlib": "server", "rerun": "server",
    "zmq": "edge", "serial": "edge",
    "gymnasium": "rl", "stable_baselines3": "rl", "torch": "rl",
    "ray": "ray", "psycopg": "postgres", "psycopg_pool": "postgres",
    "starlette": "web", "uvicorn": "web",
    "sllurp": "llrp", "mercury": "thingmagic", "pyrealsense2": "camera",
}


def optional_import(module: str, needed_for: str) -> Any:
    """Import ``module``, or raise :class:`DependencyNotInstalled` with its extra's pip line.

    The one way rlsar loads a library that an extra brings, so every missing
    one reads the same; :func:`missing_dependency` gives the same line for a
    plain ``import`` that failed.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise _not_installed(module, needed_for, exc) from None


def missing_dependency(exc: ImportError) -> DependencyNotInstalled | None:
    """The one-line error for an import of an extra's library that failed, or None."""
    name = (getattr(exc, "name", None) or "").split(".")[0]
    return _not_installed(name, "this command", exc) if name in EXTRAS else None


def _not_installed(module: str, needed_for: str, exc: ImportError) -> DependencyNotInstalled:
    extra = EXTRAS.get(module.split(".")[0], "all")
    return DependencyNotInstalled(f"{needed_for} needs the {extra} extra: pip install "
                                  f"'rlsar[{extra}]' ({exc})")


QUOTE_CHARS = 60  # a value quoted in a message is cut to this many characters


def shown(value: object) -> str:
    """``value`` as a one-line message quotes it: a huge integer by its length, long text cut short."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**15:
        digits = int(abs(value).bit_length() * 0.30103) + 1  # no str(): it refuses 4,300+ digits
        return f"an integer of about {digits} digits"
    text = repr(value)
    return text if len(text) <= QUOTE_CHARS else f"{text[:QUOTE_CHARS - 3]}..."
