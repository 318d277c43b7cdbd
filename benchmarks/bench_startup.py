"""Start-up of the command: `rlsar --help` and `import rlsar.cli`, this tree against a revision.

    python benchmarks/bench_startup.py [REV]     # REV: the revision to compare with (HEAD)

Both trees run with the same interpreter and the same installed libraries, in
alternation, so that the machine's noise falls on both alike; the table gives
the median and the fastest of N runs and which heavy libraries each import loads.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = 9
HEAVY = ("numba", "pyarrow", "matplotlib", "torch", "rerun", "gymnasium", "scipy", "zmq", "serial")


def _time(src: Path, code: str) -> float:
    env = {"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"}
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
    return time.perf_counter() - started


def _loaded(src: Path) -> list[str]:
    code = f"import sys, rlsar.cli; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], env={"PYTHONPATH": str(src)},
                         capture_output=True, text=True, check=True).stdout.strip()
    return out.split(",") if out else []


def main() -> None:
    rev = sys.argv[1] if len(sys.argv) > 1 else "HEAD"
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), rev],
                       check=True, capture_output=True)
        try:
            trees = {f"{rev}": old / "src", "this tree": ROOT / "src"}
            help_code = "from rlsar.cli import main; main(['--help'])"
            times: dict[str, dict[str, list[float]]] = {t: {"help": [], "import": []} for t in trees}
            for _ in range(RUNS):
                for name, src in trees.items():
                    times[name]["help"].append(_time(src, help_code))
                    times[name]["import"].append(_time(src, "import rlsar.cli"))
            print("| tree | `rlsar --help` median / fastest [s] | `import rlsar.cli` median / "
                  "fastest [s] | heavy libraries loaded by `import rlsar.cli` |")
            print("|---|---|---|---|")
            for name, src in trees.items():
                h, i = times[name]["help"], times[name]["import"]
                print(f"| {name} | {statistics.median(h):.2f} / {min(h):.2f} | "
                      f"{statistics.median(i):.2f} / {min(i):.2f} | "
                      f"{', '.join(_loaded(src)) or 'none'} |")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           capture_output=True)


if __name__ == "__main__":
    main()
