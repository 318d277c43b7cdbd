"""The inventory on both engines: the same tests on SQLite and on a real PostgreSQL server."""

import re
import sqlite3
import subprocess
import sys
import time

import pytest

from rlsar.cli import main
from rlsar.errors import InputDataError
from rlsar.inventory import SCHEMA_V1, SCHEMA_VERSION, Inventory, InventoryRecorder
from rlsar.sar.localizer import TagEstimate


def _estimate(epc, x, converged=True, y=1.0):
    return TagEstimate(epc, (x, y, 0.5), (0.2, 0.2, 0.4), 0.05, converged, 100, 100, (0.2, 0.2, 0.4))


def _raw(target):
    """A plain connection to the database behind ``target``, for what the tests do behind its back."""
    if target.startswith("postgresql://"):
        import psycopg

        return psycopg.connect(target, autocommit=True)
    return sqlite3.connect(target, isolation_level=None)


def test_round_trip_moved_flag_history_and_export(inventory_target, tmp_path):
    inv = Inventory(inventory_target)
    run = inv.start_run("simulate", planner="random", store="store-7", track="aisle-3")
    inv.record(run, 0, [_estimate("A", 1.0), _estimate("B", 2.0, converged=False)])
    inv.record(run, 1, [_estimate("A", 1.0), _estimate("B", 2.0)])
    assert inv.finish_run(run, [_estimate("A", 1.0), _estimate("B", 2.0)]) == []
    run2 = inv.start_run("simulate", store="store-7", track="aisle-3")
    moved = inv.finish_run(run2, [_estimate("A", 1.05), _estimate("B", 2.6)])
    assert moved == ["B"]
    tags = {t.epc: t for t in inv.tags()}
    assert tags["B"].moved and not tags["A"].moved and tags["B"].x == pytest.approx(2.6)
    assert tags["B"].track == "aisle-3" and tags["B"].region == pytest.approx((0.2, 0.2, 0.4))
    assert [t.epc for t in inv.tags(store="store-7", track="aisle-3")] == ["A", "B"]
    hist = inv.history("B")
    assert [h["step"] for h in hist] == [0, 1] and [h["converged"] for h in hist] == [0, 1]
    assert {h["track"] for h in hist} == {"aisle-3"}  # finish_run alone stores no estimates
    assert {h["store"] for h in hist} == {"store-7"}  # one word for the store, everywhere
    from rlsar.inventory.export import estimate_rows, write_csv

    header, table = estimate_rows(inv)
    assert len(table) == 4
    write_csv(tmp_path / "e.csv", header, table)
    import csv

    with open(tmp_path / "e.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[-3:] == ["store", "track", "label"] and rows[0]["store"] == "store-7"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", rows[0]["time"]), rows[0]["time"]
    assert all(len(r["x"].split(".")[-1]) <= 3 for r in rows)  # to the millimetre
    runs = inv.runs()
    assert [r["id"] for r in runs] == [run2, run] and all(r["finished_at"] for r in runs)
    assert {r["store"] for r in runs} == {"store-7"}
    assert inv.schema_version == SCHEMA_VERSION
    inv.close()


def _database_at(target, version):
    """The database behind ``target`` rebuilt empty at an older schema version; a raw connection."""
    from rlsar.inventory.schema import MIGRATIONS

    inv = Inventory(target)
    id_column = inv.engine.id_column
    inv.close()
    raw = _raw(target)
    for table in ("moves", "placements", "estimates", "tags", "runs", "meta"):
        raw.execute(f"DROP TABLE {table}")
    for script in (SCHEMA_V1, *(MIGRATIONS[v] for v in range(2, version + 1))):
        for statement in script.format(id=id_column).split(";"):
            if statement.strip():
                raw.execute(statement)
    raw.execute(f"INSERT INTO meta VALUES ('schema_version', '{version}')")
    return raw


