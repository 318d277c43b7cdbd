"""The server's side of the edge link: :class:`EdgeScanner`, a Scanner over ZeroMQ (thesis §4.1).

The messages are :mod:`rlsar.devices.edge`'s. While a scan runs the server renews the
edge's lease every second (:mod:`rlsar.devices.lease`); it gives the edge up after
``timeout_s`` of silence, keeping what arrived.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rlsar.devices.edge import _zmq
from rlsar.devices.edge_keys import load_key
from rlsar.devices.lease import RENEW_S
from rlsar.devices.protocol import PROTOCOL_VERSION
from rlsar.errors import LinkError
from rlsar.records import LogAppender, Move, Reads, ScanLog, trajectory_to_list

TIMEOUT_S = 5.0  # [s] silence after which the server gives the edge up


def _reads_from_json(cols: dict[str, list]) -> Reads:
    return Reads.from_columns(cols["t"], cols["epc"], cols["rssi_dbm"], cols["phase_rad"],
                              cols["frequency_hz"], cols["antenna"])


class EdgeScanner:
    """The server's Scanner: asks an edge agent over ZeroMQ to scan, and streams the result back.

    Args:
        endpoint: the edge's ``tcp://host:port``.
        keys: CurveZMQ key folder (``client.key_secret`` and ``server.key``), needed
            for a non-loopback edge.
        timeout_s: silence after which the edge is given up.
        record: folder that receives every feedback row and read as it arrives.
        on_status: told each ``status`` line the edge sends (a held track, a feed override).
    """

    def __init__(self, endpoint: str, *, keys: str | Path | None = None,
                 timeout_s: float = TIMEOUT_S, record: str | Path | None = None,
                 on_status: Callable[[str], None] | None = None) -> None:
        zmq = _zmq()
        self.endpoint = endpoint
        self.on_status = on_status
        self.timeout_s = timeout_s
        self.keys = keys
        if keys is not None:  # every key checked before the socket exists
            pub, sec = load_key(Path(keys) / "client.key_secret")
            server_pub, _ = load_key(Path(keys) / "server.key")
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        if keys is not None:
            self.sock.curve_publickey, self.sock.curve_secretkey = pub, sec
            self.sock.curve_serverkey = server_pub
        self.sock.connect(endpoint)
        self.record = Path(record) if record is not None else None
        self._renewed = time.monotonic()
        try:
            hello = self._request({"type": "hello"})
        except LinkError:
            self.close()
            raise
        if hello.get("fault"):
            self.close()
            raise LinkError(f"edge {endpoint} cannot scan: "
                            f"{' '.join(str(hello['fault']).split())[:500]}")
        self.track_bounds = hello.get("track", {})
        self._position = tuple(hello["position"])

    @property
    def position(self) -> tuple[float, float]:
        """Antenna (x, y) [m] as the edge last reported it."""
        return self._position  # type: ignore[return-value]

    def _silent(self, scanning: bool) -> LinkError:
        if scanning:
            return LinkError(
                f"edge {self.endpoint} silent for {self.timeout_s:g} s mid-scan: the edge stopped "
                f"or froze, or the network went down; without this server's lease the edge holds "
                f"the track within edge.lease_s")
        return LinkError(
            f"edge {self.endpoint} silent for {self.timeout_s:g} s; likely causes, most likely "
            f"first: rlsar edge is not running there (start it, or read its service log); the "
            f"address is wrong (the edge prints the one it serves on); the network is down; the "
            f"CurveZMQ keys do not match (authentication: an edge with keys drops a client whose "
            f"key is not in its authorized/ folder without a word)")

    def _renew(self) -> None:
        """Renew the edge's lease on the scan in progress (its clock: this server's monotonic)."""
        self.sock.send(json.dumps({"v": PROTOCOL_VERSION, "type": "lease",
                                   "sent_s": time.monotonic()}).encode())
        self._renewed = time.monotonic()

    def _recv(self, *, scanning: bool = False) -> dict[str, Any]:
        """The next message; while ``scanning``, the lease is renewed every RENEW_S meanwhile."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            now = time.monotonic()
            if scanning and now - self._renewed >= RENEW_S:
                self._renew()
            wait = min(deadline - now, RENEW_S) if scanning else deadline - now
            if self.sock.poll(max(0, int(wait * 1000))):
                break
            if time.monotonic() >= deadline:
                raise self._silent(scanning)
        msg = json.loads(self.sock.recv())
        if msg.get("v") != PROTOCOL_VERSION:
            raise LinkError(f"edge {self.endpoint} speaks protocol {msg.get('v')}, "
                            f"this server {PROTOCOL_VERSION}")
        return msg

    def _request(self, msg: dict[str, Any]) -> dict[str, Any]:
        self.sock.send(json.dumps({"v": PROTOCOL_VERSION, **msg}).encode())
        reply = self._recv()
        if reply.get("type") == "error":
            raise LinkError(f"edge {self.endpoint}: {reply['message']}")
        return reply

    def scan(self, trajectory: Sequence[Move]) -> ScanLog:
        """Scan on the edge; on a lost link raise LinkError after saving what arrived."""
        from rlsar.devices.scanner import ScanAborted

        self.sock.send(json.dumps({"v": PROTOCOL_VERSION, "type": "scan", "sent_s": time.monotonic(),
                                   "trajectory": trajectory_to_list(trajectory)}).encode())
        self._renewed = time.monotonic()
        rows: list[list[float]] = []
        parts: list[Reads] = []
        out = LogAppender(self.record) if self.record is not None else None

        def log() -> ScanLog:
            return ScanLog.from_parts(rows, parts)

        try:
            while True:
                try:
                    msg = self._recv(scanning=True)
                except LinkError as exc:
                    raise ScanAborted(str(exc), log()) from None
                kind = msg.get("type")
                if kind == "feedback":
                    rows += msg["rows"]
                    if out is not None:
                        out.feedback(msg["rows"])
                elif kind == "reads":
                    reads = _reads_from_json(msg["cols"])
                    parts.append(reads)
                    if out is not None:
                        out.reads(reads)
                elif kind == "status" and self.on_status is not None:
                    self.on_status(f"edge: {' '.join(str(msg.get('message')).split())[:500]}")
                elif kind == "done":
                    self._position = tuple(msg["position"])
                    return log()
                elif kind == "error":
                    raise ScanAborted(f"edge: {msg['message']}", log())
        finally:
            if out is not None:
                out.close()

    def close(self) -> None:
        """Close the link."""
        self.sock.close(0)
        self.ctx.term()
