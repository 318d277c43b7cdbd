"""A reader from the URL the CLI takes: ``sim``, ``tmr://…`` (ThingMagic), ``llrp://…`` (Impinj)."""

from __future__ import annotations

from urllib.parse import urlparse

import numpy as np

from rlsar.config import Settings
from rlsar.devices.readers import Reader, SimReader
from rlsar.errors import ReaderError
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

        return ThingMagicReader(url, settings.reader)
    if parsed.scheme == "llrp":
        from rlsar.devices.llrp import LlrpReader

        return LlrpReader(parsed.hostname or "localhost", parsed.port or 5084, settings.reader)
    raise ReaderError(f"unknown reader {url!r} (use sim, tmr:///dev/…, or llrp://host[:port])")