def test_an_older_database_is_migrated_and_a_newer_one_refused(inventory_target):
    raw = _database_at(inventory_target, 1)
    raw.execute("INSERT INTO tags (epc, first_seen, last_seen) VALUES ('X', 1, 1)")
    inv = Inventory(inventory_target)  # version 1 → 4: the region, the store, then placements
    assert inv.schema_version == SCHEMA_VERSION and [t.epc for t in inv.tags()] == ["X"]
    run = inv.start_run("simulate", store="s", track="t")
    inv.finish_run(run, [_estimate("X", 1.0)])
    assert {(t.store, t.track, t.localized) for t in inv.tags()} == {("default", "default", False),
                                                                     ("s", "t", True)}
    inv.close()
    raw.execute("UPDATE meta SET value='99'")
    raw.close()
    with pytest.raises(InputDataError, match="newer than this rlsar"):
        Inventory(inventory_target)


def test_a_damaged_meta_table_is_one_line(inventory_target):
    Inventory(inventory_target).close()
    raw = _raw(inventory_target)
    raw.execute("UPDATE meta SET value='two' WHERE key='schema_version'")
    raw.close()
    with pytest.raises(InputDataError, match="meta table is damaged"):
        Inventory(inventory_target)


def test_a_writer_lock_held_too_long_is_one_line_and_the_session_goes_on(inventory_target,
                                                                          monkeypatch):
    import rlsar.inventory.engines as engines

    monkeypatch.setattr(engines, "LOCK_WAIT_S", 0.3)
    inv = Inventory(inventory_target)
    run = inv.start_run("simulate")
    holder = _raw(inventory_target)
    if inventory_target.startswith("postgresql://"):  # another process writing, and not letting go
        holder.autocommit = False
        holder.execute("LOCK TABLE estimates IN EXCLUSIVE MODE")
    else:
        holder.execute("BEGIN IMMEDIATE")
    estimate = _estimate("A", 1.0)
    with pytest.raises(InputDataError, match="stayed busy for 0 s"):
        inv.record(run, 0, [estimate])
    recorder = InventoryRecorder(inv, run)
    recorder(type("Event", (), {"step": 1, "estimates": (estimate,)})())  # no exception
    assert recorder.error is not None and "busy" in recorder.error
    holder.rollback() if inventory_target.startswith("postgresql://") else holder.execute("ROLLBACK")
    holder.close()
    inv.record(run, 2, [estimate])  # the lock gone, writing works again
    assert len(inv.history("A")) == 1
    recorder(type("Event", (), {"step": 3, "estimates": (estimate,)})())
    assert recorder.error is None and recorder.pending == []  # the waiting scan 1 went in first
    assert sorted(r["step"] for r in inv.history("A")) == [1, 2, 3]
    inv.close()


