"""The agent contract: what the loop hands an agent and what it expects back, for both levels.

An agent maps an observation to a normalised action in ``[-1, 1]^d``:

* a **high-level** agent (``level = "high"``) returns ``(a0, a1)``: a sensing location in
  polar form around the robot (see :mod:`trajslam_bench.planning.sensing`);
* a **low-level** agent (``level = "low"``) returns ``(a1, a2, a3)``: the free parameters of
  the trajectory to the current sensing location (see :mod:`trajslam_bench.planning.bezier`).

``observation`` is exactly what the level's Gymnasium environment returns, so a learned
policy sees the same thing in training and in scoring. Classic planners may also read the
:class:`DecisionContext`, the robot's full-resolution knowledge (estimate, covariance, full
occupancy grid, scan). Fields under ``truth`` are privileged: the loop fills them in only for an
agent whose ``privileged`` is true (the thesis's nearest-unobserved-landmark heuristic), and
the leaderboard marks such an agent.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from trajslam_bench.control import MAX_V, MAX_W, RotateToHeading
from trajslam_bench.geometry import GridSpec
from trajslam_bench.planning.bezier import ACTION_SCALE
from trajslam_bench.planning.collision import ClearanceMap, FootprintSweep, sweep_footprint
from trajslam_bench.planning.safety import SafetyConfig
from trajslam_bench.planning.sensing import SensingConfig, SensingLocation, place_sensing_location
from trajslam_bench.planning.trajectory import N_GOALS
from trajslam_bench.world.robot import ROBOT_RADIUS, RobotSpec

__all__ = ["Agent", "DecisionContext", "Truth", "SensingConfig", "Level", "LEVELS", "ACTION_DIMS", "DEFAULT_PARTNER",
           "PRESCRIBED", "HIGH_ACTIONS", "check_high_action"]

Level = Literal["high", "low"]
LEVELS: tuple[str, str] = ("high", "low")
ACTION_DIMS = {"high": 2, "low": 3}
"""Action sizes: a polar sensing location (high), the trajectory's free parameters (low)."""

HIGH_ACTIONS = ("polar", "goal", "world-goal")
"""How a high-level *policy's* output is read: a polar sensing location (the thesis's), or a goal on
the map that is planned to (:mod:`trajslam_bench.agents.map_goal`), in the robot's frame (``goal``)
or the world's (``world-goal``). An agent always returns the polar action; a goal policy converts
its own."""


def check_high_action(high_action: str) -> str:
    """``high_action`` if it is one of :data:`HIGH_ACTIONS`, else ``ValueError`` naming them."""
    if high_action not in HIGH_ACTIONS:
        raise ValueError(f"high_action must be one of {', '.join(map(repr, HIGH_ACTIONS))}, got {high_action!r}")
    return high_action


DEFAULT_PARTNER = {"low": "nearest-landmark", "high": "shortest-path"}
"""The agent at the other level of an agent of each level, unless one is chosen: the
thesis's (5.2.3, 5.2.4). The Gymnasium environments and training use it; a track names
its own partner."""

PRESCRIBED = "fixed"
"""Name of the registered high-level agent that follows a scenario's prescribed sensing
locations (:class:`~trajslam_bench.agents.high_level.PrescribedSensing`); the partner of
the low level wherever a scenario has them."""


@dataclass(frozen=True)
class Truth:
    """Privileged ground truth, for oracle-style heuristics only.

    Attributes:
        landmarks: true landmark positions ``(L, 2)``.
        discovered: boolean ``(L,)``, landmarks observed at least once this episode.
        pose: the true robot pose.
    """

    landmarks: np.ndarray
    discovered: np.ndarray
    pose: np.ndarray


