"""Atomic file writes, JSON files and the value checks every record reader shares."""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rlsar.errors import InputDataError, shown


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` and move it into place on success.

    Nothing is half-written: on an error the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():
        yield from _through_special(path)
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        os.close(fd)
        tmp = Path(tmp_name)
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except OSError as exc:  # a full disk, a read-only folder: one line, the old file as it was
        raise InputDataError(f"{path}: cannot write it ({write_failure(exc)})") from None
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()


def write_failure(exc: OSError) -> str:
    """Why a write failed, as a person would say it."""
    import errno

    reasons = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "over the disk quota",
               errno.EROFS: "a read-only file system", errno.EACCES: "permission denied",
               errno.EPERM: "permission denied"}
    return reasons.get(exc.errno, exc.strerror or type(exc).__name__)


def _through_special(path: Path) -> Iterator[Path]:
    """A device or a pipe (``/dev/null``, a FIFO) is written into, never replaced.

    ``os.replace`` onto ``/dev/null`` as root would swap the device for a
    regular file, breaking every program on the machine that writes to it.
    """
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(path, "wb") as out:
            out.write(tmp.read_bytes())
    finally:
        tmp.unlink(missing_ok=True)


def write_json(data: Any, path: str | Path, *, indent: int | None = 2) -> None:
    """Write JSON atomically; ``-`` writes to standard output; ``indent=None``: one line."""
    text = json.dumps(data, indent=indent, allow_nan=False) + "\n"
    if str(path) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def load_json(path: Path, what: str) -> Any:
    """Parse a JSON file; a missing, unreadable or invalid file is one :class:`InputDataError`."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputDataError(f"{path}: {what} file not found") from None
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read {what} ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputDataError(f"{path}: not valid JSON ({exc})") from None
    except (ValueError, RecursionError):  # an integer of 4,300+ digits, arrays nested too deep
        raise InputDataError(f"{path}: not a usable {what} file (a number too long to read or "
                             f"lists nested too deep)") from None


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` is an int or float (not a bool) with a finite value within float range."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:  # an int beyond float range (a 400-digit integer)
        return False


def finite_or_none(value: float, digits: int | None = None) -> float | None:
    """``value`` (rounded to ``digits`` if given), or ``None`` for NaN and ±∞ (JSON's null)."""
    if not math.isfinite(value):
        return None
    return float(value) if digits is None else round(float(value), digits)


def finite_number(path: Path, where: str, key: str, value: Any,
                  max_abs_m: float | None = None) -> float:
    """``value`` as a float, or an :class:`InputDataError` naming file, place and key.

    ``max_abs_m``: for a coordinate, the largest magnitude that makes sense
    (:data:`rlsar.limits.MAX_COORDINATE_M`); beyond it the value is refused too.
    """
    if not is_finite_number(value):
        raise InputDataError(f"{path}: {where}: {key} must be a finite number, got {shown(value)}")
    if max_abs_m is not None and abs(float(value)) > max_abs_m:
        raise InputDataError(f"{path}: {where}: {key} = {float(value):g} m is beyond "
                             f"±{max_abs_m:g} m")
    return float(value)