def test_three_processes_opening_a_new_database_at_once_all_succeed(inventory_target, tmp_path):
    code = "import sys; from rlsar.inventory import Inventory; print(Inventory(sys.argv[1]).schema_version)"
    targets = [inventory_target] if inventory_target.startswith("postgresql://") else \
        [str(tmp_path / f"new{attempt}.sqlite") for attempt in range(4)]
    for target in targets:
        procs = [subprocess.Popen([sys.executable, "-c", code, target], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for _ in range(3)]
        outs = [p.communicate(timeout=120) for p in procs]
        assert [p.returncode for p in procs] == [0, 0, 0], [err for _, err in outs]
        assert [out.strip() for out, _ in outs] == [str(SCHEMA_VERSION)] * 3


WRITER = """
import sys, time
from rlsar.inventory import Inventory
from rlsar.sar.localizer import TagEstimate
target, worker, scans = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
inv = Inventory(target)
run = inv.start_run("simulate", store="store-%d" % (worker % 2), track="track-%d" % worker)
for step in range(scans):
    estimates = [TagEstimate("W%d-T%d" % (worker, k), (1.0 + 0.01 * step, 1.0, 0.5), (0.2, 0.2, 0.4),
                             0.05, step == scans - 1, 10, 10, (0.2, 0.2, 0.4)) for k in range(5)]
    inv.record(run, step, estimates)
inv.finish_run(run, estimates, total_distance_m=float(worker), all_converged=True)
inv.close()
"""


def _has_run(target, track):
    inv = Inventory(target, readonly=True)
    try:
        return any(r["track"] == track for r in inv.runs())
    finally:
        inv.close()


def test_concurrent_writers_lose_nothing_and_a_killed_run_stays_unfinished(inventory_target):
    Inventory(inventory_target).close()
    writers, scans = 4, 20
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, inventory_target, str(w), str(scans)],
                              stderr=subprocess.PIPE, text=True) for w in range(writers)]
    killed = subprocess.Popen([sys.executable, "-c", WRITER, inventory_target, "9", "100000"],
                              stderr=subprocess.PIPE, text=True)
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    deadline = time.monotonic() + 60  # the killed writer has its run open and is writing
    while not _has_run(inventory_target, "track-9"):
        assert time.monotonic() < deadline and killed.poll() is None, "the killed writer never began"
        time.sleep(0.1)
    killed.kill()
    killed.communicate(timeout=30)
    inv = Inventory(inventory_target, readonly=True)
    runs = inv.runs()
    finished = [r for r in runs if r["finished_at"] is not None]
    assert len(finished) == writers and len(runs) == writers + 1
    (unfinished,) = [r for r in runs if r["finished_at"] is None]
    assert unfinished["track"] == "track-9"
    raw = _raw(inventory_target)
    per_run = dict(raw.execute("SELECT run_id, COUNT(*) FROM estimates GROUP BY run_id").fetchall())
    steps = dict(raw.execute("SELECT run_id, COUNT(DISTINCT step) FROM estimates "
                             "GROUP BY run_id").fetchall())
    raw.close()
    for r in finished:  # every scan arrived, whole: five estimates per scan
        assert per_run[r["id"]] == 5 * scans and steps[r["id"]] == scans
    assert per_run.get(unfinished["id"], 0) % 5 == 0  # the killed run: no scan half-written
    assert len([t for t in inv.tags() if t.converged_at is not None]) == 5 * writers
    inv.close()


SHARED_WRITER = """
import sys
from rlsar.inventory import Inventory
from rlsar.sar.localizer import TagEstimate
target, worker = sys.argv[1], int(sys.argv[2])
inv = Inventory(target)
epcs = ["SHARED-%02d" % k for k in range(12)]
if worker % 2:
    epcs.reverse()  # a scene's order, not the EPCs'
for run_index in range(30):
    run = inv.start_run("simulate", store="s", track="track-%d" % worker)
    for step in range(3):
        estimates = [TagEstimate(e, (1.0, 1.0, 0.5), (0.2, 0.2, 0.4), 0.05, step == 2, 10, 10,
                                 (0.2, 0.2, 0.4)) for e in epcs]
        inv.record(run, step, estimates)
    inv.finish_run(run, estimates, total_distance_m=1.0, all_converged=True)
inv.close()
"""


