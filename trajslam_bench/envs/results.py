"""What an episode's loop produces: each tick (:class:`TickRecord`), each trajectory's log
while it is driven (:class:`TrajectoryLog`) and its metrics once scored (:class:`TrajectoryResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TickRecord", "TrajectoryLog", "TrajectoryResult"]


@dataclass
class TickRecord:
    """What one tick of the loop produced; handed to ``on_tick`` observers (rendering)."""

    tick: int
    trajectory_index: int
    goal_index: int
    goals: np.ndarray | None
    target: np.ndarray | None
    command: np.ndarray
    pose_true: np.ndarray
    state: np.ndarray
    covariance: np.ndarray
    frame: object
    collided: bool
    summary: object = None


@dataclass
class TrajectoryResult:
    """Metrics of one trajectory (eq. 4.21 averages over its steps), JSON-ready via :meth:`as_dict`.

    ``steps`` counts every tick of the trajectory: its goals, the ticks the goals waited
    while the robot turned on the spot (``turn_ticks``) and the ticks of a back-off
    manoeuvre before it (``backoff_ticks``). ``predicted_collision`` is the footprint
    sweep of the planned goals over the map at decision time
    (:meth:`FootprintSweep.as_dict <trajslam_bench.planning.collision.FootprintSweep.as_dict>`).
    """

    index: int
    steps: int
    rmse_position: float
    rmse_orientation: float
    rmse_landmarks: float
    sum_trace_K: float
    sum_trace_P: float
    collided: bool
    target_error: float
    landmarks_discovered: int
    new_landmarks: int
    aborted: str | None = None
    turn_ticks: int = 0
    backoff_ticks: int = 0
    predicted_collision: dict | None = None

    def as_dict(self) -> dict:
        """Plain JSON types."""
        return {k: (float(v) if isinstance(v, (np.floating, float)) and not isinstance(v, bool) else v)
                for k, v in self.__dict__.items()}


@dataclass
class TrajectoryLog:
    """What the ticks of one trajectory produced, for scoring it.

    A back-off manoeuvre before a trajectory is logged into the same log (its ticks count
    as ``backoff_ticks``), so both are scored as one; ``n_before`` and
    ``discovered_before`` are the filter's landmarks and the discovered landmarks before
    the first of those ticks.
    """

    n_before: int
    discovered_before: int
    true: list[np.ndarray] = field(default_factory=list)
    """The true pose after each tick."""
    est: list[np.ndarray] = field(default_factory=list)
    """The estimated pose after each tick."""
    landmarks: list[np.ndarray] = field(default_factory=list)
    """The filter's landmark estimates after each tick."""
    sum_trace_K: float = 0.0
    sum_trace_P: float = 0.0
    ticks: int = 0
    backoff_ticks: int = 0
    turn_ticks: int = 0
    collided: bool = False
    aborted: str | None = None
