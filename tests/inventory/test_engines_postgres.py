"""PostgreSQL failures in one quick line: a wrong password, a closed port, an unknown host, a
missing database, and a server lost while the map serves (503 at once, then recovery)."""

import time

import pytest

from rlsar.errors import InputDataError
from rlsar.inventory import Inventory
from tests.postgres import throwaway_server


@pytest.fixture
def own_server():
    """A server of the test's own, which it may stop and start again."""
    yield from throwaway_server("rlsar-pg-own-")


def _cases(server):
    port = server.port
    return {
        "password": (f"postgresql://clerk:wrong@127.0.0.1:{port}/postgres",
                     "authentication failed for user clerk: check the user and password"),
        "refused": ("postgresql://postgres@127.0.0.1:1/postgres",
                    "connection refused: is the server running and listening"),
        "host": (f"postgresql://postgres@no-such-host.invalid:{port}/postgres",
                 "unknown host: check the host name"),
        "database": (f"postgresql://{server.user}@127.0.0.1:{port}/no_such_db",
                     "database no_such_db does not exist on the server: create it"),
    }


def test_each_connection_failure_is_one_line_naming_its_cause_within_3_s(postgres_server, capfd):
    postgres_server.require_password("clerk", "right")
    for name, (url, cause) in _cases(postgres_server).items():
        started = time.monotonic()
        with pytest.raises(InputDataError) as info:
            Inventory(url)
        took = time.monotonic() - started
        message = str(info.value)
        assert cause in message and "\n" not in message, (name, message)
        assert "***" in message or "wrong" not in message  # the password never printed
        assert took < 3.0, (name, took)
    assert capfd.readouterr().err == ""  # the pool's own messages silenced


def test_the_map_answers_503_in_json_at_once_while_the_database_is_down_and_recovers(own_server,
                                                                                       capfd):
    from starlette.testclient import TestClient

    from rlsar.inventory.web import create_app

    url = own_server.new_database()
    Inventory(url).close()  # the schema
    inv = Inventory(url, readonly=True)
    with TestClient(create_app(inv)) as client:
        assert client.get("/api/tags").status_code == 200
        own_server.stop()
        started = time.monotonic()
        first = client.get("/api/tags")
        assert first.status_code == 503 and "lost the PostgreSQL inventory" in first.json()["error"]
        assert time.monotonic() - started < 4.0
        started = time.monotonic()
        again = client.get("/api/runs")
        assert again.status_code == 503 and time.monotonic() - started < 1.0  # at once
        own_server.start()
        deadline = time.monotonic() + 20
        while client.get("/api/tags").status_code != 200:
            assert time.monotonic() < deadline, "the map did not recover after the server came back"
            time.sleep(0.5)
    inv.close()
    assert "Traceback" not in capfd.readouterr().err


def test_a_server_lost_mid_run_is_one_line_and_no_pool_chatter(own_server, capfd):
    from tests.inventory.test_store import _estimate

    inv = Inventory(own_server.new_database())
    run = inv.start_run("simulate")
    inv.record(run, 0, [_estimate("A", 1.0)])
    own_server.stop()
    with pytest.raises(InputDataError, match=r"lost the PostgreSQL inventory") as info:
        inv.record(run, 1, [_estimate("A", 1.1)])
    assert "\n" not in str(info.value)
    started = time.monotonic()
    with pytest.raises(InputDataError, match=r"still unreachable"):
        inv.record(run, 2, [_estimate("A", 1.2)])  # the next step's write: at once, not 30 s
    assert time.monotonic() - started < 1.0
    time.sleep(2.5)  # the pool tries to reconnect in the background meanwhile
    inv.close()
    assert capfd.readouterr().err == ""


def test_a_server_restarted_mid_run_loses_no_scan_of_it(own_server, capfd):
    """pg_ctl restart between two scans: the scan it missed goes in with the next (issue 38)."""
    from rlsar.inventory import InventoryRecorder
    from tests.inventory.test_store import _estimate

    inv = Inventory(own_server.new_database())
    run = inv.start_run("run")
    recorder = InventoryRecorder(inv, run)

    def scan(step):
        recorder(type("Event", (), {"step": step, "estimates": (_estimate("A", 1.0 + step / 10,
                                                                          converged=step == 4),)})())

    scan(0)
    own_server.stop()
    scan(1)  # the server is down: this scan waits
    assert recorder.error is not None and len(recorder.pending) == 1
    own_server.start()
    deadline = time.monotonic() + 20
    step = 2
    while recorder.pending or step < 5:  # later scans, until the pool is back and all went in
        assert time.monotonic() < deadline, recorder.error
        scan(step)
        step += 1
        time.sleep(0.5)
    inv.finish_run(run, [_estimate("A", 1.4)])
    steps = sorted(r["step"] for r in inv.history("A"))
    assert steps == list(range(step)), steps
    assert [t.epc for t in inv.tags() if t.localized] == ["A"]
    inv.close()
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.parametrize("tries", [4, 1])
def test_a_write_chosen_as_a_deadlocks_victim_is_run_again_and_named_if_it_fails(
        postgres_server, monkeypatch, tries):
    """A real deadlock against another client; PostgreSQL rolls the inventory's write back."""
    import threading

    import psycopg

    from rlsar.inventory import engines
    from tests.inventory.test_store import _estimate

    monkeypatch.setattr(engines, "CONFLICT_TRIES", tries)
    url = postgres_server.new_database()
    inv = Inventory(url)
    run = inv.start_run("run")
    inv.record(run, 0, [_estimate("A", 1.0, converged=False)])
    other = psycopg.connect(url)
    other.execute("SET deadlock_timeout = '20s'")  # the inventory's backend detects it first
    other.execute("UPDATE placements SET last_run = last_run WHERE epc = 'A'")
    outcome: list = []

    def write():  # locks tags 'A', then waits for placements 'A', which the other client holds
        try:
            inv.record(run, 1, [_estimate("A", 1.0, converged=False)])
            outcome.append("written")
        except InputDataError as exc:
            outcome.append(str(exc))

    writer = threading.Thread(target=write)
    writer.start()
    watch = psycopg.connect(url, autocommit=True)
    deadline = time.monotonic() + 10
    while not watch.execute("SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock'"
                            ).fetchone()[0]:
        assert time.monotonic() < deadline, "the write never waited for the other client"
        time.sleep(0.05)
    other.execute("UPDATE tags SET label = label WHERE epc = 'A'")  # the cycle: PostgreSQL ends it
    other.commit()
    writer.join(timeout=30)
    watch.close()
    other.close()
    steps = sorted(r["step"] for r in inv.history("A"))
    inv.close()
    if tries > 1:
        assert outcome == ["written"] and steps == [0, 1]
    else:
        assert "a deadlock with another writer" in outcome[0] and "tried 1 times" in outcome[0]
        assert "lost the PostgreSQL" not in outcome[0] and steps == [0]
