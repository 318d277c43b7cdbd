"""Run every benchmark in this folder with its standard arguments; write each one's output.

    python benchmarks/run_all.py [OUT] [NAME ...]      # OUT defaults to out/bench

Each benchmark runs as its own process (so one's compilation or memory never
colours another's numbers) and prints its tables; they are written to
``OUT/NAME.txt`` with the command that made them and its wall time, and
``OUT/summary.md`` lists every run. Speed is compared within each run (a fast
kernel against its numpy reference), never against a number from another day.
docs/benchmarks.md quotes these outputs.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = {  # name → arguments: the runs docs/benchmarks.md reports
    "bench_hologram": [],
    "bench_localize": [],
    "bench_simulator": [],
    "bench_binning": [],
    "bench_refine": [],
    "bench_combine": [],
    "bench_candidates": ["2"],
    "bench_env": ["600", "10"],
    "bench_scale": [],
    "bench_fanout": [],
    "bench_startup": ["HEAD"],
    "training_floor": ["200"],
}


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench")
    chosen = sys.argv[2:] or list(BENCHMARKS)
    unknown = [n for n in chosen if n not in BENCHMARKS]
    if unknown:
        print(f"run_all: unknown benchmarks {unknown} (known: {', '.join(BENCHMARKS)})",
              file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows, failed = [], 0
    for name in chosen:
        command = [sys.executable, str(HERE / f"{name}.py"), *BENCHMARKS[name]]
        shown = " ".join(["python", f"benchmarks/{name}.py", *BENCHMARKS[name]])
        print(f"run_all: {shown}", file=sys.stderr, flush=True)
        started = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        took = time.perf_counter() - started
        status = "ok" if done.returncode == 0 else f"failed ({done.returncode})"
        failed += done.returncode != 0
        (out / f"{name}.txt").write_text(f"$ {shown}\n# {status}, {took:.0f} s\n\n{done.stdout}"
                                         + (f"\n--- stderr ---\n{done.stderr}" if done.returncode
                                            else ""))
        rows.append(f"| `{shown}` | {status} | {took:.0f} |")
    (out / "summary.md").write_text("| command | status | wall [s] |\n|---|---|---|\n"
                                    + "\n".join(rows) + "\n")
    print((out / "summary.md").read_text())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
