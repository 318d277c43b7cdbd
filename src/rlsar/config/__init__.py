"""Settings with the thesis defaults, loaded from TOML and validated key by key.

Every key is optional; a missing key takes the value the thesis uses
(docs/config.md lists them). A misspelt key, a value of the wrong type or out
of range is a :class:`~rlsar.errors.ConfigError` naming ``section.key``.
"""

from rlsar.config.loading import PACKAGED_CONFIGS, load_settings, settings_from_dict, settings_to_dict
from rlsar.config.sections import (
    DEFAULT_MAX_STEPS,
    SPEED_OF_LIGHT,
    CameraConfig,
    ConvergenceConfig,
    EdgeConfig,
    GridConfig,
    RadioConfig,
    ReaderConfig,
    RegionConfig,
    SarConfig,
    Settings,
    SimConfig,
    SiteConfig,
)
from rlsar.config.track import BOUND_TOLERANCE_M, GRBL_MIN_FEED_MM_MIN, Span, TrackConfig
from rlsar.config.training import TrainConfig

__all__ = [
    "BOUND_TOLERANCE_M", "DEFAULT_MAX_STEPS", "GRBL_MIN_FEED_MM_MIN", "PACKAGED_CONFIGS",
    "SPEED_OF_LIGHT", "CameraConfig", "EdgeConfig",
    "ConvergenceConfig", "GridConfig", "RadioConfig", "ReaderConfig", "RegionConfig", "SarConfig",
    "Settings", "SimConfig", "SiteConfig", "Span", "TrackConfig", "TrainConfig", "load_settings",
    "settings_from_dict", "settings_to_dict",
]
