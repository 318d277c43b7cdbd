"""The edge's lease on a scan: the track moves only while the server keeps saying so.

The server renews the lease every :data:`RENEW_S` while a scan runs; each
renewal carries the server's own monotonic send time. A renewal is judged by
when it was *sent*, not when it was read: an edge that was paused (SIGSTOP, a
swapped-out Pi) finds a burst of old renewals queued on its socket when it
wakes, and they must not count as a live server. The offset between the two
clocks is estimated by the smallest (edge time − send time) seen, so network
delay makes the lease shorter, never longer.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

RENEW_S = 1.0  # [s] the server renews the lease this often while a scan runs


class Lease:
    """A scan's permission to move; :meth:`lapsed` says why it ended, or ``None``.

    Args:
        lease_s: how long one renewal lasts (``[edge] lease_s``).
        clock: the edge's monotonic clock [s].
    """

    def __init__(self, lease_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.lease_s = lease_s
        self.clock = clock
        self.offset: float | None = None  # [s] edge clock − server clock, the least seen
        self.expires = clock() + lease_s

    def renew(self, sent_s: object = None) -> None:
        """A renewal sent at ``sent_s`` on the server's clock (unknown: counted as sent now)."""
        now = self.clock()
        if isinstance(sent_s, int | float) and not isinstance(sent_s, bool) and math.isfinite(sent_s):
            seen = now - float(sent_s)
            self.offset = seen if self.offset is None else min(self.offset, seen)
            sent_here = float(sent_s) + self.offset
        else:
            sent_here = now
        self.expires = max(self.expires, sent_here + self.lease_s)

    def lapsed(self) -> str | None:
        """Why the scan must stop now (no renewal within the lease), or ``None`` while it holds."""
        late = self.clock() - self.expires
        if late <= 0:
            return None
        return (f"no word from the server for {self.lease_s + late:.1f} s (edge.lease_s = "
                f"{self.lease_s:g}): the server stopped, froze or lost the network, or this edge "
                f"was paused; the scan is abandoned and the server must start a new one")
