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


QUOTE_CHARS = 60  # a value quoted in a message is cut to this many characters


def shown(value: object) -> str:
    """``value`` as a one-line message quotes it: a huge integer by its length, long text cut short."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**15:
        digits = int(abs(value).bit_length() * 0.30103) + 1  # no str(): it refuses 4,300+ digits
        return f"an integer of about {digits} digits"
    text = repr(value)
    return text if len(text) <= QUOTE_CHARS else f"{text[:QUOTE_CHARS - 3]}..."
