"""Hostile and careless messages to the edge: every one answered with an error, the edge lives on."""

import json
import math
import socket
import threading

import numpy as np
import pytest
import zmq

from rlsar.devices.edge import EdgeAgent
from rlsar.devices.edge_client import EdgeScanner
from rlsar.devices.protocol import (
    MAX_MESSAGE_BYTES,
    MAX_SOCKET_BYTES,
    ProtocolError,
    parse_trajectory,
    split_frames,
)
from rlsar.records import Feedback, Move, Reads, ScanLog

BOUNDS = {"x": [0.0, 3.0], "y": [0.0, 2.0]}


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Scanner:
    """A scanner that records what it was asked to fly; ``fail`` makes its next scan raise."""

    def __init__(self):
        self.position = (0.5, 0.5)
        self.flown: list[list[Move]] = []
        self.fail: Exception | None = None

    def scan(self, trajectory, stop_if=None):
        self.flown.append(list(trajectory))
        if self.fail is not None:
            raise self.fail
        m = trajectory[-1]
        self.position = (m.x, m.y)
        fb = Feedback.from_columns([0.0, 1.0], [0.5, m.x], [0.5, m.y])
        return ScanLog(fb, Reads.empty())


@pytest.fixture
def edge():
    scanner = _Scanner()
    port = _port()
    agent = EdgeAgent(scanner, f"tcp://127.0.0.1:{port}", track_bounds=BOUNDS)
    thread = threading.Thread(target=agent.serve, daemon=True)
    thread.start()
    yield scanner, port, thread
    agent.close()


def _dealer(port):
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.RCVTIMEO, 3000)
    sock.connect(f"tcp://127.0.0.1:{port}")
    return sock


def _ask(sock, *frames):
    sock.send_multipart([f if isinstance(f, bytes) else f.encode() for f in frames])
    return json.loads(sock.recv())


def _hello_still_answered(port):
    sock = _dealer(port)
    assert _ask(sock, json.dumps({"v": 2, "type": "hello"}))["type"] == "hello"
    sock.close()


@pytest.mark.parametrize("frames", [
    ["[1]"], ['"hello"'], ["not json"], ['{"v": 1}'], ['{"v": 3, "type": "hello"}'],
    ['{"v": 2, "type": "scan", "trajectory": 5}'],
    ['{"v": 2, "type": "scan", "trajectory": [{"x": "0.1", "y": 1}]}'],
    ['{"v": 2, "type": "scan", "trajectory": [{"x": 1, "y": 1, "speed_mm_min": 0}]}'],
    ['{"v": 2, "type": "scan", "trajectory": [{"x": 1, "y": 1, "speed_mm_min": -1000}]}'],
    ['{"v": 2, "type": "scan", "trajectory": [{"x": NaN, "y": 1}]}'],
    ['{"v": 2, "type": "scan", "trajectory": [{"x": 9, "y": 1}]}'],
    ['{"v": 2, "type": "scan", "trajectory": [{"x": true, "y": 1}]}'],
    ['{"v": 2, "type": "dance"}'],
    ['{"v": 2, "type": "hello"}', "a second frame"],
])
def test_every_bad_message_gets_an_error_and_nothing_moves(edge, frames):
    scanner, port, thread = edge
    sock = _dealer(port)
    reply = _ask(sock, *frames)
    assert reply["type"] == "error" and reply["message"], reply
    assert scanner.flown == [] and thread.is_alive()
    sock.close()
    _hello_still_answered(port)


def test_a_move_with_an_extra_key_is_flown_and_a_req_socket_is_answered(edge):
    scanner, port, _ = edge
    sock = _dealer(port)
    move = {"x": 1.0, "y": 1.0, "speed_mm_min": 1000, "read": True, "note": "from a later client"}
    replies = []
    sock.send_multipart([json.dumps({"v": 2, "type": "scan", "trajectory": [move]}).encode()])
    while not replies or replies[-1]["type"] not in ("done", "error"):
        replies.append(json.loads(sock.recv()))
    assert replies[-1]["type"] == "done" and scanner.flown == [[Move(1.0, 1.0, 1000.0, True)]]
    req = zmq.Context.instance().socket(zmq.REQ)
    req.setsockopt(zmq.RCVTIMEO, 3000)
    req.setsockopt(zmq.LINGER, 0)
    req.connect(f"tcp://127.0.0.1:{port}")
    req.send(json.dumps({"v": 2, "type": "hello"}).encode())
    assert json.loads(req.recv())["type"] == "hello"
    req.close()
    sock.close()