@dataclass(frozen=True)
class DecisionContext:
    """What the robot knows when a decision is due (copies; agents may not mutate the loop).

    Attributes:
        pose: estimated pose ``(x, y, theta)``.
        state: full EKF state ``(3 + 2n,)``.
        covariance: full EKF covariance ``(3 + 2n, 3 + 2n)``.
        grid: full-resolution occupancy grid (uint8: 0 occupied, 127 unknown, 255 free).
        grid_spec: where the grid lies in the world.
        scan_angles, scan_ranges: the latest LIDAR scan (robot frame).
        sensing: how high-level actions map to sensing locations.
        target: the sensing location the low level must reach (``None`` at the high level).
        Q, R, Cx, dt: the filter's noise model and tick, for planners that simulate it.
        slip, odometry_scale: the rest of the filter's odometry model (see
            :class:`~trajslam_bench.estimation.EKFSLAM`): a predict with odometry ``(v, w)``
            moves by ``odometry_scale * (v, w)`` and adds ``slip @ (|v|, |w|)`` (of the
            corrected odometry) to the diagonal of ``Q``. Defaults: none (zero slip, unit
            scale).
        trajectory_kind: ``"bezier"`` or ``"cubic"``; n_goals: goals per trajectory.
        action_scale: scale of the low-level action (default :data:`~trajslam_bench.planning.bezier.ACTION_SCALE`).
        max_v, max_w: the follower's speed limits (m/s, rad/s); robot_radius: m.
        robot: the base's wheel geometry and limits (``None``: the suite's default base).
        safety: how far the robot keeps from obstacles (clearance from its edge).
        rotate: the follower's turn-on-the-spot rule (``None``: plain PD tracking).
        clearance_map: distances to the occupied and unknown cells of ``grid``, for
            :meth:`predict_collision` (built by the episode once per decision).
        placement_cache: each direction's clear stretch, shared by every placement of this
            decision (the episode's own included), so trying many actions is cheap.
        path: ``(k, 2)`` estimated positions driven so far in the episode (the start, then
            every tick), for agents that draw where the robot has been.
        truth: privileged ground truth (see :class:`Truth`); ``None`` for an agent that is
            not privileged.
        sensing_sites: ``(k, 2)`` the scenario's prescribed sensing locations in the order
            they are visited (none in most scenarios; high level only).
    """

    pose: np.ndarray
    state: np.ndarray
    covariance: np.ndarray
    grid: np.ndarray
    grid_spec: GridSpec
    scan_angles: np.ndarray
    scan_ranges: np.ndarray
    sensing: SensingConfig
    Q: np.ndarray
    R: np.ndarray
    Cx: np.ndarray
    dt: float
    slip: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    odometry_scale: np.ndarray = field(default_factory=lambda: np.ones(2))
    target: np.ndarray | None = None
    trajectory_kind: str = "bezier"
    n_goals: int = N_GOALS
    action_scale: float = ACTION_SCALE
    max_v: float = MAX_V
    max_w: float = MAX_W
    robot_radius: float = ROBOT_RADIUS
    robot: RobotSpec | None = None
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    rotate: RotateToHeading | None = field(default_factory=RotateToHeading)
    clearance_map: ClearanceMap | None = field(default=None, repr=False)
    placement_cache: dict = field(default_factory=dict, repr=False, compare=False)
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    truth: Truth | None = field(default=None, repr=False)
    sensing_sites: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)

    @property
    def landmarks(self) -> np.ndarray:
        """Estimated landmark positions ``(n, 2)``."""
        return self.state[3:].reshape(-1, 2)

    def sensing_location(self, action) -> SensingLocation:
        """Where the episode would put the sensing location of high-level ``action`` now.

        The same function, scan, map and safety setting as the episode's own placement, so
        a planner can try actions before it commits to one.

        Raises:
            NoValidSensingLocation: no direction is valid (the episode would back off).
        """
        return place_sensing_location(self.pose, action, self.scan_angles, self.scan_ranges, self.sensing,
                                      self.safety, self.clearance_map, self.placement_cache)

    def predict_collision(self, path, *, unknown_blocks: bool = True, radius: float | None = None) -> FootprintSweep:
        """Sweep the robot's footprint from its position along ``path`` over the map.

        Args:
            path: ``(k, 2)`` world points (a trajectory's goals, a predicted driven path);
                the estimated robot position is put in front of them.
            unknown_blocks: touching unknown cells counts as a contact.
            radius: footprint radius (default the robot's).

        Returns:
            :class:`~trajslam_bench.planning.collision.FootprintSweep`: whether and where
            the footprint would touch an occupied or unknown cell.
        """
        cmap = self.clearance_map if self.clearance_map is not None else ClearanceMap(self.grid, self.grid_spec)
        points = np.vstack((np.asarray(self.pose, float)[:2], np.asarray(path, float).reshape(-1, 2)))
        return sweep_footprint(cmap, points, self.robot_radius if radius is None else radius,
                               unknown_blocks=unknown_blocks)


class Agent(abc.ABC):
    """Base class of every agent, heuristic or learned.

    Subclasses set ``level`` and ``name`` and implement :meth:`act`. :meth:`reset` is called
    at the start of every episode with a seed derived from the episode's, so stochastic
    agents are reproducible.
    """

    level: Level
    name: str = "agent"
    privileged: bool = False
    """Reads ``context.truth``; only such an agent is given it (the registry's declaration wins)."""
    prescribed: bool = False
    """A high-level agent whose action is a world-frame sensing location from
    ``context.sensing_sites`` rather than a polar action: the loop goes there as it is, and
    the episode lasts until every prescribed location was visited."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; reseed the agent's generator."""
        self.rng = np.random.default_rng(seed)

    @abc.abstractmethod
    def act(self, observation: dict[str, np.ndarray], context: DecisionContext | None = None) -> np.ndarray:
        """The normalised action for ``observation``."""

    @property
    def action_dim(self) -> int:
        """2 for the high level, 3 for the low level."""
        return ACTION_DIMS[self.level]
