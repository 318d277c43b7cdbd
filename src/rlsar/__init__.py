"""rlsar: autonomous SAR localization of passive UHF RFID tags (RL-SAR thesis)."""

from rlsar.config import Settings, load_settings
from rlsar.errors import RlsarError
from rlsar.records import Move, ScanLog, Scene
from rlsar.sar.localizer import Localizer, TagEstimate

__all__ = [
    "Localizer", "Move", "RlsarError", "ScanLog", "Scene", "Settings", "TagEstimate",
    "load_settings",
]
__version__ = "0.1.0"
