"""A session's per-tag localization fanned out over processes here or over a Ray cluster.

Given the reads, each tag's hologram, estimate and convergence (thesis
§3.2.3–§3.2.4, eq. 3.8–3.13) depend on that tag's reads alone, so the target
set splits into shards, each localized by a :class:`~rlsar.sar.localizer.Localizer`
of its own in its own process: a scan's reads go to the shard of their EPC
and the estimates come back in the order one localizer gives them, equal to
the last bit. What couples tags is refused: ``[sar] combine = "coherent"``
fits the hopping reader's channel offsets on every tag at once (unless the
rig's table is given), and a what-if copy (:meth:`fork`) of a session whose
tags live in other processes.
"""

from __future__ import annotations

import traceback
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.errors import RlsarError
from rlsar.records import ScanLog
from rlsar.sar.estimate import TagEstimate
from rlsar.sar.localizer import Localizer
from rlsar.sar.preprocess import factorize, synchronise
from rlsar.workers import ray_session, single_threaded_children


class Shard:
    """One shard's localizer, with the calls the coordinator makes (in a worker or a Ray actor)."""

    def __init__(self, settings: Settings, targets: Sequence[str] | None) -> None:
        self.localizer = Localizer(settings, targets)
        self.fixed = targets is not None

    def add(self, epcs: Sequence[str]) -> None:
        """Make new EPCs targets of this shard, in the order given (every-EPC sessions)."""
        self.localizer.add_targets(epcs)

    def update(self, log: ScanLog, open_targets: int) -> dict[str, TagEstimate]:
        """One scan's reads of this shard's tags; every estimate of the shard, by EPC.

        ``open_targets``: the whole session's, who share the refinement's cache.
        """
        self.localizer.cache_sharers = open_targets
        return {e.epc: e for e in self.localizer.update(log)}

    def call(self, name: str, *args: Any) -> Any:
        """Any other method of the localizer (freeze, hologram, antenna_positions, nbytes)."""
        return getattr(self.localizer, name)(*args)


def _serve(conn, settings: Settings, targets: Sequence[str] | None) -> None:  # pragma: no cover - child
    """A worker process: answer the coordinator's calls on one shard until it says stop."""
    shard = Shard(settings, targets)
    while True:
        name, args = conn.recv()
        if name == "stop":
            conn.close()
            return
        try:
            conn.send(("ok", getattr(shard, name)(*args)))
        except Exception as exc:  # the coordinator raises it, with the worker's trace
            conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


class _Process:
    """A shard in a spawned process here; ``send`` then ``receive`` lets shards work at once."""

    def __init__(self, context, settings: Settings, targets: Sequence[str] | None) -> None:
        self._conn, child = context.Pipe()
        self._proc = context.Process(target=_serve, args=(child, settings, targets), daemon=True)
        self._proc.start()
        child.close()

    def send(self, name: str, *args: Any) -> None:
        try:
            self._conn.send((name, args))
        except OSError:  # a broken pipe: the worker is gone
            raise self._ended() from None

    def receive(self) -> Any:
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            raise self._ended() from None
        if status == "error":
            raise RlsarError(f"fan-out: a localizer worker failed: {value}")
        return value

    def _ended(self) -> RlsarError:
        self._proc.join(timeout=1)
        return RlsarError(f"fan-out: a localizer worker (pid {self._proc.pid}) ended "
                          f"(exit code {self._proc.exitcode})")

    def close(self) -> None:
        try:
            self._conn.send(("stop", ()))
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout=10)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()


class _Actor:
    """A shard as a Ray actor (one CPU, its kernels on one thread)."""

    def __init__(self, ray, settings: Settings, targets: Sequence[str] | None) -> None:
        self._ray = ray
        self._actor = ray.remote(num_cpus=1)(Shard).remote(settings, targets)
        self._pending: Any = None

    def send(self, name: str, *args: Any) -> None:
        self._pending = getattr(self._actor, name).remote(*args)

    def receive(self) -> Any:
        try:
            return self._ray.get(self._pending)
        except self._ray.exceptions.RayError as exc:
            raise RlsarError(f"fan-out: a Ray localizer failed: {str(exc).splitlines()[0]}") from None

    def close(self) -> None:
        self._ray.kill(self._actor)


