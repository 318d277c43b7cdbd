"""Worker processes that share the machine's cores instead of fighting over them.

Evaluation rounds and training environments run one per core in processes
started by spawn (the numba thread pool does not survive a fork). Each such
process must run its numba kernels and numpy's BLAS on one thread: with the
libraries' default of one thread per core in every worker, two workers on
this 2-core machine ran at 21 steps/s each instead of 61
(docs/benchmarks.md, "training speed"). Work that outgrows one machine runs
the same functions as tasks on a Ray cluster (:func:`ray_map`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.context import SpawnContext
from typing import Any, TypeVar

from rlsar.errors import RlsarError, optional_import

T = TypeVar("T")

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


def ray_map(fn: Callable[[Any], T], jobs: Sequence[Any], address: str, *,
            progress: Callable[[int, int], None] | None = None, num_cpus: float = 1.0) -> list[T]:
    """``fn`` over ``jobs`` as tasks on the Ray cluster at ``address`` (as ``ray.init`` takes it).

    Each task runs its kernels on one thread, as the local workers do; the
    results come back in the order of ``jobs``. Ray is the ``rlsar[ray]`` extra.

    Raises:
        RlsarError: Ray is not installed, or no cluster answers at ``address``.
    """
    ray = ray_session(address)
    try:
        task = ray.remote(num_cpus=num_cpus)(fn)
        refs = [task.remote(job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending, done = list(refs), 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                results[index[ref]] = ray.get(ref)
                done += 1
                if progress:
                    progress(done, len(refs))
        return results
    finally:
        ray.shutdown()


def parallel_map(fn: Callable[[Any], T], jobs: Sequence[Any], *, workers: int | None = None,
                 ray_address: str | None = None,
                 progress: Callable[[int, int], None] | None = None) -> list[T]:
    """``fn`` over ``jobs``, results in the order of ``jobs``: on a Ray cluster, or here.

    Here, ``workers`` spawned processes (default: one per core) each run
    their kernels on one thread; one worker runs the jobs in this process.
    """
    if ray_address is not None:
        return ray_map(fn, jobs, ray_address, progress=progress)
    workers = workers or os.cpu_count() or 1
    results: list[Any] = [None] * len(jobs)
    if workers == 1:
        for i, job in enumerate(jobs):
            results[i] = fn(job)
            if progress:
                progress(i + 1, len(jobs))
        return results
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with single_threaded_children() as context, \
            ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        for done, future in enumerate(as_completed(futures)):
            results[futures[future]] = future.result()
            if progress:
                progress(done + 1, len(jobs))
    return results


def ray_session(address: str):
    """Ray, connected to the cluster at ``address``, its tasks and actors on one thread each.

    Raises:
        RlsarError: Ray is not installed, or no cluster answers at ``address``.
    """
    ray = optional_import("ray", "--ray")
    probe_ray(address)
    if ray.is_initialized():  # one cluster per call: the address given, not a previous one
        ray.shutdown()
    try:
        ray.init(address=address, log_to_driver=False, logging_level="WARNING",
                 runtime_env={"env_vars": dict(ONE_THREAD)})
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise RlsarError(f"--ray {address}: no Ray cluster there ({str(exc).splitlines()[0]})") from None
    return ray


RAY_PROBE_S = 5.0  # [s] a HOST:PORT that does not accept a connection within this is no cluster


def probe_ray(address: str) -> None:
    """Fail fast on a ``HOST:PORT`` nobody listens on (``ray.init`` may retry for minutes)."""
    import socket

    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", "ray://…": left to ray.init
    try:
        with socket.create_connection((host, int(port)), timeout=RAY_PROBE_S):
            pass
    except OSError as exc:
        raise RlsarError(f"--ray {address}: no Ray cluster there ({exc.strerror or exc})") from None
