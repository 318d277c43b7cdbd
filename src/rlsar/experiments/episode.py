"""One simulated closed-loop episode, as `rlsar simulate` runs it, and its JSON result."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, Settings
from rlsar.planning.registry import make_planner
from rlsar.records import LiveRecording, Scene
from rlsar.sar.localizer import TagEstimate
from rlsar.session import Listener, Session, SessionResult
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import settings_for_scene


@dataclass
class Episode:
    """A finished simulated session with the truth it can be scored against."""

    planner: str
    seed: int
    scene: Scene
    settings: Settings
    result: SessionResult

    def errors(self) -> np.ndarray:
        """Estimate minus truth per target, shape (n, 3) [m]; NaN rows where never located."""
        truth = {t.epc: (t.x, t.y, t.z) for t in self.scene.tags}
        rows = []
        for e in self.result.estimates:
            pos = e.position
            rows.append([np.nan] * 3 if pos is None else np.subtract(pos, truth[e.epc]))
        return np.array(rows, dtype=np.float64).reshape(-1, 3)

    def to_json(self) -> dict[str, Any]:
        """The result of ``rlsar simulate`` (docs/formats.md)."""
        truth = {t.epc: t for t in self.scene.tags}
        tags = []
        for e, err in zip(self.result.estimates, self.errors(), strict=True):
            t = truth[e.epc]
            entry = e.to_json()
            entry["truth"] = {"x": t.x, "y": t.y, "z": t.z}
            entry["error_m"] = None if np.isnan(err).any() else round(float(np.linalg.norm(err)), 6)
            entry["los"] = t.los
            tags.append(_order(entry))
        return {
            "planner": self.planner,
            "seed": self.seed,
            "steps": self.result.steps,
            "total_distance_m": round(self.result.distance_m, 6),
            "all_converged": self.result.all_converged,
            "tags": tags,
        }


_KEY_ORDER = ("epc", "x", "y", "z", "truth", "error_m", "converged", "cx", "cy", "cz", "dop",
              "region", "reads", "los")


def _order(entry: dict[str, Any]) -> dict[str, Any]:
    """Every key of the entry: the usual ones in a fixed order, any other after them."""
    ordered = {k: entry[k] for k in _KEY_ORDER if k in entry}
    ordered.update((k, v) for k, v in entry.items() if k not in ordered)
    return ordered


def run_episode(
    scene: Scene,
    settings: Settings,
    planner_name: str,
    seed: int,
    *,
    max_steps: int = DEFAULT_MAX_STEPS,
    listeners: Sequence[Listener] = (),
    keep_events: bool = True,
    record: str | Path | None = None,
    session_hook: Callable[[Session], None] | None = None,
    fan_out: int = 1,
    ray_address: str | None = None,
) -> Episode:
    """Simulate one session: τ_init, then planner steps (``rlsar simulate``).

    The seed fixes everything random (the reader, the planner); one seed gives
    the same episode, bit for bit. ``fan_out`` workers (here, or actors on the
    Ray cluster at ``ray_address``) share the tags' localization, with the
    same result (:mod:`rlsar.fanout`).
    """
    settings = settings_for_scene(settings, scene)
    planner = make_planner(planner_name)
    scanner_seed, planner_seed = np.random.SeedSequence(seed).spawn(2)
    scanner = SimScanner(scene, settings, rng=np.random.default_rng(scanner_seed))
    with contextlib.ExitStack() as stack:
        if record is not None:  # written scan by scan: a killed run keeps what it flew
            recording = LiveRecording(record, scene, settings)
            stack.callback(recording.close)
            listeners = [*listeners, recording]
        localizer = None
        if fan_out > 1 or ray_address is not None:
            from rlsar.fanout import FannedLocalizer

            localizer = stack.enter_context(FannedLocalizer(settings, scene.epcs, fan_out,
                                                            ray_address=ray_address))
        session = Session(scanner, settings, targets=scene.epcs, max_steps=max_steps,
                          listeners=listeners, keep_events=keep_events, localizer=localizer)
        if session_hook is not None:
            session_hook(session)
        result = session.run(planner, rng=np.random.default_rng(planner_seed))
    return Episode(planner_name, seed, scene, settings, result)


def progress_line(step: int, distance_m: float, estimates: Sequence[TagEstimate]) -> str:
    """One line of live progress: step, distance, tags converged."""
    done = sum(e.converged for e in estimates)
    label = "tau_init" if step == 0 else f"step {step:2d}"
    return f"{label}  distance {distance_m:6.2f} m  converged {done}/{len(estimates)}"
