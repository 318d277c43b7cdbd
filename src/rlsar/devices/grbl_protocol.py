"""grbl 1.1's words on the line: error and alarm meanings, states, status reports, the port.

Kept apart from the driver (:mod:`rlsar.devices.grbl`) so that the driver
holds only the session logic; everything here is grbl 1.1's own protocol.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from urllib.parse import parse_qs, urlparse

from rlsar.errors import TrackError, optional_import

GRBL_ERRORS = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "numeric value format is not valid or missing an expected value",
    3: "grbl '$' system command was not recognized or supported",
    9: "G-code locked out during alarm or jog state",
    15: "jog target exceeds machine travel",
    20: "unsupported or invalid g-code command found in block",
    22: "feed rate has not yet been set or is undefined",
    33: "motion command has an invalid target",
}
GRBL_ALARMS = {
    1: "hard limit triggered; machine position is likely lost, re-homing is recommended",
    2: "soft limit: the motion target exceeds machine travel",
    3: "reset while in motion; position is likely lost, re-homing is recommended",
    4: "probe fail: the probe is not in the expected initial state",
    5: "probe fail: the probe did not contact the workpiece",
    6: "homing fail: reset during the active homing cycle",
    7: "homing fail: safety door was opened during the active homing cycle",
    8: "homing fail: cycle failed to clear the limit switch when pulling off",
    9: "homing fail: could not find the limit switch within search distance",
}


STATE_HELP = {  # what to do about a state in which grbl will not scan
    "Alarm": "unlock with $X after checking the track (or home with $H)",
    "Check": "grbl is in check mode ($C): it parses G-code but does not move; send $C to leave it",
    "Sleep": "grbl is asleep ($SLP): reset it",
    "Door": "the safety door is open: close it, then resume with ~",
    "Hold": "a feed hold is in force: resume with ~ once the track is clear",
    "Run": "the board was still moving",
    "Jog": "the board was jogging",
    "Home": "the board was homing",
    "Idle": "grbl stopped short of the setpoint: check the track and the G-code it was sent",
}


class GrblError(TrackError):
    """grbl reported an error or an alarm, or stopped answering."""


class NoReply(GrblError):
    """A line's ``ok`` did not come within its timeout."""


class GarbledStatus(GrblError):
    """A status report a noisy line garbled: skipped, and the status asked again."""


@dataclass(frozen=True)
class Status:
    """One parsed status report: state, machine position [mm], feed override [%] when sent.

    grbl 1.1 sends ``Ov:feed,rapid,spindle`` only now and then (every 10-20
    reports, and at once after a change), so ``feed_override`` is often None.
    """

    state: str
    mpos_mm: tuple[float, float, float]
    feed_override: int | None = None
    code: int | None = None  # the state's sub-code: Hold:0 standing, Hold:1 decelerating; Door:N

    @property
    def standing_in_hold(self) -> bool:
        """A feed hold that has finished decelerating (``Hold:0``): a reset now keeps the position."""
        return self.state == "Hold" and self.code == 0


_STATUS = re.compile(r"^<([^|>]+)\|(.*)>$")


def parse_status(line: str, wco_mm: tuple[float, float, float] | None) -> tuple[Status, tuple]:
    """Parse ``<State|MPos:x,y,z|...>`` (or ``WPos`` with the last ``WCO``); fields in any order.

    Returns the status (positions as machine positions) and the work offset in force.
    """
    m = _STATUS.match(line.strip())
    if not m:
        raise GarbledStatus(f"grbl: not a status report: {line!r}")
    fields = dict(f.split(":", 1) for f in m.group(2).split("|") if ":" in f)
    try:
        if "WCO" in fields:
            wco_mm = _xyz(fields["WCO"])
        if "MPos" in fields:
            pos = _xyz(fields["MPos"])
        elif "WPos" in fields:
            offset = wco_mm or (0.0, 0.0, 0.0)
            pos = tuple(w + o for w, o in zip(_xyz(fields["WPos"]), offset, strict=True))  # WPos+WCO
        else:
            raise GarbledStatus(f"grbl: status report without a position: {line!r}")
        feed = int(fields["Ov"].split(",")[0]) if "Ov" in fields else None
    except ValueError:
        raise GarbledStatus(f"grbl: garbled status report: {line!r}") from None
    if feed is not None and not 1 <= feed <= 255:
        raise GarbledStatus(f"grbl: garbled feed override in {line!r}")
    state, _, code = m.group(1).partition(":")
    return Status(state, pos, feed, int(code) if code.isdigit() else None), wco_mm  # type: ignore[arg-type]


def _xyz(text: str) -> tuple[float, float, float]:
    """Three comma-separated numbers; anything else (a garbled byte) is a ValueError."""
    values = [float(v) for v in text.split(",")]
    if len(values) < 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(text)
    return (values[0], values[1], values[2])


def open_serial(url: str, timeout_s: float = 0.05):
    """Open ``serial:///dev/ttyACM0?baud=115200`` or any pyserial URL (``loop://``, ``socket://``)."""
    serial = optional_import("serial", "the grbl track")
    parsed = urlparse(url)
    baud = int(parse_qs(parsed.query).get("baud", ["115200"])[0])
    try:
        if parsed.scheme == "serial":
            return serial.Serial(parsed.path, baudrate=baud, timeout=timeout_s)
        return serial.serial_for_url(url.split("?")[0] if parsed.scheme == "loop" else url,
                                     baudrate=baud, timeout=timeout_s)
    except (serial.SerialException, ValueError) as exc:
        raise TrackError(f"cannot open track port {url}: {exc}") from None
