"""The edge agent and its server link over ZeroMQ (thesis §4.1, chapter 7).

The edge (on the Raspberry Pi) owns the track and the reader; the server
runs the closed loop against an :class:`~rlsar.devices.edge_client.EdgeScanner`, a Scanner
like any other. Messages are JSON with a protocol version ``v``:

- server → edge: ``hello``; ``scan`` with a trajectory (the moves of ``trajectory.json``);
  while the scan runs, a ``lease`` renewal every second (:mod:`rlsar.devices.lease`).
- edge → server: ``hello`` (bounds, position, or the ``fault`` that keeps the
  edge from scanning: a board or reader it cannot use); while scanning, ``feedback``
  and ``reads`` chunks as they arrive, a ``heartbeat`` every second, and a
  ``status`` line when the track is held or its feed override changes;
  then ``done`` (the final position) or ``error`` (a one-line reason).

The edge binds to loopback unless CurveZMQ keys are given (``rlsar keys``);
with keys, only clients whose public key is in ``authorized/`` get anything.
A server that hears nothing for ``timeout_s`` stops with a :class:`LinkError`
(carrying the reads so far); CurveZMQ drops strangers silently, so the
message names authentication among the likely causes. An edge that hears no
renewal for ``[edge] lease_s`` holds the track, clears grbl's buffer and ends
the scan: the track never flies on for a server that is gone.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from rlsar.devices.edge_keys import load_key
from rlsar.devices.lease import Lease
from rlsar.devices.protocol import (
    MAX_SOCKET_BYTES,
    PROTOCOL_VERSION,
    ProtocolError,
    error_text,
    parse_trajectory,
    split_frames,
)
from rlsar.errors import ConfigError, LinkError, RlsarError, optional_import
from rlsar.netaddr import is_loopback_host
from rlsar.records import Move, Reads, ScanLog
from rlsar.scanner import LiveScanner

HEARTBEAT_S = 1.0  # [s] edge heartbeat while a scan runs
CHUNK_S = 0.25  # [s] the edge batches rows this long before sending
POLL_MS = 200  # [ms] the serve loop looks at its stop flag at least this often
QUICK_REOPEN_S = 2.0  # [s] a board that failed faster than this is tried again before hello's answer
CLOSE_WAIT_S = 15.0  # [s] close() waits this long for a scan being served to end (its halt)


def _zmq() -> Any:
    return optional_import("zmq", "the edge link")


def is_loopback(endpoint: str) -> bool:
    """Whether a ``tcp://host:port`` endpoint is on the loopback interface."""
    return is_loopback_host(urlparse(endpoint).hostname or "")


def _reads_to_json(reads: Reads) -> dict[str, list]:
    return {"t": reads.t.tolist(), "epc": reads.epc.tolist(), "rssi_dbm": reads.rssi_dbm.tolist(),
            "phase_rad": reads.phase_rad.tolist(), "frequency_hz": reads.frequency_hz.tolist(),
            "antenna": reads.antenna.tolist()}


