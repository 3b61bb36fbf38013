"""The settings of an episode besides the agents and the seed (:class:`EpisodeConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from trajslam_bench import MAX_EPISODE_STEPS
from trajslam_bench.contract import SensingConfig
from trajslam_bench.control import MAX_V, MAX_W, RotateToHeading
from trajslam_bench.noise import ASSOCIATIONS, DEFAULT_ASSOCIATION, DEFAULT_FILTER_NOISE, DEFAULT_NOISE
from trajslam_bench.planning import ACTION_SCALE, N_GOALS
from trajslam_bench.planning.safety import SafetyConfig
from trajslam_bench.world import LidarConfig
from trajslam_bench.world.scenarios import Scenario

__all__ = ["EpisodeConfig", "GRID_VIEWS", "MAP_VIEWS"]


MAP_VIEWS = {"maps": "robot", "world-maps": "world"}
"""The grid views that observe map channels (:mod:`trajslam_bench.mapping.map_channels`), and
the frame of their arena scale."""

GRID_VIEWS = ("egocentric", "arena", *MAP_VIEWS)
"""The high-level grid observations :attr:`EpisodeConfig.grid_view` may name."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that defines an episode besides the agents and the seed.

    Attributes:
        scenario: scenario name, MJCF path or :class:`Scenario`.
        noise: noise profile of the simulated sensors.
        filter_noise: noise profile the filter assumes. ``calibrated`` (the default)
            matches the simulated noise; ``thesis`` reproduces the thesis's filter, whose
            state noise Cx (0.25 m^2 per tick) swamps a 0.6 m sensor and makes the map
            unusable; ``None`` uses ``noise`` for both.
        n_trajectories: trajectories per episode (thesis 5.2.4: 10, :data:`trajslam_bench.MAX_EPISODE_STEPS`).
        n_goals: short-term goals per trajectory (thesis 4.5: 25).
        trajectory: ``"bezier"`` (eq. 4.13) or ``"cubic"`` (Appendix A.2).
        action_scale: metres per unit of the low-level Bezier action (0.5,
            :data:`~trajslam_bench.planning.bezier.ACTION_SCALE`).
        lidar: the LIDAR fan.
        sensing: how high-level actions become sensing locations.
        safety: how far the robot's edge keeps from obstacles (sensing locations, their
            straight paths, predicted collisions, backing off).
        rotate: turn on the spot when the path heads far off the robot's heading
            (:class:`~trajslam_bench.control.RotateToHeading`); ``None`` is the thesis's
            plain PD tracking.
        known_correspondence: the filter is told the true landmark ids (no association).
        association: otherwise how the filter pairs a tick's observations with its landmarks:
            ``"exclusive"`` (the default: one gated one-to-one assignment per tick, so no two
            observations of one scan update the same landmark), ``"nn"`` (each observation on
            its own, nearest within the gate, the thesis's rule) or ``"jcbb"`` (joint
            compatibility); see :class:`~trajslam_bench.estimation.EKFSLAM`.
        max_landmarks: landmark slots of the padded EKF state in observations.
        grid_resolution: occupancy grid resolution (m/px).
        grid_view: the high-level grid observation: ``"egocentric"`` (the thesis's 72 x 72
            window), ``"arena"`` (the whole grid at 72 x 72), ``"maps"`` (eight 72 x 72
            map channels, :mod:`trajslam_bench.mapping.map_channels`, egocentric) or
            ``"world-maps"`` (the same with the arena scale in the world frame).
        stop_when_all_discovered: end the episode once every landmark was observed.
        collision_penalty_low, collision_penalty_high: thesis 5.3.1 (-2000) and 4.3 (-200).
        max_v, max_w: the PD follower's saturation (clipped to the robot's wheel limits).
    """

    scenario: str | Scenario = "landmarks-15"
    noise: str = DEFAULT_NOISE
    filter_noise: str | None = DEFAULT_FILTER_NOISE
    n_trajectories: int = MAX_EPISODE_STEPS
    n_goals: int = N_GOALS
    trajectory: str = "bezier"
    action_scale: float = ACTION_SCALE
    lidar: LidarConfig = field(default_factory=LidarConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    rotate: RotateToHeading | None = field(default_factory=RotateToHeading)
    known_correspondence: bool = False
    association: str = DEFAULT_ASSOCIATION
    max_landmarks: int = 48
    grid_resolution: float = 0.005
    grid_view: str = "egocentric"
    stop_when_all_discovered: bool = True
    collision_penalty_low: float = -2000.0
    collision_penalty_high: float = -200.0
    max_v: float = MAX_V
    max_w: float = MAX_W

    def __post_init__(self) -> None:
        if self.n_trajectories < 1 or self.n_goals < 1:
            raise ValueError("n_trajectories and n_goals must be >= 1")
        if self.trajectory not in ("bezier", "cubic"):
            raise ValueError(f"trajectory must be 'bezier' or 'cubic', got {self.trajectory!r}")
        if self.association not in ASSOCIATIONS:
            raise ValueError(f"association must be one of {', '.join(map(repr, ASSOCIATIONS))}, "
                             f"got {self.association!r}")
        if self.grid_view not in GRID_VIEWS:
            raise ValueError(f"grid_view must be one of {', '.join(map(repr, GRID_VIEWS))}, got {self.grid_view!r}")
        if abs(self.sensing.max_range - self.lidar.max_range) > 1e-12:
            object.__setattr__(self, "sensing", replace(self.sensing, max_range=self.lidar.max_range))
