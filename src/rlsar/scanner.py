"""The one boundary between the loop and where reads come from: the Scanner (thesis Fig. 3-1).

:class:`Scanner` is all the session needs: the antenna's position and
``scan(trajectory) -> ScanLog``. The simulator, the hardware scanner (grbl and
a reader) and the edge client implement it. Two optional capabilities are
declared here so that callers test for them with ``isinstance`` instead of
guessing attribute names:

- :class:`LiveScanner`: a scan in progress can be read as it grows
  (the edge agent streams it to the server, and keeps it on a fault);
- :class:`TrainingScanner`: a simulated scanner the training environment
  drives, with a reader generator it may replace and tags it may silence.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from rlsar.records import Move, ScanLog


class Scanner(Protocol):
    """The whole device interface the closed loop needs."""

    @property
    def position(self) -> tuple[float, float]:
        """Current antenna (x, y) [m]."""

    def scan(self, trajectory: Sequence[Move]) -> ScanLog:
        """Fly the trajectory from the current position, reading where flagged."""


@runtime_checkable
class LiveScanner(Protocol):
    """A scanner whose scan in progress can be read while it runs."""

    def partial(self) -> ScanLog:
        """What the scan in progress (or the last one) has recorded so far."""


@runtime_checkable
class TrainingScanner(Protocol):
    """A simulated scanner as the training environment drives it.

    Attributes:
        rng: the generator of the reader's randomness; an environment reset
            that copies a kept session gives it a fresh one.
    """

    rng: np.random.Generator

    def stop_reporting(self, epcs: Iterable[str]) -> None:
        """Simulate no more reads of these tags (they are localized, their reads unused)."""
