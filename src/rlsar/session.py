"""The closed loop of thesis Figure 3-1: scan, localize, plan, until every target converges.

A :class:`Session` scans τ_init (thesis footnote 2), then asks its planner
for one setpoint per step and scans the straight segment there with the
reader on, until every target meets eq. 3.13 or the step limit is reached
(then the last estimates stand, §6.1), or, with ``[convergence] patience``
K > 0, until K planner scans in a row have localized no new target (the
rest are given up: a tag behind metal or out of reach would otherwise keep
the antenna flying to the step limit). A target that meets eq. 3.13 is
localized: its flag L_f (eq. 3.14) stays set and the estimate that met the
criteria is its result, even if later reads widen its interval. It works with any :class:`Scanner`
(simulator, hardware, edge link) and any planner, and knows nothing else
about them. Each scan emits a :class:`StepEvent` to the listeners (CLI
progress, twin, inventory, evaluation).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, Settings
from rlsar.errors import RlsarError
from rlsar.paths import tau_init
from rlsar.planner import Planner, PlannerState, SessionAwarePlanner
from rlsar.records import Move, ScanLog, path_length_m
from rlsar.sar.localizer import Localizer, TagEstimate
from rlsar.scanner import Scanner


@dataclass(frozen=True)
class StepEvent:
    """One scan of the session and what it changed.

    Attributes:
        step: 0 for τ_init, then 1, 2, … for planner steps.
        trajectory: the moves flown in this scan.
        path: antenna (x, y) at the start and at each setpoint of this scan [m].
        log: the scan's feedback and reads.
        estimates: every target's estimate after this scan.
        distance_m: total distance so far, τ_init included [m].
        step_distance_m: length of this scan [m].
    """

    step: int
    trajectory: tuple[Move, ...]
    path: tuple[tuple[float, float], ...]
    log: ScanLog
    estimates: tuple[TagEstimate, ...]
    distance_m: float
    step_distance_m: float

    @property
    def converged(self) -> int:
        """Number of targets meeting eq. 3.13."""
        return sum(e.converged for e in self.estimates)

    @property
    def all_converged(self) -> bool:
        """Whether every target meets eq. 3.13 (and there is at least one)."""
        return bool(self.estimates) and all(e.converged for e in self.estimates)


@dataclass
class SessionResult:
    """How a session ended."""

    estimates: tuple[TagEstimate, ...]
    steps: int
    distance_m: float
    all_converged: bool
    events: list[StepEvent] = field(default_factory=list)

    def trajectory(self) -> list[Move]:
        """Every move flown, τ_init first."""
        return [m for e in self.events for m in e.trajectory]

    def log(self) -> ScanLog:
        """Every scan's feedback and reads, in order."""
        return ScanLog.concat([e.log for e in self.events])


Listener = Callable[[StepEvent], None]


