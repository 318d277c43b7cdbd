"""The session listener that writes every scan to the inventory, and keeps what it could not."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rlsar.errors import InputDataError
from rlsar.inventory.store import Inventory

if TYPE_CHECKING:  # the inventory commands load neither the localizer nor the session
    from rlsar.sar.estimate import TagEstimate
    from rlsar.session import StepEvent

FLUSH_WAIT_S = 10.0  # [s] how long the run's end waits for a lost server to come back
MAX_PENDING_ESTIMATES = 2_000_000  # tag estimates kept in memory while the inventory is away (~0.5 GB)


class InventoryRecorder:
    """A session listener that writes every scan to the inventory as it arrives.

    A write that fails (the server restarting, another writer holding the lock
    past ``LOCK_WAIT_S``) does not end the session, and its scan is not lost:
    it waits in :attr:`pending`, in order, and goes in with the next scan that
    can be written, at its own time. ``error`` is the one-line reason while
    any scan waits; the session's own result is unaffected. Memory is bounded:
    past ``MAX_PENDING_ESTIMATES`` waiting estimates the oldest waiting scans
    are given up (counted in :attr:`dropped`); the latest scan always waits,
    and with it every tag's newest estimate, so no placement is lost.
    """

    def __init__(self, inventory: Inventory, run_id: int) -> None:
        self.inventory = inventory
        self.run_id = run_id
        self.error: str | None = None
        self.pending: list[tuple[int, tuple[TagEstimate, ...], float]] = []
        self.dropped = 0  # waiting scans given up to bound the memory

    def __call__(self, event: StepEvent) -> None:
        """Store the scan's estimates (and every scan still waiting before it)."""
        self.pending.append((event.step, tuple(event.estimates), time.time()))
        waiting = sum(len(p[1]) for p in self.pending)
        while len(self.pending) > 1 and waiting > MAX_PENDING_ESTIMATES:
            waiting -= len(self.pending.pop(0)[1])
            self.dropped += 1
        self.flush()

    def flush(self, wait_s: float = 0.0) -> bool:
        """Write the waiting scans, trying again for up to ``wait_s``; whether all went in."""
        deadline = time.monotonic() + wait_s
        while self.pending:
            step, estimates, t = self.pending[0]
            try:
                self.inventory.record(self.run_id, step, estimates, t=t)
            except InputDataError as exc:
                self.error = str(exc)
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.5)
                continue
            self.pending.pop(0)
        self.error = None
        return True
