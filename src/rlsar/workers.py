"""Worker processes that share the machine's cores instead of fighting over them.

Evaluation rounds and training environments run one per core in processes
started by spawn (the numba thread pool does not survive a fork). Each such
process must run its numba kernels and numpy's BLAS on one thread: with the
libraries' default of one thread per core in every worker, two workers on
this 2-core machine ran at 21 steps/s each instead of 61
(docs/benchmarks.md, "training speed").
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Iterator
from multiprocessing.context import SpawnContext

ONE_THREAD = {name: "1" for name in (
    "NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


@contextlib.contextmanager
def single_threaded_children() -> Iterator[SpawnContext]:
    """A spawn context whose processes, started inside the block, use one thread each."""
    old = {k: os.environ.get(k) for k in ONE_THREAD}
    os.environ.update(ONE_THREAD)
    try:
        yield multiprocessing.get_context("spawn")
    finally:
        for key, value in old.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
