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
* ``fixed``: the scenario's prescribed sensing locations in order (scenarios that have
  them, such as ``fixed-sensing``); its action is the location itself, not a polar action.
"""

from __future__ import annotations

import functools

import numpy as np

from trajslam_bench.contract import PRESCRIBED, Agent, DecisionContext, SensingConfig
from trajslam_bench.agents.frontier import CoarseGrid, Frontier, find_frontiers, pooled
from trajslam_bench.geometry import wrap_angle
from trajslam_bench.planning import NoValidSensingLocation
from trajslam_bench.planning.paths import FreeSpacePaths
from trajslam_bench.planning.sensing import prefetch_placements

__all__ = ["polar_to_action", "carrot_action", "RandomSensing", "NearestLandmark", "FrontierExploration",
           "PrescribedSensing"]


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


class PrescribedSensing(Agent):
    """The scenario's prescribed sensing locations (S1..Sn), one per decision, in order.

    Its action is the world-frame location (``context.sensing_sites``), which the loop
    takes as it is (``prescribed``); the episode ends once every location was visited.
    """

    level = "high"
    name = PRESCRIBED
    prescribed = True

    def __init__(self) -> None:
        super().__init__()
        self.visited = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.visited = 0

    def act(self, observation: dict[str, np.ndarray], context: DecisionContext | None = None) -> np.ndarray:
        sites = np.zeros((0, 2)) if context is None else np.asarray(context.sensing_sites, float)
        if len(sites) == 0:
            raise ValueError("the scenario has no fixed sensing locations; choose a high-level agent")
        if self.visited >= len(sites):
            raise ValueError(f"all {len(sites)} prescribed sensing locations were visited already")
        self.visited += 1
        return sites[self.visited - 1].copy()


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
    privileged = True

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
                 min_progress: float = 0.05, carrot_tolerance: float = 0.03, carrot_stride: int = 2,
                 view_gain: float = 0.5, view_directions: int = 16, relocalize: float | None = None,
                 relocalize_landmarks: int = 2) -> None:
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
        self.carrot_tolerance = float(carrot_tolerance)
        self.carrot_stride = max(1, int(carrot_stride))
        self.view_gain = float(view_gain)
        self.view_directions = int(view_directions)
        self.relocalize = None if relocalize is None else float(relocalize)
        self.relocalize_landmarks = int(relocalize_landmarks)
        self._clear()

    def _clear(self) -> None:
        self.last_target: np.ndarray | None = None
        self.last_frontiers: list[Frontier] = []
        self.last_path = np.zeros((0, 2))
        self._blacklist: list[np.ndarray] = []
        self._last_distance = np.inf

    @property
    def blacklist(self) -> np.ndarray:
        return np.array(self._blacklist).reshape(-1, 2)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._clear()

    def _target_of(self, frontier: Frontier, reach: np.ndarray) -> np.ndarray:
        if self.target == "middle":
            return frontier.middle
        return frontier.points[int(np.argmin(reach))]

    def _blacklisted(self, point: np.ndarray) -> bool:
        if not self._blacklist:
            return False
        return bool(np.min(np.linalg.norm(self.blacklist - point, axis=1)) < self.blacklist_radius)

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """Head for the best reachable frontier that is not blacklisted; random if there is none."""
        context = _require(context, self.name)
        position = np.asarray(context.pose, float)[:2]
        # one pooled grid for the frontier search, the paths and the view gains
        coarse = pooled(context.grid, context.grid_spec, self.cell_size)
        frontiers = find_frontiers(context.grid, context.grid_spec, self.cell_size, self.min_frontier_size,
                                   coarse=coarse)
        self.last_frontiers = frontiers
        if not frontiers:  # nothing to head for: the random fallback needs no paths
            self.last_target, self._last_distance = None, np.inf
            return self.rng.uniform(-1.0, 1.0, 2)
        paths = FreeSpacePaths(context.grid, context.grid_spec, position, context.safety.margin,
                               context.safety.robot_radius, cell_size=self.cell_size, coarse=coarse)
        # one look-up over every frontier's cells (element-wise, so each cell's cost is unchanged)
        reach = np.split(paths.distance_to(np.concatenate([f.points for f in frontiers])),
                         np.cumsum([len(f.points) for f in frontiers[:-1]]))
        distance = np.array([float(r.min()) for r in reach])
        sizes = np.array([f.size for f in frontiers])
        costs = np.where(np.isfinite(distance), self.potential_scale * distance - self.gain_scale * sizes, np.inf)
        chosen = None
        for i in np.argsort(costs, kind="stable").tolist():
            if not np.isfinite(costs[i]):
                break  # the rest cannot be reached through known free space
            point = self._target_of(frontiers[i], reach[i])
            if self._blacklisted(point):
                continue
            repeated = (self.last_target is not None
                        and np.linalg.norm(point - self.last_target) < self.blacklist_radius)
            if repeated and self._last_distance - distance[i] < self.min_progress:
                self._blacklist.append(point.copy())
                continue
            chosen = point, float(distance[i])
            break
        if chosen is None:
            self.last_target, self._last_distance = None, np.inf
            return self.rng.uniform(-1.0, 1.0, 2)
        self.last_target, self._last_distance = chosen[0].copy(), chosen[1]
        self.last_path = paths.path_to(chosen[0])
        carrot = self._carrot(context, self.last_path, chosen[0])
        if self.relocalize is not None and self._lost(context):
            return self._relocalize(context, carrot, coarse)
        if self.view_gain <= 0:
            return carrot
        return self._best_view(context, carrot, coarse)

    def _lost(self, context: DecisionContext) -> bool:
        cov = np.asarray(context.covariance, float)[:2, :2]
        return bool(np.sqrt(max(np.trace(cov), 0.0)) > self.relocalize)

    def _candidates(self, context: DecisionContext, carrot: np.ndarray) -> tuple[list, np.ndarray]:
        """The carrot and the fan of full-distance actions, with the locations the episode gives them."""
        actions = [np.asarray(carrot, float)] + [np.array([a0, 1.0]) for a0 in
                                                 np.linspace(-1, 1, self.view_directions, endpoint=False)]
        if context.clearance_map is not None:  # without a map each placement is cheap already
            prefetch_placements(context.pose, actions, context.scan_angles, context.scan_ranges, context.sensing,
                                context.safety, context.clearance_map, context.placement_cache)
        kept, points = [], []
        for action in actions:
            try:
                points.append(context.sensing_location(action).position)
                kept.append(action)
            except NoValidSensingLocation:
                break
        return kept, np.array(points).reshape(-1, 2)

    def _relocalize(self, context: DecisionContext, carrot: np.ndarray, coarse: CoarseGrid) -> np.ndarray:
        """Among the candidates that keep mapped landmarks in view, the one that sees most unknown space.

        Re-observing known landmarks is what shrinks a grown pose uncertainty; exploring
        where none is in view lets it grow until the map breaks. Candidates that see at
        least ``min(2, the most any sees)`` mapped landmarks (within 90 % of the range)
        compete on the unknown area they would sweep; the carrot wins ties.
        """
        kept, points = self._candidates(context, carrot)
        landmarks = np.asarray(context.landmarks, float).reshape(-1, 2)
        if not len(kept) or not len(landmarks):
            return np.asarray(carrot, float)
        reach = context.sensing.max_range * 0.9
        seen = (np.linalg.norm(points[:, None, :] - landmarks[None], axis=2) < reach).sum(axis=1)
        ok = seen >= min(self.relocalize_landmarks, int(seen.max()))
        gains = visible_unknown_area(context.grid, context.grid_spec, points, context.sensing.max_range,
                                     self.cell_size, coarse=coarse)
        return kept[int(np.argmax(np.where(ok, gains, -np.inf)))]

    def _best_view(self, context: DecisionContext, carrot: np.ndarray, coarse: CoarseGrid) -> np.ndarray:
        """The carrot, or a location of the fan that would see much more unknown space.

        Candidates are the carrot's location and ``view_directions`` locations at full
        distance around the robot, each placed by the episode's own rule
        (:meth:`DecisionContext.sensing_location`). A candidate's gain is the unknown area
        its LIDAR would sweep: ``n_rays`` rays cast over the pooled grid up to the range,
        stopping at occupied cells. A fan location replaces the carrot only when it sees
        ``1 + view_gain`` times the carrot's unknown area.
        """
        kept, points = self._candidates(context, carrot)
        if len(kept) < 2:
            return np.asarray(carrot, float)
        gains = visible_unknown_area(context.grid, context.grid_spec, points, context.sensing.max_range,
                                     self.cell_size, coarse=coarse)
        best = int(np.argmax(gains))
        return kept[best] if gains[best] >= gains[0] * (1 + self.view_gain) else kept[0]

    def _carrot(self, context: DecisionContext, path: np.ndarray, target: np.ndarray) -> np.ndarray:
        return carrot_action(context, path, target, self.carrot_tolerance, self.carrot_stride)


def carrot_action(context: DecisionContext, path: np.ndarray, target: np.ndarray, tolerance: float = 0.03,
                  stride: int = 2) -> np.ndarray:
    """The action whose sensing location lies farthest along ``path`` (a pure-pursuit carrot).

    Path points within ``d_max`` of the robot are tried from the farthest back, every
    ``stride``-th; the first whose action the episode would place on the point itself
    (within ``tolerance`` m) wins. Without one the action aims straight at ``target`` and
    the episode snaps it.
    """
    position = np.asarray(context.pose, float)[:2]
    if len(path):
        near = np.linalg.norm(path - position, axis=1) <= context.sensing.d_max
        reach = int(np.argmin(near)) if not near.all() else len(path)  # the first point beyond d_max
        for j in range(reach - 1, 0, -stride):
            if np.linalg.norm(path[j] - position) < context.sensing.d_min:
                break
            action = _aim(context, path[j])
            try:
                loc = context.sensing_location(action)
            except NoValidSensingLocation:
                break
            if np.linalg.norm(loc.position - path[j]) <= tolerance:
                return action
    return _aim(context, target)


def visible_unknown_area(grid: np.ndarray, spec, points: np.ndarray, max_range: float, cell_size: float = 0.02,
                         n_rays: int = 72, coarse: CoarseGrid | None = None) -> np.ndarray:
    """Unknown area (m^2) a LIDAR at each of ``points`` ``(k, 2)`` would sweep, walls occluding.

    The grid is pooled to ``cell_size`` cells (:func:`~trajslam_bench.agents.frontier.pooled`);
    ``n_rays`` rays per point are sampled every cell up to ``max_range`` and stop at the
    first occupied cell; each unknown sample counts the area of its ring sector. ``coarse``:
    the grid already pooled to ``cell_size`` (:func:`~trajslam_bench.agents.frontier.pooled`).
    """
    if coarse is None:
        coarse = pooled(grid, spec, cell_size)
    cs = coarse.spec
    radii, offsets, sector = _ray_fan(cs.resolution, float(max_range), int(n_rays))
    c = cs.to_cell(np.asarray(points, float).reshape(-1, 1, 1, 2) + offsets)
    # a border of blocking cells stands for everything outside the grid: one look-up per sample
    codes = np.full((cs.height + 2, cs.width + 2), _BLOCKED, np.uint8)
    codes[1:-1, 1:-1] = np.where(coarse.occupied, _BLOCKED, np.where(coarse.unknown, _UNSEEN, 0))
    code = codes[np.clip(c[..., 1], -1, cs.height) + 1, np.clip(c[..., 0], -1, cs.width) + 1]
    blocked = np.logical_or.accumulate(code == _BLOCKED, axis=2)
    unknown = (code == _UNSEEN) & ~blocked
    return (unknown * sector).sum(axis=(1, 2))


_UNSEEN, _BLOCKED = 1, 2


@functools.lru_cache(maxsize=8)
def _ray_fan(cell: float, max_range: float, n_rays: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample radii, their ``(n_rays, radii, 2)`` offsets and ring-sector areas (read-only, shared)."""
    radii = (np.arange(int(np.ceil(max_range / cell))) + 0.5) * cell
    theta = np.linspace(-np.pi, np.pi, n_rays, endpoint=False)
    u = np.stack((np.cos(theta), np.sin(theta)), axis=1)
    offsets = radii[None, None, :, None] * u[None, :, None, :]
    sector = radii * cell * (2 * np.pi / n_rays)
    for a in (radii, offsets, sector):
        a.setflags(write=False)
    return radii, offsets, sector