def test_a_scan_that_raises_is_an_error_never_done(edge):
    scanner, port, thread = edge
    scanner.fail = TypeError("unsupported operand type(s) for -: 'str' and 'float'")
    client = EdgeScanner(f"tcp://127.0.0.1:{port}", timeout_s=3.0)
    with pytest.raises(Exception, match="scan failed: TypeError"):
        client.scan([Move(1.0, 1.0)])
    scanner.fail = None
    assert client.scan([Move(2.0, 1.0)]).feedback.x[-1] == 2.0  # and the edge serves on
    client.close()
    assert thread.is_alive()


def test_an_oversized_message_is_answered_with_an_error_unparsed(edge):
    _, port, thread = edge
    sock = _dealer(port)
    reply = _ask(sock, b"x" * (MAX_MESSAGE_BYTES + 4096))
    assert reply["type"] == "error" and f"over {MAX_MESSAGE_BYTES}" in reply["message"]
    sock.close()
    assert thread.is_alive()
    _hello_still_answered(port)


def test_a_message_beyond_the_socket_cap_is_dropped_unread(edge):
    _, port, thread = edge
    sock = _dealer(port)
    sock.send(b"x" * (MAX_SOCKET_BYTES + 4096))
    with pytest.raises(zmq.Again):
        sock.recv()  # libzmq drops it before it is read: no memory spent on it
    sock.close()
    assert thread.is_alive()
    _hello_still_answered(port)


@pytest.mark.parametrize(("body", "needle"), [
    ("[" * 5000 + "]" * 5000, "nested deeper than"),
    ('{"v": 2, "type": "scan", "trajectory": [{"x": ' + "9" * 400 + ', "y": 1}]}',
     "a number longer than"),
    ('{"v": 2, "type": "scan", "trajectory": [{"x": 1e300, "y": 1}]}', "outside the track"),
])
@pytest.mark.parametrize("client", ["dealer", "req"])
def test_deep_nesting_and_huge_numbers_are_refused_before_parsing(edge, body, needle, client):
    """Once a RecursionError and an OverflowError that ended the edge; REQ peers get the error too."""
    scanner, port, thread = edge
    if client == "req":
        sock = zmq.Context.instance().socket(zmq.REQ)
        sock.setsockopt(zmq.RCVTIMEO, 3000)
        sock.setsockopt(zmq.LINGER, 0)
        sock.connect(f"tcp://127.0.0.1:{port}")
    else:
        sock = _dealer(port)
    sock.send(body.encode())
    reply = json.loads(sock.recv())
    assert reply["type"] == "error" and needle in reply["message"], reply
    sock.close()
    assert scanner.flown == [] and thread.is_alive()
    _hello_still_answered(port)


def test_a_huge_integer_is_not_a_finite_number():
    from rlsar.records.files import is_finite_number

    assert not is_finite_number(10**400) and is_finite_number(10**300) and not is_finite_number(True)
    with pytest.raises(ProtocolError, match="must be a finite number"):
        parse_trajectory([{"x": 10**400, "y": 1.0}], BOUNDS)