class Session:
    """One autonomous localization session over a scanner.

    Args:
        scanner: where the reads come from.
        settings: the run's settings (track, radio, sar, convergence).
        targets: the target set S_t; ``None`` makes every EPC seen a target.
        max_steps: planner steps allowed after τ_init.
        listeners: called with every :class:`StepEvent`.
        keep_events: keep each event (with its log) in the result.
        localizer: the localizer to use, made for ``targets`` (a fanned-out one:
            :class:`rlsar.fanout.FannedLocalizer`); default: one of its own.
    """

    def __init__(
        self,
        scanner: Scanner,
        settings: Settings,
        *,
        targets: Iterable[str] | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        listeners: Sequence[Listener] = (),
        keep_events: bool = True,
        localizer: Localizer | None = None,
    ) -> None:
        if max_steps < 0:
            raise RlsarError(f"max_steps must not be negative, got {max_steps}")
        self.scanner = scanner
        self.settings = settings
        self.localizer = localizer if localizer is not None else Localizer(
            settings, list(targets) if targets is not None else None)
        self.max_steps = max_steps
        self.listeners = list(listeners)
        self.keep_events = keep_events
        self.events: list[StepEvent] = []
        self.estimates: tuple[TagEstimate, ...] = tuple(self.localizer.estimates())
        self.distance_m = 0.0
        self.steps = 0
        self.started = False
        self._localized: dict[str, TagEstimate] = {}
        self._last_progress = 0  # the last step that localized a target (τ_init is step 0)
        self._path: tuple[tuple[float, float], ...] = ()  # every vertex flown, in order

    @property
    def converged(self) -> int:
        """Number of targets localized so far (they met eq. 3.13 and are frozen)."""
        return sum(e.converged for e in self.estimates)

    @property
    def all_converged(self) -> bool:
        """Whether every target meets eq. 3.13."""
        return bool(self.estimates) and all(e.converged for e in self.estimates)

    @property
    def gave_up(self) -> bool:
        """``[convergence] patience`` planner scans in a row have localized no new target."""
        patience = self.settings.convergence.patience
        return (self.started and patience > 0 and not self.all_converged
                and self.steps - self._last_progress >= patience)

    @property
    def truncated(self) -> bool:
        """It ended before every target converged: step limit or patience (gymnasium's ``truncated``)."""
        return (self.started and not self.all_converged
                and (self.steps >= self.max_steps or self.gave_up))

    @property
    def done(self) -> bool:
        """Every target converged, the step limit is reached, or the session gave up."""
        return self.started and (self.all_converged or self.steps >= self.max_steps
                                 or self.gave_up)

    def state(self) -> PlannerState:
        """What the planner sees now."""
        return PlannerState(self.estimates, self.scanner.position, self.distance_m, self.steps,
                            self.settings, self.max_steps, self._path)

    def fork(self, scanner: Scanner, *, detached: bool = False) -> Session:
        """An independent copy of the session as it stands, scanning with ``scanner``.

        The copy tells no listener and keeps no events: the training env's and
        the hindsight bound's what-ifs (:meth:`Localizer.fork`). ``detached``:
        ``scanner`` is not the one that made the reads so far (a model), so its
        reads start clusters of their own.
        """
        twin = copy.copy(self)
        twin.scanner = scanner
        twin.localizer = self.localizer.fork(detached=detached)
        twin.listeners, twin.events, twin.keep_events = [], [], False
        twin._localized = dict(self._localized)
        return twin

    def begin(self) -> StepEvent:
        """Scan τ_init and localize (thesis §3.2.1, footnote 2)."""
        if self.started:
            raise RlsarError("the session has already scanned τ_init")
        self.started = True
        return self._scan(tau_init(self.settings.track), step=0)

    def advance(self, setpoint: tuple[float, float]) -> StepEvent:
        """Scan the straight segment from the antenna to ``setpoint`` with the reader on."""
        if not self.started:
            raise RlsarError("scan τ_init (begin) before planner steps")
        x, y = float(setpoint[0]), float(setpoint[1])
        self.settings.track.require(x, y, f"step {self.steps + 1} setpoint")
        self.steps += 1
        move = Move(x, y, self.settings.track.speed_mm_min, True)
        return self._scan([move], step=self.steps)

    def run(self, planner: Planner, *, rng: np.random.Generator) -> SessionResult:
        """The whole loop: τ_init, then planner steps until done.

        A planner that plans on the session itself (``attach``: the hindsight
        bound, the lookahead planner) is given it first.
        """
        if isinstance(planner, SessionAwarePlanner):
            planner.attach(self)
        planner.reset(self.settings, rng=rng)
        if not self.started:
            self.begin()
        while not self.done:
            self.advance(planner.next_setpoint(self.state()))
        return self.result()

    def result(self) -> SessionResult:
        """The session as it stands."""
        return SessionResult(self.estimates, self.steps, self.distance_m, self.all_converged,
                             list(self.events))

    def _scan(self, trajectory: list[Move], step: int) -> StepEvent:
        start = self.scanner.position
        log = self.scanner.scan(trajectory)
        path = (start, *[(m.x, m.y) for m in trajectory])
        length = path_length_m(path)
        self._path = (*self._path, *(path if not self._path else path[1:]))
        self.distance_m += length
        current = self.localizer.update(log)
        for e in current:
            if e.converged and e.epc not in self._localized:
                self._localized[e.epc] = e
                self.localizer.freeze(e.epc)  # localized: later reads cannot change its result
                self._last_progress = step
        self.estimates = tuple(self._localized.get(e.epc, e) for e in current)
        event = StepEvent(step, tuple(trajectory), path, log, self.estimates, self.distance_m,
                          length)
        if self.keep_events:
            self.events.append(event)
        for listener in self.listeners:
            listener(event)
        return event
