"""How an episode's exploration progressed: distance travelled, landmark discoveries, per-trajectory samples.

An :class:`~trajslam_bench.envs.episode.Episode` keeps one :class:`ExplorationProgress`,
fed by the loop itself; it only reads what the loop already computed (the simulator's pose
of each tick, the discovered landmarks, the occupancy grid) and changes nothing the
episode does.

* **Distance** (m): the true path length of the robot's base, the sum over control ticks
  of the straight distance between the simulator's base positions ``(x, y)`` at one tick
  and the next (tick 0 is the start pose).
* **Discoveries**: one entry per tick at which the number of observed landmarks rose (and
  one for tick 0): the tick, the distance travelled then and the count. The coverage
  against ticks and against distance is the step function these entries define, exact to
  the tick.
* **Samples**: one per decision, at the end of every trajectory (and one for tick 0): the
  tick, the distance, the coverage (%), the explored share of the map (as the episode's
  final ``explored_share``) and the trajectory's landmark RMSE (``None`` for tick 0 and
  for a trajectory with no mapped landmark).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from trajslam_bench.mapping import explored_share

if TYPE_CHECKING:
    from trajslam_bench.envs.episode import Episode

__all__ = ["ExplorationProgress", "SAMPLE_COLUMNS", "DISCOVERY_COLUMNS"]

SAMPLE_COLUMNS = ("tick", "distance_m", "coverage", "explored_share", "rmse_landmarks")
"""The columns of :meth:`ExplorationProgress.samples`."""
DISCOVERY_COLUMNS = ("tick", "distance_m", "landmarks")
"""The columns of :meth:`ExplorationProgress.discoveries`."""


class ExplorationProgress:
    """Distance, discoveries and per-trajectory samples of one episode (see the module docstring).

    Args:
        episode: the episode, just reset (its tick-0 frame and discoveries are read).
    """

    def __init__(self, episode: Episode) -> None:
        self._episode = episode
        self.distance = 0.0
        self._position = np.asarray(episode.frame.pose_true, float)[:2].copy()
        self._count = int(episode.discovered.sum())
        self._discoveries: list[tuple[int, float, int]] = [(0, 0.0, self._count)]
        self._samples: list[tuple[int, float, float, float, float]] = []
        self.sample(float("nan"))

    def tick(self, pose_true: np.ndarray) -> None:
        """Count one control tick: the base moved to ``pose_true``; discoveries are read from the episode."""
        position = np.asarray(pose_true, float)[:2]
        self.distance += math.hypot(float(position[0] - self._position[0]), float(position[1] - self._position[1]))
        self._position = position.copy()
        count = int(self._episode.discovered.sum())
        if count != self._count:
            self._count = count
            self._discoveries.append((int(self._episode.tick), self.distance, count))

    def sample(self, rmse_landmarks: float) -> None:
        """Record the state at the end of a trajectory whose landmark RMSE was ``rmse_landmarks``."""
        ep = self._episode
        share = explored_share(ep.mapper.grid, ep.ground_truth_grid())
        self._samples.append((int(ep.tick), self.distance, float(ep.coverage), float(share), float(rmse_landmarks)))

    def samples(self) -> dict[str, list[Any]]:
        """The per-trajectory samples as columns (:data:`SAMPLE_COLUMNS`), NaN as ``None``."""
        return _columns(SAMPLE_COLUMNS, self._samples)

    def discoveries(self) -> dict[str, list[Any]]:
        """The discovery entries as columns (:data:`DISCOVERY_COLUMNS`)."""
        return _columns(DISCOVERY_COLUMNS, self._discoveries)

    def first_reaching(self, percent: int) -> tuple[int | None, float | None]:
        """``(tick, distance)`` at which at least ``percent`` % of the landmarks were observed, or ``None``s."""
        n = len(self._episode.discovered)
        for tick, distance, count in self._discoveries:
            if 100 * count >= percent * n:  # integers: no rounding at the threshold
                return tick, distance
        return None, None


def _columns(names: tuple[str, ...], rows: list[tuple]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for i, name in enumerate(names):
        out[name] = [None if isinstance(r[i], float) and not math.isfinite(r[i]) else r[i] for r in rows]
    return out