def test_fuzzed_messages_never_end_the_edge(edge):
    """A seeded stream of random JSON shapes and types; each is answered, none moves the track."""
    scanner, port, thread = edge
    rng = np.random.default_rng(0)
    atoms = [None, True, 0, -1, 1e308, math.inf, math.nan, "0.1", "", [], {}, [1, 2], {"x": 1}]

    def value(depth=0):
        k = rng.integers(4 if depth < 3 else 1)
        if k == 0:
            return atoms[rng.integers(len(atoms))]
        if k == 1:
            return [value(depth + 1) for _ in range(rng.integers(3))]
        if k == 2:
            keys = ["x", "y", "speed_mm_min", "read", "v", "type", "trajectory", "zz"]
            return {keys[rng.integers(len(keys))]: value(depth + 1) for _ in range(rng.integers(4))}
        return float(rng.normal(0, 10))

    def bad_move():
        move = {"x": float(rng.uniform(-1, 4)), "y": float(rng.uniform(-1, 3)),
                "speed_mm_min": value(), "read": value()}
        defect = rng.integers(4)  # every scan below has at least one defect
        if defect == 0:
            move["x"] = value()
        elif defect == 1:
            move["speed_mm_min"] = float(rng.choice([0.0, -5.0, 1e9]))
        elif defect == 2:
            move["x"] = 50.0
        else:
            move["read"] = "yes"
        return move

    sock = _dealer(port)
    for i in range(300):
        kind = i % 3
        if kind == 0:
            msg = value()
        elif kind == 1:
            msg = {"v": 2, "type": "scan", "trajectory": [bad_move() for _ in range(rng.integers(1, 4))]}
        else:
            msg = {"v": value(), "type": value(), "trajectory": value()}
        reply = _ask(sock, json.dumps(msg, allow_nan=True))
        assert reply["type"] in ("error", "hello"), (msg, reply)
    sock.close()
    assert scanner.flown == [] and thread.is_alive()
    _hello_still_answered(port)


def test_parse_trajectory_names_the_move_and_key():
    with pytest.raises(ProtocolError, match=r"move 2: speed_mm_min must be in \[1, 60000\]"):
        parse_trajectory([{"x": 1, "y": 1}, {"x": 1, "y": 1, "speed_mm_min": 0}], BOUNDS)
    with pytest.raises(ProtocolError, match="move 1: y 5.0 m is outside the track's y"):
        parse_trajectory([{"x": 1, "y": 5}], BOUNDS)
    with pytest.raises(ProtocolError, match="expected one message frame, got 2"):
        split_frames([b"id", b"a", b"b"])


def test_a_speed_grbl_would_round_to_nothing_is_refused_at_the_edge_naming_the_key():
    """0.04 mm/min used to go out as F0.0: the carriage never moved and the edge waited 2,253 s."""
    bounds = {**BOUNDS, "min_speed_mm_min": 10.0}
    with pytest.raises(ProtocolError, match=r"move 1: speed_mm_min must be in \[10, 60000\] mm/min "
                                            r"\(track.min_speed_mm_min = 10\), got 0.04"):
        parse_trajectory([{"x": 1, "y": 1, "speed_mm_min": 0.04}], bounds)
    assert parse_trajectory([{"x": 1, "y": 1, "speed_mm_min": 10}], bounds)[0].speed_mm_min == 10.0


def test_what_the_track_says_mid_scan_reaches_the_server_once():
    import queue
    import time

    notices: queue.SimpleQueue = queue.SimpleQueue()

    class Held(_Scanner):
        def scan(self, trajectory, stop_if=None):
            notices.put("the track is held (Hold) at (1.000, 1.000) m: resume with ~")
            time.sleep(0.6)  # the agent passes it on while the scan goes on
            notices.put("the track is moving again")
            return super().scan(trajectory)

    port = _port()
    agent = EdgeAgent(Held(), f"tcp://127.0.0.1:{port}", track_bounds=BOUNDS, notices=notices)
    thread = threading.Thread(target=agent.serve, daemon=True)
    thread.start()
    told = []
    client = EdgeScanner(f"tcp://127.0.0.1:{port}", timeout_s=3.0, on_status=told.append)
    try:
        client.scan([Move(1.0, 1.0)])
    finally:
        client.close()
        agent.close()
    assert told == ["edge: the track is held (Hold) at (1.000, 1.000) m: resume with ~",
                    "edge: the track is moving again"]