def test_writers_on_other_tracks_sharing_items_never_deadlock(inventory_target):
    """The same items heard from four tracks, their estimates in opposite orders: 4 writers × 30 runs."""
    Inventory(inventory_target).close()
    procs = [subprocess.Popen([sys.executable, "-c", SHARED_WRITER, inventory_target, str(w)],
                              stderr=subprocess.PIPE, text=True) for w in range(4)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, errors
    inv = Inventory(inventory_target, readonly=True)
    runs = inv.runs()
    assert len(runs) == 4 * 30 and all(r["finished_at"] is not None for r in runs)
    assert len([t for t in inv.tags() if t.converged_at is not None]) == 12 * 4  # 12 items, 4 tracks
    inv.close()
    raw = _raw(inventory_target)
    per_run = raw.execute("SELECT run_id, COUNT(*), COUNT(DISTINCT step) FROM estimates "
                          "GROUP BY run_id").fetchall()
    raw.close()
    assert len(per_run) == 4 * 30 and {(n, k) for _, n, k in per_run} == {(12 * 3, 3)}  # no scan lost


def test_a_run_that_ended_early_is_recorded_so_and_keeps_what_it_localized(inventory_target):
    inv = Inventory(inventory_target)
    done, cut = inv.start_run("simulate", track="a"), inv.start_run("run", track="b")
    inv.finish_run(done, [_estimate("A", 1.0)], total_distance_m=3.0, all_converged=True)
    inv.finish_run(cut, [_estimate("B", 2.0)], total_distance_m=1.2, all_converged=False,
                   aborted="edge tcp://pi:5555: silent for 5 s")
    runs = {r["id"]: r for r in inv.runs()}
    assert runs[done]["aborted"] is None and runs[cut]["aborted"].startswith("edge tcp://pi:5555")
    assert {t.epc for t in inv.tags() if t.localized} == {"A", "B"}
    inv.close()


KILLED_WRITER = """
import sys, time
from rlsar.inventory import Inventory
from rlsar.sar.localizer import TagEstimate
inv = Inventory(sys.argv[1])
run = inv.start_run("run", track="aisle-1")
for step in range(3):  # two of three tags converge at step 1; then the process is killed
    inv.record(run, step, [TagEstimate(e, (1.0 + k, 1.0, 0.5), (0.2, 0.2, 0.4), 0.05,
                                       step >= 1 and e != "C", 10, 10, (0.2, 0.2, 0.4))
                           for k, e in enumerate("ABC")])
print("recorded", flush=True)
time.sleep(600)
"""


def test_a_killed_run_keeps_the_tags_it_localized(inventory_target):
    """kill -9 after some tags converged: their places stand, the run stays unfinished (issue 38)."""
    Inventory(inventory_target).close()
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, inventory_target],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "recorded", proc.stderr.read()
    proc.kill()
    proc.communicate(timeout=30)
    inv = Inventory(inventory_target, readonly=True)
    placed = {t.epc: t for t in inv.tags()}
    (run,) = inv.runs()
    inv.close()
    assert run["finished_at"] is None
    assert placed["A"].localized and placed["A"].x == pytest.approx(1.0)
    assert placed["B"].localized and not placed["C"].localized


def test_a_full_sqlite_disk_is_named_as_full_and_the_scan_waits(tmp_path):
    """SQLite's own SQLITE_FULL (a page limit stands in for the disk): not "read-only"."""
    inv = Inventory(tmp_path / "inv.sqlite")
    run = inv.start_run("run")
    recorder = InventoryRecorder(inv, run)
    pages = inv.engine.db.execute("PRAGMA page_count").fetchone()[0]
    inv.engine.db.execute(f"PRAGMA max_page_count = {pages}")
    many = tuple(_estimate(f"E{k:04d}", 1.0) for k in range(400))
    recorder(type("Event", (), {"step": 0, "estimates": many})())
    assert "the disk is full" in recorder.error and "read-only" not in recorder.error
    assert len(recorder.pending) == 1
    inv.engine.db.execute("PRAGMA max_page_count = 1073741823")  # space again
    recorder(type("Event", (), {"step": 1, "estimates": many})())
    assert recorder.error is None and len(inv.history("E0000")) == 2
    inv.close()


def test_inventory_commands_read_a_postgresql_database(postgres_server, capsys):
    url = postgres_server.new_database()
    inv = Inventory(url)
    run = inv.start_run("simulate", store="s", track="t")
    inv.record(run, 0, [_estimate("A", 1.0)])
    inv.finish_run(run, [_estimate("A", 1.0)])
    inv.close()
    assert main(["inventory", "list", "--db", url]) == 0
    assert "A" in capsys.readouterr().out
    assert main(["inventory", "show", "A", "--db", url]) == 0
    assert main(["inventory", "export", "--csv", "-", "--db", url]) == 0
    assert capsys.readouterr().out.count("\n") >= 3


