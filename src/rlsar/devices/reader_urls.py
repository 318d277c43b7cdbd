"""A reader from the URL the CLI takes: ``sim``, ``tmr://…`` (ThingMagic), ``llrp://…`` (Impinj)."""

from __future__ import annotations

from urllib.parse import urlparse

import numpy as np

from rlsar.config import Settings
from rlsar.devices.readers import Reader, SimReader
from rlsar.errors import ReaderError, optional_import
from rlsar.records import Scene


def open_reader(url: str, *, scene: Scene | None, settings: Settings,
                rng: np.random.Generator) -> Reader:
    """A reader from its URL: ``sim``, ``tmr:///dev/ttyACM0`` (ThingMagic), ``llrp://host[:port]``."""
    if url == "sim":
        if scene is None:
            raise ReaderError("--reader sim needs --scene (the tags it simulates)")
        return SimReader(scene, settings, rng=rng)
    parsed = urlparse(url)
    if parsed.scheme == "tmr":
        from rlsar.devices.thingmagic import ThingMagicReader

        if not (parsed.path or parsed.netloc):
            raise ReaderError(f"--reader {url}: no port; use tmr:///dev/ttyACM0 (a serial port) or "
                              f"tmr://HOST (a networked reader)")
        optional_import("mercury", "the ThingMagic reader")  # refused now, not at the first scan
        return ThingMagicReader(url, settings.reader)
    if parsed.scheme == "llrp":
        from rlsar.devices.llrp import LlrpReader

        try:
            host, port = parsed.hostname, parsed.port
        except ValueError:  # a port that is not a number
            host = port = None
        if not host:
            raise ReaderError(f"--reader {url}: not HOST[:PORT]; use llrp://192.168.1.20 or "
                              f"llrp://speedway-1.local:5084")
        optional_import("sllurp.llrp", "the LLRP reader (GPL-3.0)")
        return LlrpReader(host, port or 5084, settings.reader)
    raise ReaderError(f"unknown reader {url!r} (use sim, tmr:///dev/…, or llrp://host[:port])")
