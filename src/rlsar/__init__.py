"""rlsar: autonomous SAR localization of passive UHF RFID tags (RL-SAR thesis).

The names below load on first use, so that ``import rlsar.cli`` (``rlsar
--help``, the edge agent) does not pay for numba, pyarrow or the hologram.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {  # public name → the module that defines it
    "Settings": "rlsar.config", "load_settings": "rlsar.config", "RlsarError": "rlsar.errors",
    "Move": "rlsar.records", "ScanLog": "rlsar.records", "Scene": "rlsar.records",
    "Localizer": "rlsar.sar.localizer", "TagEstimate": "rlsar.sar.estimate",
}
__all__ = sorted(_LAZY)
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'rlsar' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value
