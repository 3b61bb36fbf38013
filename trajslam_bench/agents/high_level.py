"""Classic high-level baselines: where to sense next.

Every agent here returns the polar action ``(a0, a1)`` in ``[-1, 1]^2`` of
:mod:`trajslam_bench.planning.sensing`: angle ``a0 * pi`` relative to the robot heading and
distance ``d_min + (a1 + 1) / 2 * (d_max - d_min)`` from ``context.sensing``. The episode
snaps and clips the action to the LIDAR's valid region, so these agents aim and leave the
safety rules to it.

Registered names (``make_agent("high", name)``):

* ``random``: a uniform random action (the thesis's strongest coverage baseline).
* ``nearest-landmark``: towards the closest undiscovered landmark (thesis 5.2.3);
  privileged, it reads the ground truth.
* ``frontier``: classic frontier exploration (Yamauchi 1997) ranked as in explore_lite.
"""

from __future__ import annotations

import numpy as np

from trajslam_bench.agents.base import Agent, DecisionContext, SensingConfig, register_agent
from trajslam_bench.agents.frontier import Frontier, find_frontiers, frontier_costs
from trajslam_bench.geometry import wrap_angle

__all__ = ["polar_to_action", "RandomSensing", "NearestLandmark", "FrontierExploration"]


def polar_to_action(distance: float, angle: float, sensing: SensingConfig) -> np.ndarray:
    """Inverse of :func:`~trajslam_bench.planning.sensing.action_to_polar`.

    Args:
        distance: metres from the robot; clipped to ``[d_min, d_max]``.
        angle: radians relative to the robot heading; wrapped to ``[-pi, pi)``.
        sensing: the distance range the action maps to.

    Returns:
        ``(a0, a1)`` in ``[-1, 1]^2``. With ``d_min == d_max`` every ``a1`` means the same
        distance and ``a1 = 0`` is returned.
    """
    a0 = float(wrap_angle(angle)) / np.pi
    span = sensing.d_max - sensing.d_min
    if span <= 0:
        a1 = 0.0
    else:
        d = float(np.clip(distance, sensing.d_min, sensing.d_max))
        a1 = 2.0 * (d - sensing.d_min) / span - 1.0
    return np.clip(np.array([a0, a1]), -1.0, 1.0)


def _require(context: DecisionContext | None, who: str) -> DecisionContext:
    if context is None:
        raise ValueError(f"the {who!r} agent plans from the DecisionContext; pass context=")
    return context


def _aim(context: DecisionContext, point: np.ndarray) -> np.ndarray:
    """Action that heads for world ``point`` from the estimated pose, at most ``d_max`` away."""
    pose = np.asarray(context.pose, float)
    delta = np.asarray(point, float) - pose[:2]
    angle = np.arctan2(delta[1], delta[0]) - pose[2]
    return polar_to_action(float(np.hypot(*delta)), float(angle), context.sensing)


class RandomSensing(Agent):
    """Uniform random sensing locations: ``(a0, a1) ~ U[-1, 1]^2`` from ``self.rng``."""

    level = "high"
    name = "random"

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """A fresh uniform action; ``observation`` and ``context`` are ignored."""
        return self.rng.uniform(-1.0, 1.0, 2)


class NearestLandmark(Agent):
    """Head for the closest landmark not yet observed (thesis 5.2.3).

    **Privileged**: reads ``context.truth.landmarks`` and ``context.truth.discovered``
    (the ground truth the thesis's heuristic used); the distance is measured from the
    *estimated* pose. The action points straight at the landmark, at
    ``min(d_max, distance)`` (and at least ``d_min``, the action's smallest distance).
    Once every landmark is discovered (the episode usually ends then) it falls back to a
    uniform random action.

    Attributes:
        last_landmark: index of the landmark aimed at by the last decision (None: random).
    """

    level = "high"
    name = "nearest-landmark"

    def __init__(self) -> None:
        super().__init__()
        self.last_landmark: int | None = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.last_landmark = None

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """Aim at the nearest undiscovered landmark; random once all are discovered."""
        context = _require(context, self.name)
        if context.truth is None:
            raise ValueError("'nearest-landmark' is privileged: it needs context.truth")
        landmarks = np.asarray(context.truth.landmarks, float).reshape(-1, 2)
        hidden = np.flatnonzero(~np.asarray(context.truth.discovered, bool))
        if hidden.size == 0:
            self.last_landmark = None
            return self.rng.uniform(-1.0, 1.0, 2)
        d2 = np.sum((landmarks[hidden] - np.asarray(context.pose, float)[:2]) ** 2, axis=1)
        self.last_landmark = int(hidden[np.argmin(d2)])
        return _aim(context, landmarks[self.last_landmark])


