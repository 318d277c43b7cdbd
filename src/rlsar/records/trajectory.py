"""Basic movements of thesis eq. 3.1, their ``trajectory.json`` file and path lengths."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.errors import InputDataError
from rlsar.records.files import finite_number, load_json, write_json

DEFAULT_SPEED_MM_MIN = 1000.0  # [mm/min] a move's speed when the file gives none


@dataclass(frozen=True)
class Move:
    """One basic movement of thesis eq. 3.1: go to (x, y) [m] at speed, reading or not."""

    x: float
    y: float
    speed_mm_min: float = DEFAULT_SPEED_MM_MIN
    read: bool = True


Trajectory = list[Move]


def path_length_m(xy: Any) -> float:
    """Length [m] of the polyline through the (x, y) points of ``xy``, shape (n, 2)."""
    points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(points) < 2:
        return 0.0
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a ``trajectory.json`` list of basic movements (thesis eq. 3.1)."""
    path = Path(path)
    data = load_json(path, "trajectory")
    if not isinstance(data, list):
        raise InputDataError(f"{path}: a trajectory is a JSON list of moves")
    moves: Trajectory = []
    for i, item in enumerate(data):
        where = f"move {i + 1}"
        if not isinstance(item, dict):
            raise InputDataError(f"{path}: {where}: expected an object with x and y")
        for key in ("x", "y"):
            if key not in item:
                raise InputDataError(f"{path}: {where}: missing key {key}")
        speed = finite_number(path, where, "speed_mm_min",
                              item.get("speed_mm_min", DEFAULT_SPEED_MM_MIN))
        if speed <= 0:
            raise InputDataError(f"{path}: {where}: speed_mm_min must be positive, got {speed}")
        read = item.get("read", True)
        if not isinstance(read, bool):
            raise InputDataError(f"{path}: {where}: read must be true or false, got {read!r}")
        moves.append(Move(finite_number(path, where, "x", item["x"]),
                          finite_number(path, where, "y", item["y"]), speed, read))
    return moves


def trajectory_to_list(moves: Sequence[Move]) -> list[dict[str, Any]]:
    """Moves as the JSON objects of ``trajectory.json``."""
    return [{"x": m.x, "y": m.y, "speed_mm_min": m.speed_mm_min, "read": m.read} for m in moves]


def write_trajectory(moves: Sequence[Move], path: str | Path) -> None:
    """Write ``trajectory.json``, atomically."""
    write_json(trajectory_to_list(moves), path)
