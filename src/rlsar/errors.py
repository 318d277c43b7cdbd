"""One exception family, so the CLI can turn every expected failure into one line.

Each error's message is complete on its own: it names the file, row or key at
fault. The CLI prints ``rlsar: error: <message>`` and exits with status 2.
"""


class RlsarError(Exception):
    """Base of every error rlsar raises on purpose."""


class ConfigError(RlsarError):
    """A configuration file or key is missing, misspelt or out of range."""


class InputDataError(RlsarError):
    """A log, trajectory or scene file cannot be used as it is."""


class TrackError(RlsarError):
    """The track refused a move, raised an alarm or lost its link."""


class ReaderError(RlsarError):
    """The RFID reader failed, timed out or is not installed."""


class LinkError(RlsarError):
    """The edge-to-server link failed or timed out."""