class FrontierExploration(Agent):
    """Frontier exploration (Yamauchi 1997) with explore_lite's ranking and blacklist.

    Each decision finds the frontiers of ``context.grid`` (see
    :mod:`trajslam_bench.agents.frontier`), drops blacklisted ones, ranks the rest by
    ``potential_scale * distance - gain_scale * size`` (both in metres) and heads for the
    best one's target point (``target="middle"``: the frontier cell nearest the
    frontier's centroid; ``"closest"``: the cell nearest the robot), at most ``d_max`` away.

    explore_lite's defaults (1e-3, 1.0) make distance a tie-breaker: the longest frontier
    wins, which is the most unknown space per trip. Raise ``potential_scale`` towards 1 for
    Yamauchi's original nearest-frontier behaviour.

    Blacklist: a target is blacklisted when the robot chooses (a point within
    ``blacklist_radius`` of) its previous target again without having come at least
    ``min_progress`` closer to it: the episode snapped the action elsewhere, or a wall is
    in the way. Frontiers whose target lies within ``blacklist_radius`` of a blacklisted
    point are skipped for the rest of the episode.

    With no frontier left (or all blacklisted) it falls back to a uniform random action.

    Args:
        cell_size: metres per cell the search works at (the grid is pooled to it).
        min_frontier_size: frontiers shorter than this (m) are ignored.
        potential_scale, gain_scale: ranking weights.
        target: ``"middle"`` or ``"closest"``.
        blacklist_radius: metres around a blacklisted target that are avoided.
        min_progress: metres the robot must gain on a repeated target to keep it.

    Attributes:
        last_target: world point aimed at by the last decision (None: random fallback).
        last_frontiers: the frontiers found at the last decision.
        blacklist: blacklisted world points ``(k, 2)``.
    """

    level = "high"
    name = "frontier"

    def __init__(self, cell_size: float = 0.02, min_frontier_size: float = 0.1, potential_scale: float = 1e-3,
                 gain_scale: float = 1.0, target: str = "middle", blacklist_radius: float = 0.1,
                 min_progress: float = 0.05) -> None:
        super().__init__()
        if target not in ("middle", "closest"):
            raise ValueError(f"target must be 'middle' or 'closest', got {target!r}")
        if not (cell_size > 0 and min_frontier_size >= 0 and blacklist_radius >= 0):
            raise ValueError("need cell_size > 0, min_frontier_size >= 0 and blacklist_radius >= 0")
        self.cell_size = float(cell_size)
        self.min_frontier_size = float(min_frontier_size)
        self.potential_scale = float(potential_scale)
        self.gain_scale = float(gain_scale)
        self.target = target
        self.blacklist_radius = float(blacklist_radius)
        self.min_progress = float(min_progress)
        self._clear()

    def _clear(self) -> None:
        self.last_target: np.ndarray | None = None
        self.last_frontiers: list[Frontier] = []
        self._blacklist: list[np.ndarray] = []
        self._last_distance = np.inf

    @property
    def blacklist(self) -> np.ndarray:
        return np.array(self._blacklist).reshape(-1, 2)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._clear()

    def _target_of(self, frontier: Frontier, position: np.ndarray) -> np.ndarray:
        if self.target == "middle":
            return frontier.middle
        return frontier.points[np.argmin(np.sum((frontier.points - position) ** 2, axis=1))]

    def _blacklisted(self, point: np.ndarray) -> bool:
        if not self._blacklist:
            return False
        return bool(np.min(np.linalg.norm(self.blacklist - point, axis=1)) < self.blacklist_radius)

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """Head for the best frontier that is not blacklisted; random if there is none."""
        context = _require(context, self.name)
        position = np.asarray(context.pose, float)[:2]
        frontiers = find_frontiers(context.grid, context.grid_spec, self.cell_size, self.min_frontier_size)
        self.last_frontiers = frontiers
        costs = frontier_costs(frontiers, position, self.potential_scale, self.gain_scale)
        chosen = None
        for i in np.argsort(costs, kind="stable").tolist():
            point = self._target_of(frontiers[i], position)
            if self._blacklisted(point):
                continue
            distance = float(np.linalg.norm(point - position))
            repeated = (self.last_target is not None
                        and np.linalg.norm(point - self.last_target) < self.blacklist_radius)
            if repeated and self._last_distance - distance < self.min_progress:
                self._blacklist.append(point.copy())
                continue
            chosen = point, distance
            break
        if chosen is None:
            self.last_target, self._last_distance = None, np.inf
            return self.rng.uniform(-1.0, 1.0, 2)
        self.last_target, self._last_distance = chosen[0].copy(), chosen[1]
        return _aim(context, chosen[0])


register_agent("high", "random", RandomSensing)
register_agent("high", "nearest-landmark", NearestLandmark)
register_agent("high", "frontier", FrontierExploration)