class EdgeAgent:
    """Serves scans of a local Scanner (a HardwareScanner) to one server at a time.

    Args:
        scanner: the local scanner, or ``None`` while ``fault`` keeps the edge from scanning.
        bind: the ZeroMQ endpoint to serve on.
        keys: CurveZMQ key folder (needed beyond loopback).
        track_bounds: the bounds every scan request is checked against.
        notices: what the track says mid-scan, passed on as ``status`` lines.
        lease_s: a scan whose server stops renewing for this long is held (``[edge] lease_s``).
        fault: why the edge cannot scan (the board or reader it could not use); ``hello``
            answers with it, so the server can say it.
        reopen: tries again to open the scanner (after someone fixed the board); asked at
            each ``hello`` while faulted, it returns the scanner or raises the new reason.
        failed_in_s: how long the failed first attempt took (a slow one is retried after
            answering ``hello``, not before).
    """

    def __init__(self, scanner: Any, bind: str, *, keys: str | Path | None = None,
                 track_bounds: dict[str, Any] | None = None,
                 notices: queue.SimpleQueue | None = None, lease_s: float = 3.0,
                 fault: str | None = None, reopen: Callable[[], Any] | None = None,
                 failed_in_s: float = 0.0) -> None:
        zmq = _zmq()
        if not is_loopback(bind) and keys is None:
            raise LinkError(f"{bind}: binding beyond loopback needs CurveZMQ keys (rlsar keys DIR)")
        if keys is not None:  # every key checked before anything starts
            keys = Path(keys)
            pub, sec = load_key(keys / "server.key_secret")
            if not (keys / "authorized").is_dir():
                raise ConfigError(f"{keys / 'authorized'}: no folder of authorised client keys "
                                  f"(rlsar keys {keys})")
        self.scanner = scanner
        self.fault = fault if scanner is None else None
        if scanner is None and fault is None:
            raise ValueError("an edge without a scanner needs the fault that keeps it from scanning")
        self.reopen = reopen
        self._reopen_s = failed_in_s  # [s] how long the last attempt to open the scanner took
        self.lease_s = lease_s
        self.track_bounds = track_bounds or {}
        self.notices = notices  # what the track says while a scan goes on, passed to the server
        self._stop = threading.Event()
        self._idle = threading.Event()
        self._idle.set()
        self.ctx = zmq.Context()
        self.auth = None
        self.sock = self.ctx.socket(zmq.ROUTER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.setsockopt(zmq.MAXMSGSIZE, MAX_SOCKET_BYTES)  # bigger: dropped unread
        if keys is not None:
            from zmq.auth.thread import ThreadAuthenticator

            self.auth = ThreadAuthenticator(self.ctx)
            self.auth.start()
            self.auth.configure_curve(domain="*", location=str(keys / "authorized"))
            self.sock.curve_publickey, self.sock.curve_secretkey = pub, sec
            self.sock.curve_server = True
        try:
            self.sock.bind(bind)
        except zmq.ZMQError as exc:
            self.close()
            raise LinkError(f"{bind}: cannot bind ({exc})") from None

    def _send(self, envelope: list[bytes], msg: dict[str, Any]) -> None:
        msg = {"v": PROTOCOL_VERSION, **msg}
        self.sock.send_multipart([*envelope, json.dumps(msg).encode()])

    def serve(self, max_requests: int | None = None) -> None:
        """Answer requests until stopped (or after ``max_requests`` scans)."""
        self._idle.clear()
        try:
            self._serve(max_requests)
        finally:
            self._idle.set()

    def _serve(self, max_requests: int | None) -> None:
        zmq = _zmq()
        served = 0
        poller = zmq.Poller()
        poller.register(self.sock, zmq.POLLIN)
        while not self._stop.is_set():
            if not dict(poller.poll(POLL_MS)):
                continue
            frames = self.sock.recv_multipart()
            if self._answer(frames):
                served += 1
                if max_requests is not None and served >= max_requests:
                    return

    def _answer(self, frames: list[bytes]) -> bool:
        """Act on one message, or answer it with an error; True when a scan was served.

        Nothing a peer sends can end the edge: every message is checked
        (:mod:`rlsar.devices.protocol`) before anything moves.
        """
        try:
            envelope, msg = split_frames(frames)
        except ProtocolError as exc:
            if frames and frames[0]:  # a REQ peer needs its empty delimiter frame back
                envelope = frames[:2] if len(frames) > 2 and frames[1] == b"" else frames[:1]
                self._send(envelope, {"type": "error", "message": error_text(exc)})
            return False
        try:
            if msg["type"] == "hello":
                self._hello(envelope, retry=True)
                return False
            if msg["type"] == "lease":  # a renewal that came after its scan ended: no reply
                return False
            if msg["type"] == "scan":
                if self.scanner is None:
                    raise ProtocolError(f"this edge cannot scan: {self.fault}")
                moves = parse_trajectory(msg.get("trajectory"), self.track_bounds)
                self._scan(envelope, moves, msg.get("sent_s"))
                return True
            raise ProtocolError(f"unknown type {msg['type']!r}")
        except ProtocolError as exc:
            self._send(envelope, {"type": "error", "message": error_text(exc)})
            return False

    def _hello(self, envelope: list[bytes], *, retry: bool) -> None:
        """Answer ``hello``: the bounds and position, or the fault (tried once more first).

        A board that failed fast (a setting, an alarm) is tried again before the answer, so a
        fix made at a terminal shows at once; one that took long to fail (no greeting) is
        tried after it, so the server hears the reason within its timeout.
        """
        retry = retry and self.scanner is None and self.reopen is not None
        if retry and self._reopen_s <= QUICK_REOPEN_S:
            self._try_reopen()
            retry = False
        if self.scanner is None:
            self._send(envelope, {"type": "hello", "track": self.track_bounds, "position": None,
                                  "fault": self.fault})
        else:
            self._send(envelope, {"type": "hello", "track": self.track_bounds,
                                  "position": list(self.scanner.position)})
        if retry:
            self._try_reopen()

    def _try_reopen(self) -> None:
        started = time.monotonic()
        try:
            self.scanner, self.fault = self.reopen(), None
        except RlsarError as exc:
            self.fault = str(exc)
        self._reopen_s = time.monotonic() - started

    def _during_scan(self, ident: list[bytes], lease: Lease) -> None:
        """Read what came while a scan runs: its server's renewals; anyone else is told it is busy."""
        zmq = _zmq()
        while self.sock.poll(0, zmq.POLLIN):
            frames = self.sock.recv_multipart()
            try:
                envelope, msg = split_frames(frames)
            except ProtocolError:
                continue  # nothing a peer sends mid-scan may end or slow the scan
            if msg["type"] == "lease":
                if envelope == ident:
                    lease.renew(msg.get("sent_s"))
            elif msg["type"] == "hello":
                self._hello(envelope, retry=False)
            else:
                self._send(envelope, {"type": "error", "message": "busy: a scan is in progress"})

    def _scan(self, ident: list[bytes], moves: list[Move], sent_s: Any = None) -> None:
        """Fly the moves, streaming rows; any exception ends the scan with an error, never "done".

        The scan holds while its server renews the lease (``lease_s``); the
        driver asks the lease before every move and with every position report.
        """
        events: queue.Queue = queue.Queue()
        result: dict[str, Any] = {}
        lease = Lease(self.lease_s)
        lease.renew(sent_s)

        def stop_if() -> str | None:  # a lapsed lease, or this edge shutting down (close())
            if self._stop.is_set():
                return "the edge is shutting down (SIGTERM, Ctrl-C or close())"
            return lease.lapsed()

        def work() -> None:
            try:
                result["log"] = self.scanner.scan(moves, stop_if=stop_if)
            except RlsarError as exc:
                result["error"] = str(exc)
            except Exception as exc:  # a scan's failure is its reply, never a crash of the edge
                result["error"] = f"scan failed: {error_text(exc)}"
            finally:
                events.put(None)

        sent_fb = sent_reads = 0
        thread = threading.Thread(target=work, daemon=True)
        thread.start()
        last_beat = time.monotonic()
        finished = False
        try:
            while not finished:
                try:
                    finished = events.get(timeout=CHUNK_S) is None
                except queue.Empty:
                    pass
                self._during_scan(ident, lease)
                log = self.scanner.partial() if isinstance(self.scanner, LiveScanner) else None
                if log is not None:
                    sent_fb, sent_reads = self._send_new(ident, log, sent_fb, sent_reads)
                self._send_notices(ident)
                if time.monotonic() - last_beat >= HEARTBEAT_S:
                    self._send(ident, {"type": "heartbeat"})
                    last_beat = time.monotonic()
        except BaseException:  # SIGTERM or Ctrl-C mid-scan: the driver holds the track first
            self._stop.set()
            thread.join(timeout=CLOSE_WAIT_S)
            raise
        final = result.get("log")
        if final is None and isinstance(self.scanner, LiveScanner):
            final = self.scanner.partial()
        if final is not None:
            self._send_new(ident, final, sent_fb, sent_reads)
        self._send_notices(ident)
        if "error" in result:
            self._send(ident, {"type": "error", "message": result["error"]})
        else:
            self._send(ident, {"type": "done", "position": list(self.scanner.position)})

    def _send_notices(self, ident: list[bytes]) -> None:
        """Pass on what the track said (a hold, a feed override) as ``status`` messages."""
        while self.notices is not None and not self.notices.empty():
            self._send(ident, {"type": "status", "message": self.notices.get()})

    def _send_new(self, ident: list[bytes], log: ScanLog, sent_fb: int,
                  sent_reads: int) -> tuple[int, int]:
        fb = log.feedback
        if len(fb) > sent_fb:
            rows = np.column_stack([fb.t, fb.x, fb.y])[sent_fb:].tolist()
            self._send(ident, {"type": "feedback", "rows": rows})
            sent_fb = len(fb)
        if len(log.reads) > sent_reads:
            self._send(ident, {"type": "reads",
                               "cols": _reads_to_json(log.reads.take(np.arange(sent_reads,
                                                                               len(log.reads))))})
            sent_reads = len(log.reads)
        return sent_fb, sent_reads

    def close(self) -> None:
        """Stop serving (waiting for a serving thread to leave) and release the socket."""
        self._stop.set()
        self._idle.wait(timeout=CLOSE_WAIT_S)
        self.sock.close(0)
        if self.auth is not None:
            self.auth.stop()
        self.ctx.term()