def test_an_unreachable_postgresql_server_is_one_line(capsys):
    assert main(["inventory", "list", "--db", "postgresql://nobody:secret@127.0.0.1:9/none"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot connect" in err and "secret" not in err
@pytest.fixture
def read_only_folder(tmp_path):
    """A folder and its files that this process cannot write: ``chattr +i`` as root, mode 0555 else."""
    import os
    import shutil
    import subprocess

    folder = tmp_path / "archive"
    folder.mkdir()

    def lock():
        files = [str(p) for p in folder.iterdir()]
        if os.geteuid() != 0:
            for f in files:
                os.chmod(f, 0o444)
            os.chmod(folder, 0o555)
            return
        if shutil.which("chattr") is None:
            pytest.skip("running as root without chattr: no way to make a file read-only to root")
        done = subprocess.run(["chattr", "+i", *files, str(folder)], capture_output=True)
        if done.returncode != 0:
            pytest.skip(f"this filesystem has no immutable flag ({done.stderr.decode().strip()})")

    yield folder, lock
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", *map(str, folder.iterdir()), str(folder)], capture_output=True)
    else:
        os.chmod(folder, 0o755)


def test_a_read_only_inventory_can_be_listed_shown_and_exported(read_only_folder, capsys):
    folder, lock = read_only_folder
    db = folder / "inv.sqlite"
    inv = Inventory(db)
    run = inv.start_run("simulate")
    estimate = TagEstimate("A", (1.0, 1.0, 0.5), (0.1, 0.1, 0.2), 0.05, True, 10, 10, (0.1, 0.1, 0.2))
    inv.record(run, 0, [estimate])
    inv.finish_run(run, [estimate])
    inv.close()
    before = db.read_bytes()
    lock()  # a read-only mount, an archived copy: the folder and the file
    with pytest.raises(sqlite3.OperationalError):
        sqlite3.connect(db).execute("CREATE TABLE probe (x)")  # truly not writable, even by root
    for args in (["inventory", "list"], ["inventory", "show", "A"], ["inventory", "export", "--csv", "-"]):
        assert main([*args, "--db", str(db)]) == 0, args
    out = capsys.readouterr().out
    assert out.count("1.00") >= 3 and "run_id,epc" in out
    assert db.read_bytes() == before and sorted(p.name for p in folder.iterdir()) == ["inv.sqlite"]


def test_listing_a_missing_inventory_is_one_line_and_creates_nothing(tmp_path, capsys):
    db = tmp_path / "nowhere" / "inv.sqlite"
    assert main(["inventory", "list", "--db", str(db)]) == 2


def _make_read_only(path):
    """Make a file unwritable, even for root (the immutable attribute); False where neither works."""
    import os

    path.chmod(0o444)
    if os.geteuid() == 0:
        made = subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0
        return made and not os.access(path, os.W_OK) or _unwritable(path)
    return True


def _unwritable(path):
    try:
        with open(path, "ab"):
            return False
    except OSError:
        return True


def test_a_read_only_inventory_says_read_only_not_busy(tmp_path):
    target = tmp_path / "inv.sqlite"
    Inventory(target).close()
    if not _make_read_only(target):
        pytest.skip("cannot make a file read-only here (root without chattr)")
    try:
        with pytest.raises(InputDataError, match=r"inv.sqlite: the inventory cannot be written here: "
                                                 r"the file or its folder is read-only .*--no-db"):
            inv = Inventory(target)
            inv.start_run("simulate")
    finally:
        subprocess.run(["chattr", "-i", str(target)], capture_output=True)
        target.chmod(0o644)


def test_an_inventory_whose_folder_cannot_be_made_is_one_line(tmp_path):
    (tmp_path / "a-file").write_text("")
    with pytest.raises(InputDataError, match=r"cannot make the inventory's folder \(a file of that "
                                             r"name is in the way\)"):
        Inventory(tmp_path / "a-file" / "inv.sqlite")


def test_moved_stays_until_a_later_run_confirms_the_place_or_someone_acknowledges(inventory_target):
    inv = Inventory(inventory_target)
    for x in (2.0, 2.6):  # B moves 0.6 m between two runs
        run = inv.start_run("simulate", store="store-7", track="aisle-3")
        inv.finish_run(run, [_estimate("A", 1.0), _estimate("B", x)])
    assert {t.epc for t in inv.tags() if t.moved} == {"B"}
    run = inv.start_run("simulate", store="store-7", track="aisle-3")
    inv.finish_run(run, [_estimate("A", 1.0)])  # a run that does not converge B changes nothing
    assert {t.epc for t in inv.tags() if t.moved} == {"B"}
    run = inv.start_run("simulate", store="store-7", track="aisle-3")
    inv.finish_run(run, [_estimate("B", 2.61)])  # B found where it moved to: the move is confirmed
    assert not any(t.moved for t in inv.tags())
    run = inv.start_run("simulate", store="store-7", track="aisle-3")
    assert inv.finish_run(run, [_estimate("A", 0.2)]) == ["A"]
    assert inv.acknowledge(["A", "B"]) == ["A"] and not any(t.moved for t in inv.tags())
    inv.close()


def test_inventory_ack_clears_a_moved_tag_and_refuses_an_unknown_one(tmp_path, capsys):
    db = str(tmp_path / "inv.sqlite")
    inv = Inventory(db)
    for x in (2.0, 2.6):
        run = inv.start_run("simulate")
        inv.finish_run(run, [_estimate("B", x)])
    inv.close()
    assert main(["inventory", "ack", "B", "--db", db]) == 0
    assert "B: acknowledged, no longer moved" in capsys.readouterr().out
    assert not Inventory(db, readonly=True).tags()[0].moved
    assert main(["inventory", "ack", "B", "--db", db, "--store", "elsewhere"]) == 2
    assert "no tag B in the inventory on elsewhere / *" in capsys.readouterr().err
    assert main(["inventory", "ack", "NOPE", "--db", db]) == 2
    assert "no tag NOPE in the inventory" in capsys.readouterr().err


def test_a_position_belongs_to_the_track_that_measured_it(inventory_target):
    inv = Inventory(inventory_target)
    run = inv.start_run("simulate", store="store-7", track="aisle-3")
    inv.record(run, 0, [_estimate("A", 1.0), _estimate("B", 2.0, converged=False)])
    inv.finish_run(run, [_estimate("A", 1.0), _estimate("B", 2.0, converged=False)])
    run = inv.start_run("simulate", store="store-7", track="aisle-4")  # localizes nothing it hears
    inv.record(run, 0, [_estimate("A", 0.4, converged=False)])
    inv.finish_run(run, [_estimate("A", 0.4, converged=False)])
    aisle3 = {t.epc: t for t in inv.tags("store-7", "aisle-3")}
    aisle4 = {t.epc: t for t in inv.tags("store-7", "aisle-4")}
    assert aisle3["A"].localized and aisle3["A"].x == pytest.approx(1.0)
    assert not aisle3["B"].localized and aisle3["B"].x is None  # seen, never localized there
    assert set(aisle4) == {"A"} and not aisle4["A"].localized and aisle4["A"].x is None
    run = inv.start_run("simulate", store="store-7", track="aisle-4")
    assert inv.finish_run(run, [_estimate("A", 2.5)]) == []  # another frame: not a move
    assert inv.tags("store-7", "aisle-3")[0].x == pytest.approx(1.0)
    assert inv.tags("default") == []
    inv.close()


def test_a_move_is_an_event_with_both_places_until_confirmed_acknowledged_or_moved_again(
        inventory_target):
    inv = Inventory(inventory_target)
    runs = []
    for x in (2.0, 2.6):
        runs.append(inv.start_run("simulate", store="s", track="t"))
        inv.finish_run(runs[-1], [_estimate("B", x)])
    (move,) = inv.moves("s", "t")
    assert (move.from_run, move.to_run) == tuple(runs) and move.cleared_at is None
    assert move.from_position == pytest.approx((2.0, 1.0, 0.5))
    assert move.to_position == pytest.approx((2.6, 1.0, 0.5))
    assert inv.moves("s", "other") == [] and inv.moves("elsewhere") == []  # per store and track
    runs.append(inv.start_run("simulate", store="s", track="t"))
    assert inv.finish_run(runs[-1], [_estimate("B", 3.4)]) == ["B"]  # moved again
    first, second = inv.moves("s", "t", open_only=False)[::-1]
    assert first.cleared_by == "moved again" and second.cleared_at is None
    assert second.from_position[0] == pytest.approx(2.6) and inv.tags()[0].move == second
    runs.append(inv.start_run("simulate", store="s", track="t"))
    inv.finish_run(runs[-1], [_estimate("B", 3.45)])
    assert inv.moves("s", "t") == [] and not inv.tags()[0].moved
    assert inv.moves("s", "t", open_only=False)[0].cleared_by == f"run {runs[-1]}"
    runs.append(inv.start_run("simulate", store="s", track="t"))
    inv.finish_run(runs[-1], [_estimate("B", 1.0)])
    assert inv.acknowledge(["B"], "s", "other") == [] and inv.tags()[0].moved
    assert inv.acknowledge(["B"], "s", "t") == ["B"] and not inv.tags()[0].moved
    assert inv.moves("s", "t", open_only=False)[0].cleared_by == "ack"
    inv.close()


def test_a_schema_3_database_keeps_its_positions_and_moved_flags(inventory_target):
    """Version 3 kept one row per tag with its position and a moved flag; 4 makes places and moves."""
    raw = _database_at(inventory_target, 3)
    raw.execute("INSERT INTO runs (started_at, command, site, track) VALUES (1, 'simulate', 'st', 'tr')")
    raw.execute("INSERT INTO tags (epc, first_seen, last_seen, x, y, z, cx, cy, cz, converged_at, "
                "moved, moved_at, site, track, label) VALUES ('M', 1, 5, 1.5, 0.5, 0.2, 0.1, 0.1, "
                "0.2, 5, 1, 5, 'st', 'tr', 'mug'), ('Q', 1, 2, NULL, NULL, NULL, NULL, NULL, NULL, "
                "NULL, 0, NULL, NULL, NULL, NULL)")
    raw.close()
    inv = Inventory(inventory_target)
    tags = {t.epc: t for t in inv.tags()}
    assert (tags["M"].store, tags["M"].track, tags["M"].label) == ("st", "tr", "mug")
    assert tags["M"].x == pytest.approx(1.5) and tags["M"].moved
    assert tags["M"].move.to_position == pytest.approx((1.5, 0.5, 0.2))
    assert tags["M"].move.from_position == (None, None, None)  # schema 3 did not keep it
    assert (tags["Q"].store, tags["Q"].localized) == ("default", False)
    assert inv.runs()[0]["store"] == "st"
    inv.close()


def test_the_change_stamp_moves_with_every_scan_run_and_move(inventory_target):
    inv = Inventory(inventory_target)
    stamps = [inv.change_stamp()]
    run = inv.start_run("simulate")
    stamps.append(inv.change_stamp())
    inv.record(run, 0, [_estimate("A", 1.0)])
    stamps.append(inv.change_stamp())
    inv.finish_run(run, [_estimate("A", 1.0)])
    stamps.append(inv.change_stamp())
    run = inv.start_run("simulate")
    inv.finish_run(run, [_estimate("A", 2.0)])
    stamps.append(inv.change_stamp())
    inv.acknowledge(["A"])
    stamps.append(inv.change_stamp())
    assert len(set(stamps)) == len(stamps) and inv.change_stamp() == stamps[-1]
    inv.close()


def test_an_item_the_tracks_latest_runs_did_not_hear_is_missing_and_listed_first(inventory_target,
                                                                                 tmp_path, capsys):
    """Missing: localized on a track before, not heard by its latest complete runs."""
    import csv
    import json

    inv = Inventory(inventory_target)

    def run(estimates, track="aisle-3", aborted=None):
        run_id = inv.start_run("simulate", store="store-7", track=track)
        inv.record(run_id, 0, estimates)
        inv.finish_run(run_id, estimates, aborted=aborted)

    def states(**kwargs):
        return {(t.epc, t.track): t.state for t in inv.tags(**kwargs)}

    run([_estimate("A", 1.0), _estimate("B", 2.0), _estimate("S", 2.5, converged=False)])
    assert states() == {("A", "aisle-3"): "localized", ("B", "aisle-3"): "localized",
                        ("S", "aisle-3"): "seen"}
    run([_estimate("A", 1.0)])  # B was taken away; S, never localized, is not missing
    assert states() == {("A", "aisle-3"): "localized", ("B", "aisle-3"): "missing",
                        ("S", "aisle-3"): "seen"}
    assert states(missing_after=2)[("B", "aisle-3")] == "localized"  # one run may miss a tag
    run([], aborted="the edge fell silent")  # a run cut short proves nothing about B or A
    run([_estimate("B", 2.0)], track="aisle-4")  # B heard on another track: missing on this one
    assert states()[("A", "aisle-3")] == "localized"
    assert states()[("B", "aisle-3")] == "missing" and states()[("B", "aisle-4")] == "localized"
    run([_estimate("A", 1.0)])
    assert states(missing_after=2)[("B", "aisle-3")] == "missing"
    inv.close()
    # the command line: missing items first, the state and the last heard time in the JSON too
    assert main(["inventory", "list", "--db", inventory_target, "--track", "aisle-3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:2] == ["B", "-"] and "MISSING" in lines[1] and " ago" in lines[1]
    assert main(["inventory", "list", "--db", inventory_target, "--json", "-"]) == 0
    listed = {(t["epc"], t["track"]): t for t in json.loads(capsys.readouterr().out)["tags"]}
    assert listed[("B", "aisle-3")]["state"] == "missing" and listed[("B", "aisle-3")]["missing"]
    assert listed[("B", "aisle-3")]["last_heard_iso"].endswith("Z")
    assert main(["inventory", "list", "--db", inventory_target, "--json", "-",
                 "--missing-after", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["tags"][1]["state"] == "localized"
    out = tmp_path / "stock.csv"
    assert main(["inventory", "export", "--current", "--csv", str(out), "--db", inventory_target,
                 "--store", "store-7", "--track", "aisle-3"]) == 0
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["epc"], r["state"]) for r in rows] == [("B", "missing"), ("A", "localized"),
                                                      ("S", "seen")]
    assert rows[0]["x"] == "2.0" and rows[0]["last_heard"].endswith("Z")


def test_scans_waiting_for_a_lost_inventory_are_bounded_and_the_latest_always_waits(monkeypatch):
    from rlsar.inventory import recorder as recorder_module

    class Away:  # an inventory whose server never comes back
        def record(self, *args, **kwargs):
            raise InputDataError("postgresql://db/inventory: lost the PostgreSQL inventory")

    monkeypatch.setattr(recorder_module, "MAX_PENDING_ESTIMATES", 10)
    recorder = InventoryRecorder(Away(), 1)
    for step in range(8):  # 3 estimates a scan: at most 3 scans (9 estimates) wait
        recorder(type("Event", (), {"step": step, "estimates": tuple(
            _estimate(e, 1.0) for e in "ABC")})())
    assert [p[0] for p in recorder.pending] == [5, 6, 7] and recorder.dropped == 5
    assert "lost the PostgreSQL inventory" in recorder.error