class FannedLocalizer:
    """The :class:`Localizer` a session sees, its tags spread over ``shards`` workers.

    Args:
        settings: the run's settings.
        targets: the target set; ``None`` makes every EPC seen a target, each new
            one going to the shard that holds the fewest.
        shards: how many workers share the tags.
        ray_address: run the workers as actors on this Ray cluster instead of here.
    """

    def __init__(self, settings: Settings, targets: Iterable[str] | None, shards: int, *,
                 ray_address: str | None = None) -> None:
        if shards < 1:
            raise RlsarError(f"fan-out: at least one worker, got {shards}")
        if settings.sar.combine == "coherent" and not settings.reader.channel_offsets_rad:
            raise RlsarError('fan-out: [sar] combine = "coherent" fits the channel offsets on every '
                             "tag at once; give reader.channel_offsets_rad or run in one process")
        self.settings = settings
        self._order: list[str] = list(targets) if targets is not None else []
        self._fixed = targets is not None
        self._home: dict[str, int] = {epc: i % shards for i, epc in enumerate(self._order)}
        self._estimates: dict[str, TagEstimate] = {}
        self.unplaced_reads = 0
        self._frozen: set[str] = set()
        self._ray = None
        parts: list[list[str] | None] = [
            [e for e in self._order if self._home[e] == k] if self._fixed else None
            for k in range(shards)]
        if ray_address is not None:
            self._ray = ray_session(ray_address)
            self._shards: list[Any] = [_Actor(self._ray, settings, p) for p in parts]
        else:
            with single_threaded_children() as context:
                self._shards = [_Process(context, settings, p) for p in parts]
        empty = Localizer(settings, self._order if self._fixed else None).estimates()
        self._estimates = {e.epc: e for e in empty}

    def update(self, log: ScanLog) -> list[TagEstimate]:
        """Add one scan's reads (each to its tag's shard) and return every target's estimate."""
        _, placed = synchronise(log.reads.t, log.feedback)
        self.unplaced_reads += int(len(log.reads) - placed.sum())
        if not self._fixed and placed.any():  # new EPCs in the order one localizer takes them
            seen, _ = factorize(log.reads.epc[placed])
            new = [str(e) for e in seen.tolist() if str(e) not in self._home]
            for epc in new:
                counts = np.bincount(list(self._home.values()), minlength=len(self._shards))
                self._home[epc] = int(np.argmin(counts))
                self._order.append(epc)
            for k, shard in enumerate(self._shards):
                mine = [e for e in new if self._home[e] == k]
                if mine:
                    shard.send("add", mine)
                    shard.receive()
        shard_of = np.array([self._home.get(str(e), -1) for e in log.reads.epc.tolist()],
                            dtype=np.int64) if len(log.reads) else np.zeros(0, dtype=np.int64)
        open_targets = len(self._order) - len(self._frozen)
        for k, shard in enumerate(self._shards):
            shard.send("update", ScanLog(log.feedback, log.reads.take(shard_of == k)), open_targets)
        for shard in self._shards:
            self._estimates.update(shard.receive())
        return self.estimates()

    def estimates(self) -> list[TagEstimate]:
        """Every target's current estimate, in the order one localizer gives them."""
        return [self._estimates[epc] for epc in self._order]

    def freeze(self, epc: str) -> None:
        """Stop updating a tag (see :meth:`Localizer.freeze`)."""
        self._call(epc, "freeze", epc)
        self._frozen.add(epc)

    def hologram(self, epc: str) -> np.ndarray:
        """The global hologram P_m of a tag, fetched from its shard."""
        return self._call(epc, "hologram", epc)

    def antenna_positions(self, epc: str) -> np.ndarray:
        """Antenna positions of the reads a tag's hologram used [m], from its shard."""
        return self._call(epc, "antenna_positions", epc)

    def nbytes(self) -> int:
        """Bytes held in the shards' arrays, all together."""
        for shard in self._shards:
            shard.send("call", "nbytes")
        return sum(shard.receive() for shard in self._shards)

    def fork(self, *, detached: bool = False) -> Localizer:
        """Refused: the copy a what-if planner needs lives in other processes."""
        raise RlsarError("fan-out: a planner that imagines what-ifs (hindsight, lookahead, "
                         "training) copies the session's localizer, which lives in other "
                         "processes; run it without --fan-out")

    def close(self) -> None:
        """End every worker (and the Ray connection this made)."""
        for shard in self._shards:
            shard.close()
        self._shards = []
        if self._ray is not None:
            self._ray.shutdown()
            self._ray = None

    def __enter__(self) -> FannedLocalizer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, epc: str, name: str, *args: Any) -> Any:
        home = self._home.get(epc)
        if home is None:
            raise KeyError(epc)
        self._shards[home].send("call", name, *args)
        return self._shards[home].receive()

