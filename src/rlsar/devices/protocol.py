"""The edge link's messages, checked before the edge acts on any of them (thesis §4.1).

A message is one JSON object with the protocol version ``v`` and a ``type``.
Anything a peer sends is checked here first: the frame layout, the size, the
JSON, the version, and for a ``scan`` every move's keys, types, finiteness,
speed and bounds. A bad message gets an error reply; it never reaches the
track. Keys a later protocol may add are ignored, as the file formats allow.
"""

from __future__ import annotations

import json
from typing import Any

from rlsar.config.track import GRBL_MIN_FEED_MM_MIN
from rlsar.records import Move
from rlsar.records.files import is_finite_number
from rlsar.records.trajectory import DEFAULT_SPEED_MM_MIN

PROTOCOL_VERSION = 2  # 2: the server renews a lease on every scan (rlsar.devices.lease)
MAX_MESSAGE_BYTES = 1 << 20  # [B] larger messages are answered with an error, unparsed
MAX_SOCKET_BYTES = 16 * MAX_MESSAGE_BYTES  # [B] larger still: the socket drops them unread
MAX_DEPTH = 16  # nesting of arrays and objects in one message (a scan needs 3)
MAX_NUMBER_CHARS = 32  # characters of one number literal (a float's repr needs at most 24)
MAX_MOVES = 1000  # moves in one scan request
MAX_SPEED_MM_MIN = 60_000.0  # [mm/min] 1 m/s: no belt track scans faster
BOUND_TOLERANCE_M = 1e-9  # [m] rounding allowance at the track ends


class ProtocolError(ValueError):
    """A message the edge will not act on; its text is the error reply."""


def split_frames(frames: list[bytes]) -> tuple[list[bytes], dict[str, Any]]:
    """(envelope, message) of a ROUTER frame list: a DEALER's [id, body] or a REQ's [id, b"", body].

    Raises:
        ProtocolError: for any other layout, an oversized body, or a body that
            is not a JSON object of this protocol version.
    """
    if len(frames) == 2 or (len(frames) == 3 and frames[1] == b""):
        envelope, body = frames[:-1], frames[-1]
    else:
        raise ProtocolError(f"expected one message frame, got {max(0, len(frames) - 1)}")
    if len(body) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(body)} bytes is over {MAX_MESSAGE_BYTES}")
    check_shape(body)
    try:
        msg = json.loads(body)
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise ProtocolError("not JSON") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a message is a JSON object with v and type")
    if msg.get("v") != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol {msg.get('v')!r} != {PROTOCOL_VERSION}")
    if not isinstance(msg.get("type"), str):
        raise ProtocolError("type must be a string")
    return envelope, msg


def check_shape(body: bytes) -> None:
    """Refuse, before parsing, a body nested too deep or with a number literal too long.

    The limits are ``MAX_DEPTH`` and ``MAX_NUMBER_CHARS``: past them a parser
    would recurse out of its stack or build a huge integer.

    Raises:
        ProtocolError: naming the limit.
    """
    depth = run = 0
    in_string = escaped = False
    for byte in body:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # closing quote
                in_string = False
            continue
        if byte in _NUMBER_BYTES:
            run += 1
            if run > MAX_NUMBER_CHARS:
                raise ProtocolError(f"a number longer than {MAX_NUMBER_CHARS} characters")
            continue
        run = 0
        if byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):  # [ {
            depth += 1
            if depth > MAX_DEPTH:
                raise ProtocolError(f"nested deeper than {MAX_DEPTH} levels")
        elif byte in (0x5D, 0x7D):  # ] }
            depth -= 1


_NUMBER_BYTES = frozenset(b"0123456789+-.eE")


def _coordinate(value: Any, key: str, where: str, span: tuple[float, float] | None) -> float:
    if not is_finite_number(value):
        raise ProtocolError(f"{where}: {key} must be a finite number, got {value!r}")
    v = float(value)
    if span is not None and not span[0] - BOUND_TOLERANCE_M <= v <= span[1] + BOUND_TOLERANCE_M:
        raise ProtocolError(f"{where}: {key} {v} m is outside the track's {key} {list(span)}")
    return v


def parse_trajectory(value: Any, bounds: dict[str, Any]) -> list[Move]:
    """The moves of a ``scan`` request, each checked (eq. 3.1).

    ``bounds``: the track's x, y spans and its ``min_speed_mm_min`` (grbl's
    1 mm/min when absent).

    Raises:
        ProtocolError: naming the first bad move and key.
    """
    if not isinstance(value, list) or not value:
        raise ProtocolError("trajectory must be a non-empty list of moves")
    if len(value) > MAX_MOVES:
        raise ProtocolError(f"trajectory of {len(value)} moves is over {MAX_MOVES}")
    spans = {k: tuple(bounds[k]) if k in bounds else None for k in ("x", "y")}
    low = float(bounds.get("min_speed_mm_min", GRBL_MIN_FEED_MM_MIN))
    moves = []
    for i, item in enumerate(value):
        where = f"move {i + 1}"
        if not isinstance(item, dict):
            raise ProtocolError(f"{where}: expected an object with x and y")
        x = _coordinate(item.get("x"), "x", where, spans["x"])
        y = _coordinate(item.get("y"), "y", where, spans["y"])
        speed = item.get("speed_mm_min", DEFAULT_SPEED_MM_MIN)
        if not is_finite_number(speed) or not low <= float(speed) <= MAX_SPEED_MM_MIN:
            raise ProtocolError(f"{where}: speed_mm_min must be in [{low:g}, {MAX_SPEED_MM_MIN:g}] "
                                f"mm/min (track.min_speed_mm_min = {low:g}), got {speed!r}")
        read = item.get("read", True)
        if not isinstance(read, bool):
            raise ProtocolError(f"{where}: read must be true or false, got {read!r}")
        moves.append(Move(x, y, float(speed), read))
    return moves


def error_text(exc: BaseException) -> str:
    """One line for an error reply."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, ProtocolError) else f"{type(exc).__name__}: {text}"


__all__ = ["MAX_MESSAGE_BYTES", "MAX_SOCKET_BYTES", "PROTOCOL_VERSION", "ProtocolError",
           "check_shape", "error_text", "parse_trajectory", "split_frames"]
