"""A ThingMagic M6e (or any Mercury API reader) through python-mercuryapi (thesis §4.1).

The API as python-mercuryapi 0.5 has it: ``Reader(uri)``, ``set_region``,
``set_hop_table`` (kHz; one entry fixes the channel), ``set_read_plan``,
``enable_exception_handler`` (before ``start_reading``; called with the
error's text from the library's own thread), ``start_reading(callback)``.
"""

from __future__ import annotations

import math
from typing import Any

from rlsar.config import ReaderConfig
from rlsar.devices.readers import FaultCallback, ReadsCallback, epc_text
from rlsar.errors import ReaderError, optional_import
from rlsar.records import Reads

DEFAULT_CHANNEL_KHZ = 915250  # the thesis' fixed carrier


class ThingMagicReader:
    """A ThingMagic reader; phases 0–180° become 0–π in rlsar's convention (docs/formats.md).

    Args:
        uri: Mercury URI, e.g. ``tmr:///dev/ttyACM0``.
        config: ``[reader]``: channels (one entry fixes the frequency) and phase sign.
        region: Mercury region name.
        read_power_cdbm: transmit power [centi-dBm].
        antenna: antenna port.
    """

    def __init__(self, uri: str, config: ReaderConfig | None = None, *, region: str = "NA2",
                 read_power_cdbm: int = 3000, antenna: int = 1) -> None:
        config = config or ReaderConfig()
        self.uri = uri
        self.hop_table_khz = [int(k) for k in config.channels_khz] or [DEFAULT_CHANNEL_KHZ]
        self.phase_sign = config.phase_sign
        self.region = region
        self.read_power_cdbm = read_power_cdbm
        self.antenna = antenna
        self._reader: Any = None
        self._on_reads: ReadsCallback | None = None
        self._on_fault: FaultCallback | None = None

    def start(self, on_reads: ReadsCallback, on_fault: FaultCallback | None = None) -> None:
        """Connect, register the exception handler, and start asynchronous reading."""
        mercury = optional_import("mercury", "the ThingMagic reader")
        self._on_reads, self._on_fault = on_reads, on_fault
        try:
            self._reader = mercury.Reader(self.uri)
            self._reader.set_region(self.region)
            self._reader.set_hop_table(self.hop_table_khz)
            self._reader.set_read_plan([self.antenna], "GEN2", read_power=self.read_power_cdbm)
            self._reader.enable_exception_handler(self._on_exception)
            self._reader.start_reading(self._on_tag)
        except Exception as exc:
            raise ReaderError(f"ThingMagic reader {self.uri}: {exc}") from None

    def convert(self, tag: Any) -> Reads:
        """One Mercury tag read in rlsar units: degrees 0–180 → rad, kHz → Hz."""
        phase = math.radians(float(tag.phase)) * self.phase_sign
        return Reads.from_columns([float(tag.timestamp)], [epc_text(tag.epc)], [float(tag.rssi)],
                                  [phase % math.pi], [float(tag.frequency) * 1e3],
                                  [int(getattr(tag, "antenna", self.antenna))])

    def _on_tag(self, tag: Any) -> None:
        if self._on_reads is None:
            return
        try:
            reads = self.convert(tag)
        except Exception as exc:  # on the library's thread: a fault, never a silent loss
            self._fault(f"a read could not be converted ({type(exc).__name__}: {exc})")
            return
        self._on_reads(reads)

    def _on_exception(self, message: Any) -> None:
        self._fault(str(message))

    def _fault(self, message: str) -> None:
        if self._on_fault is not None:
            self._on_fault(f"ThingMagic reader {self.uri}: {message}")

    def describe(self) -> list[str]:
        """Model, region, hop table, power and antenna as the reader reports them."""
        r = self._reader
        if r is None:
            return []
        lines = []
        for label, call in (("model", "get_model"), ("region", "get_region"),
                            ("hop table [kHz]", "get_hop_table"), ("antennas", "get_antennas"),
                            ("read powers [cdBm]", "get_read_powers")):
            try:
                lines.append(f"{label}: {getattr(r, call)()}")
            except Exception as exc:
                lines.append(f"{label}: unavailable ({exc})")
        return lines

    def stop(self) -> None:
        """Stop reading."""
        if self._reader is not None:
            try:
                self._reader.stop_reading()
            except Exception:
                pass
            self._reader = None
        self._on_reads = self._on_fault = None
