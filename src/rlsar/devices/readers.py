"""RFID readers behind one interface: ThingMagic (Mercury API), Impinj over LLRP, and `sim`.

A reader is started with a callback that receives :class:`~rlsar.records.Reads`
batches, already in rlsar units and phase convention (docs/formats.md), timestamped on the
host clock, and a fault callback that receives one line when the reader fails
in the background (a lost link, a vendor exception): the scan then stops. The
vendor libraries are optional extras imported where used: ``rlsar[thingmagic]``
(python-mercuryapi, :mod:`rlsar.devices.thingmagic`) and ``rlsar[llrp]``
(sllurp, GPL-3.0, :mod:`rlsar.devices.llrp`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rlsar.config import Settings
from rlsar.records import Reads, Scene

ReadsCallback = Callable[[Reads], None]
FaultCallback = Callable[[str], None]


class Reader(Protocol):
    """Anything that streams tag reads to a callback while started."""

    def start(self, on_reads: ReadsCallback, on_fault: FaultCallback | None = None) -> None:
        """Begin reading; both callbacks may be called from another thread."""

    def stop(self) -> None:
        """Stop reading (idempotent)."""

    def describe(self) -> list[str]:
        """What the reader says of itself (model, region, channels, power, antenna), a line each."""


@runtime_checkable
class PositionFedReader(Protocol):
    """A reader that must be told where the antenna is (the hardware-in-the-loop ``sim``)."""

    def observe(self, t: float, x: float, y: float) -> None:
        """A feedback row of the track: time [s] and antenna (x, y) [m]."""


def epc_text(epc: Any) -> str:
    """An EPC as upper-case hex, from the bytes or text a vendor library gives."""
    if isinstance(epc, bytes | bytearray):
        text = epc.decode("ascii", "replace")
        if all(c in "0123456789abcdefABCDEF" for c in text):
            return text.upper()
        return epc.hex().upper()
    return str(epc).upper()


class SimReader:
    """The simulator's reader driven by the real track's position feed (hardware in the loop).

    The hardware scanner passes every feedback row to :meth:`observe`; the
    reads between two rows are simulated along the straight line joining
    them, on the host clock, and delivered to the callback.
    """

    def __init__(self, scene: Scene, settings: Settings, *, rng: np.random.Generator) -> None:
        from rlsar.sim.scanner import SimScanner

        self._scene = scene
        self._settings = settings
        self._sim = SimScanner(scene, settings, rng=rng)
        self._last: tuple[float, float, float] | None = None
        self._on_reads: ReadsCallback | None = None
        self._lock = threading.Lock()

    def start(self, on_reads: ReadsCallback, on_fault: FaultCallback | None = None) -> None:
        """Begin delivering reads (a simulated reader does not fail)."""
        self._on_reads = on_reads
        self._last = None

    def observe(self, t: float, x: float, y: float) -> None:
        """A feedback row of the real track: simulate the reads since the last one."""
        with self._lock:
            last, self._last = self._last, (t, x, y)
            if last is None or self._on_reads is None or t <= last[0]:
                return
            reads = self._sim.reads_on_path(np.array([last[0], t]),
                                            np.array([[last[1], last[2]], [x, y]]))
        if len(reads):
            self._on_reads(reads)

    def stop(self) -> None:
        """Stop delivering reads."""
        self._on_reads = None

    def describe(self) -> list[str]:
        """The simulated reader's model, channels and phase convention."""
        sim, radio = self._settings.sim, self._settings.radio
        channels = "50 FCC channels, hopping" if sim.hopping else f"{radio.frequency_hz / 1e6:g} MHz"
        return [f"model: simulated reader, preset {sim.preset}, {len(self._scene.tags)} tags",
                f"channels: {channels}", f"phase range: {radio.phase_range}",
                f"read rate: {sim.read_rate_hz:g} reads/s"]
