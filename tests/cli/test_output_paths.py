"""Output paths that cannot be written are refused before the run spends any time."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("args, message", [
    (["simulate", "--scene", "store", "--json", "{dir}"], "'--json': {dir}: is a folder; give a file name"),
    (["simulate", "--scene", "store", "--json", "{file}/out.json"], "{file} is a file, not a folder"),
    (["simulate", "--scene", "store", "--json", "-", "--record", "{file}"], "'--record': {file}: is a file"),
    (["evaluate", "--scene", "store", "--planners", "spiral", "--rounds", "1", "--out", "{file}"],
     "'--out': {file}: is a file; give a folder"),
    (["demo", "--out", "{file}/demo"], "{file} is a file, not a folder"),
    (["localize", "-m", "m.csv", "-f", "f.csv", "--json", "{dir}"], "is a folder; give a file name"),
    (["run", "--track", "emulator", "--reader", "sim", "--json", "x.json", "--record", "{file}"],
     "'--record': {file}: is a file"),
])
def test_an_output_that_cannot_be_written_is_one_line_and_exit_2_at_once(tmp_path, args, message):
    taken = tmp_path / "taken"
    taken.write_text("a file already\n")
    fill = {"dir": str(tmp_path), "file": str(taken)}
    no_db = ["--no-db"] if args[0] in ("simulate", "localize", "run") else []
    done = subprocess.run([sys.executable, "-m", "rlsar.cli", *[a.format(**fill) for a in args],
                           *no_db], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message.format(**fill) in lines[0], done.stderr
    assert taken.read_text() == "a file already\n" and not (tmp_path / "demo").exists()
