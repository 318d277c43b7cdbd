"""Shrink the results.json files kept in docs/ to what their tables are made from.

    python tools/compact_results.py [--keep-coverage] FILE [FILE ...]

Each round keeps its summary, its per-tag errors, its curve and its final
per-tag scores; the per-scan rows (``metrics``, the DoP and aperture of
Fig. 5-1, and ``coverage``, the region score after every scan) are dropped
and every number is rounded to 0.1 mm (4 decimals), which no table of
docs/results.md resolves. ``--keep-coverage`` keeps the per-scan region
scores, which the region tables of docs/results.md are made from. ``rlsar evaluate`` with the command in the
file's section regenerates the whole file.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

DIGITS = 4


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, DIGITS)
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def compact(path: Path, keep_coverage: bool = False) -> tuple[int, int]:
    """Rewrite ``path`` compacted; its size before and after [B]."""
    before = path.stat().st_size
    data = json.loads(path.read_text())
    for r in data.get("results", []):
        r["metrics"] = []  # the key stays: RoundResult reads it back
        if not keep_coverage:
            r["coverage"] = []
    path.write_text(json.dumps(_rounded(data), separators=(",", ":")) + "\n")
    return before, path.stat().st_size


def main() -> None:
    total = [0, 0]
    keep = "--keep-coverage" in sys.argv[1:]
    for name in (a for a in sys.argv[1:] if a != "--keep-coverage"):
        before, after = compact(Path(name), keep)
        total[0] += before
        total[1] += after
        print(f"{name}: {before / 1e6:.2f} -> {after / 1e6:.2f} MB")
    print(f"all: {total[0] / 1e6:.1f} -> {total[1] / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
