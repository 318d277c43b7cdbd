"""The Gymnasium environment ``rlsar/Scan-v0`` over the simulator and the session loop (§3.3).

Each episode draws a scene from the random scene generator (or uses a fixed
scene), scans τ_init, and then each step flies the straight scan to the
action's setpoint through the same :class:`~rlsar.session.Session` that
runs in production. Observation: eq. 3.14 (:mod:`rlsar.planning.observation`).
With ``action="candidate"`` (beyond the thesis) the observation is instead
one row per candidate scan (:func:`~rlsar.planning.candidates.candidate_observation`)
and the action the index of the row to fly.

Reward per step (eq. 3.15–3.16 with α = 1/180, β = 1): −α times the length
of the step's scan (so an episode's return carries −α × total distance) plus
β·min(−(1 − Δ/0.5 m), 0), which penalises scans shorter than 0.5 m; then
+``SUCCESS_REWARD`` (1) when every tag is localized (``terminated``) or
``LIMIT_PENALTY`` (−1) when the step limit is reached first (``truncated``).
With ``[train] reward = "per_tag"`` (a departure from the thesis) the
success reward is paid in shares instead: each step earns
``SUCCESS_REWARD`` × (tags it localized) / (tags still open after τ_init),
so a fully localized episode earns the same total, and one that reaches
the step limit (in the realistic preset most do) still earns its tags.
``reward = "shaped"`` adds to ``"per_tag"`` a potential-based shaping term
(Ng, Harada and Russell, 1999): each step earns Φ(after) − Φ(before), Φ the
negated mean over the tags open after τ_init of how far each is from eq.
3.13's bounds (:func:`bound_gap`), so that a scan that shrinks an open
tag's height or DoP towards its bound is paid before the tag converges (in
the realistic preset the height is what keeps tags open). Over an episode
the term sums to Φ(end) − Φ(start), at most 1.

With ``worlds`` (:class:`~rlsar.planning.worlds.TrainingWorlds`) each drawn
scene also draws its world: configuration, read rate, noise, hidden share
and tag count from the ``[train]`` ranges.

With ``scene_pool = K`` the episodes draw from K scenes of the generator
whose τ_init scans are simulated once and kept: a reset then forks a kept
session (:meth:`~rlsar.session.Session.fork`) with fresh reader randomness, instead of scanning τ_init
(about a third of the cost of training) again. ``K = 0`` scans every episode.
A slot's scene and τ_init come from its own seed, so keeping it is only a
cache: the pool is filled at the first reset (a reset with the same seed
keeps it), keeps sessions while they fit ``POOL_BYTES`` (a 50-tag hopping
scene holds hundreds of MB) and scans the others again, identically.

The simulated reader stops reporting a tag once it is localized: the
session would only discard those reads (the tag is frozen), so they are
not simulated (:meth:`~rlsar.sim.scanner.SimScanner.stop_reporting`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rlsar.config import DEFAULT_MAX_STEPS, ConvergenceConfig, Settings, load_settings
from rlsar.planner import MIN_SCAN_M
from rlsar.planning.candidates import (
    MAX_CANDIDATES,
    candidate_grid,
    candidate_observation,
    candidate_observation_size,
)
from rlsar.planning.observation import (
    BOUND_FEATURES_PER_TAG,
    N_TAGS,
    action_to_setpoint,
    bound_excess,
    build_observation,
    observation_size,
    setpoint_to_action,
)
from rlsar.planning.worlds import TrainingWorlds
from rlsar.records import Scene
from rlsar.sar.localizer import TagEstimate
from rlsar.session import Session
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import random_scene, settings_for_scene

ALPHA = 1.0 / 180.0  # thesis footnote 6
BETA = 1.0
SUCCESS_REWARD = 1.0
LIMIT_PENALTY = -1.0
POOL_BYTES = 2 * 2**30  # [B] arrays of the kept τ_init sessions, per environment
ACTIONS = ("setpoint", "candidate")  # a point on the track (eq. 3.14's policy), or a candidate's row


def scan_penalty(length_m: float) -> float:
    """ac_penalty of eq. 3.16: −(1 − Δ/0.5) for scans shorter than 0.5 m, else 0."""
    return min(-(1.0 - length_m / MIN_SCAN_M), 0.0)


def bound_gap(estimate: TagEstimate, criteria: ConvergenceConfig) -> float:
    """How far a tag is from converging, in [0, 1]: the mean of its version-3 q's above 0.

    0 once the box and DoP meet every eq. 3.13 bound (a converged tag), 1
    for a tag never located or eight times over every bound.
    """
    if estimate.converged:
        return 0.0
    return sum(max(q, 0.0) for q in bound_excess(estimate, criteria)) / BOUND_FEATURES_PER_TAG


class ScanEnv(gym.Env):
    """Choose the next setpoint; the simulated session scans there (thesis §3.3).

    Args:
        scene: a fixed scene; ``None`` draws a random one every episode.
        n_tags: tags of a drawn scene.
        hidden_share: share of hidden tags of a drawn scene.
        settings: run settings (default: the packaged ``calibrated`` configuration).
        max_steps: planner steps per episode.
        scene_pool: keep this many drawn scenes with their τ_init scanned (0: none).
        worlds: draw every scene's world from these ranges (``n_tags``,
            ``hidden_share`` and ``settings`` then give only the track).
        action: ``"setpoint"`` (a point of [−1, 1]² mapped onto the track) or
            ``"candidate"`` (the index of a candidate scan's row).
    """

    metadata = {"render_modes": []}

    def __init__(self, scene: Scene | None = None, *, n_tags: int = 15,
                 hidden_share: float = 4 / 15, settings: Settings | None = None,
                 max_steps: int = DEFAULT_MAX_STEPS, scene_pool: int = 0,
                 worlds: TrainingWorlds | None = None, action: str = "setpoint") -> None:
        super().__init__()
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {', '.join(ACTIONS)}, got {action!r}")
        self.action = action
        self.fixed_scene = scene
        self.n_tags = n_tags
        self.hidden_share = hidden_share
        self.base_settings = settings or load_settings("calibrated")
        self.max_steps = max_steps
        if scene_pool < 0:
            raise ValueError(f"scene_pool must not be negative, got {scene_pool}")
        self.scene_pool = scene_pool
        self.worlds = worlds
        self._pool: dict[int, Session] = {}
        self._pool_bytes = 0
        self._pool_seed: int | None = None
        if action == "candidate":
            self.observation_space = gym.spaces.Box(0.0, 1.0, (candidate_observation_size(),),
                                                    dtype=np.float32)
            self.action_space = gym.spaces.Discrete(MAX_CANDIDATES)
        else:
            self.observation_space = gym.spaces.Box(-1.0, 1.0, (observation_size(N_TAGS),),
                                                    dtype=np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._setpoints = np.zeros((0, 2))  # the candidate rows of the last observation
        self.session: Session | None = None
        self._open_at_start = 1  # targets not yet localized after τ_init
        self._potential = 0.0  # Φ of the shaped reward after the last step

    def _obs(self) -> np.ndarray:
        assert self.session is not None
        if self.action == "candidate":
            obs, self._setpoints = candidate_observation(
                self.session.state(), candidate_grid(self.session.settings))
            return obs
        return build_observation(self.session.state())

    def setpoint_of(self, action: Any) -> tuple[float, float]:
        """The setpoint an action flies to, from the last observation.

        Raises:
            ValueError: a candidate index that is no row of it (padding).
        """
        assert self.session is not None, "call reset() first"
        if self.action == "setpoint":
            return action_to_setpoint(action, self.session.settings)
        index = int(np.asarray(action).reshape(-1)[0])
        if not 0 <= index < len(self._setpoints):
            raise ValueError(f"candidate {index} is not one of the {len(self._setpoints)} "
                             f"candidate scans of this state")
        x, y = self._setpoints[index]
        return (float(x), float(y))

    def action_for(self, setpoint: tuple[float, float]) -> Any:
        """The action that flies to ``setpoint``, or for candidates to the nearest row's."""
        assert self.session is not None, "call reset() first"
        if self.action == "setpoint":
            return setpoint_to_action(setpoint, self.session.settings)
        if not len(self._setpoints):
            raise ValueError("no candidate scan in this state (the antenna is on every one)")
        return int(np.argmin(np.linalg.norm(self._setpoints - np.asarray(setpoint), axis=1)))

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a scene, scan τ_init (or copy a kept scan), and return the first observation."""
        super().reset(seed=seed)
        rng = self.np_random
        if not self.scene_pool:
            self.session = self._begin(rng)
        else:
            if self._pool_seed is None or seed is not None:
                pool_seed = int(rng.integers(2**63))
                if pool_seed != self._pool_seed:  # the same seed again: the same pool, kept
                    self._pool_seed, self._pool, self._pool_bytes = pool_seed, {}, 0
                    self._fill_pool()
            slot = int(rng.integers(self.scene_pool))
            kept = self._pool.get(slot)
            if kept is None:
                kept = self._keep(slot)
            fresh = np.random.default_rng(int(rng.integers(2**63)))
            self.session = kept.fork(kept.scanner.fork(fresh))
        self._stop_reporting_localized()
        self._open_at_start = max(1, len(self.session.estimates) - self.session.converged)
        self._potential = self._shaping_potential()
        return self._obs(), {"distance_m": self.session.distance_m}

    def _keep(self, slot: int) -> Session:
        """Scan a slot's scene and τ_init, from the slot's own seed; keep it while it fits."""
        assert self._pool_seed is not None
        kept = self._begin(np.random.default_rng([self._pool_seed, slot]))
        size = kept.localizer.nbytes()
        if self._pool_bytes + size <= POOL_BYTES:
            self._pool[slot] = kept
            self._pool_bytes += size
        return kept

    def _fill_pool(self) -> None:
        """Scan every slot now, until the bytes run out (the rest are scanned when drawn).

        Filled lazily, a slot's first draw costs a τ_init scan (about 0.13 s in
        the thesis world) while the other training workers wait at the
        synchronous step; filled at the first reset, the workers fill theirs side by side.
        """
        for slot in range(self.scene_pool):
            before = self._pool_bytes
            self._keep(slot)
            if self._pool_bytes == before:
                break

    def _shaping_potential(self) -> float:
        """Φ of the shaped reward: −(mean bound gap of the tags open after τ_init)."""
        s = self.session
        assert s is not None
        if self.base_settings.train.reward != "shaped":
            return 0.0
        gaps = sum(bound_gap(e, s.settings.convergence) for e in s.estimates)
        return -gaps / self._open_at_start

    def _stop_reporting_localized(self) -> None:
        s = self.session
        assert s is not None
        s.scanner.stop_reporting([e.epc for e in s.estimates if e.converged])

    def _begin(self, rng: np.random.Generator) -> Session:
        base, n_tags, hidden = self.base_settings, self.n_tags, self.hidden_share
        if self.worlds is not None:
            world = self.worlds.draw(rng)
            base, n_tags, hidden = world.settings, world.n_tags, world.hidden_share
        (x0, x1), (y0, y1) = base.track.x, base.track.y  # the configured track's size
        scene = self.fixed_scene or random_scene(n_tags, rng=rng, hidden_share=hidden,
                                                 track_x=x1 - x0, track_y=y1 - y0)
        settings = settings_for_scene(base, scene)
        scanner = SimScanner(scene, settings, rng=rng)
        session = Session(scanner, settings, targets=scene.epcs, max_steps=self.max_steps,
                          keep_events=False)
        session.begin()
        return session

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Scan to the action's setpoint; reward by eq. 3.15–3.16 plus the terminal terms."""
        s = self.session
        assert s is not None, "call reset() first"
        before = s.converged
        event = s.advance(self.setpoint_of(action))
        self._stop_reporting_localized()
        reward = -ALPHA * event.step_distance_m + BETA * scan_penalty(event.step_distance_m)
        terminated = s.all_converged
        truncated = s.truncated
        kind = self.base_settings.train.reward
        if kind == "thesis":
            reward += SUCCESS_REWARD if terminated else 0.0
        else:  # per_tag, shaped
            reward += SUCCESS_REWARD * (s.converged - before) / self._open_at_start
        if kind == "shaped":
            potential = self._shaping_potential()
            reward += potential - self._potential
            self._potential = potential
        if truncated:
            reward += LIMIT_PENALTY
        info = {"distance_m": s.distance_m, "converged": event.converged,
                "preset": s.settings.sim.preset}
        return self._obs(), float(reward), terminated, truncated, info


gym.register(id="rlsar/Scan-v0", entry_point="rlsar.planning.env:ScanEnv")
