"""Reward choices of both levels, selected by name (``"c2"``, ``"c2+rmse"``, ``"landmarks+explored"``).

A reward is a ``+``-joined list of terms, each multiplied by its weight (default 1; pass
``reward_weights={"rmse": 20}`` to the environment). A collision replaces the sum with the
level's collision penalty (thesis eq. 4.19; ``collision_penalty_low`` / ``_high`` of
:class:`~trajslam_bench.envs.episode.EpisodeConfig`, -2000 and -200; 0 switches it off).

Low level (per trajectory):

* ``c1``: ``-sum trace(K)`` over the trajectory's ticks (eq. 4.18).
* ``c2``: ``-sum trace(P)`` over the trajectory's ticks (eq. 4.18; the default).
* ``rmse``: ``-(RMSE_position + RMSE_landmarks)`` of the trajectory, each averaged over its
  ticks (eq. 4.20, 4.21) against the ground truth, in metres. Thesis 5.4 recommends it; it is
  the benchmark's own metric, and it is training-only information (no robot has the truth).
* ``obstacle``: ``-mean over the ticks of exp(-clearance / obstacle_scale)``, the clearance
  being the true distance from the robot's edge to the nearest wall or obstacle: a smooth
  warning before the -2000 of a contact (thesis 5.4 after Botteghi et al. 2020).

High level (per sensing location):

* ``landmarks``: ``100 - 100 L_undiscovered / L_all`` after the trajectory (eq. 4.11; the
  default). Summed over an episode it rewards finding landmarks early.
* ``new-landmarks``: ``100 x`` the share of the arena's landmarks first seen on this
  trajectory; summed over an episode it is the episode's final coverage.
* ``explored``: ``100 x`` the gain, over the trajectory, of the explored share of the true
  free space (mapped free cells that are free in the ground-truth map, over all of them),
  as Active Neural SLAM rewards coverage of the ground-truth map.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any

import numpy as np

from trajslam_bench.geometry import GridSpec

__all__ = ["LOW_TERMS", "HIGH_TERMS", "RewardSpec", "parse_reward", "ObstacleCost", "ExploredShare"]

LOW_TERMS = ("c1", "c2", "rmse", "obstacle")
HIGH_TERMS = ("landmarks", "new-landmarks", "explored")


@dataclass(frozen=True)
class RewardSpec:
    """A parsed reward: its terms and their weights.

    Attributes:
        level: ``"low"`` or ``"high"``.
        terms: the terms, in the order given.
        weights: one weight per term.
        obstacle_scale: length scale (m) of the ``obstacle`` term's exponential.
    """

    level: str
    terms: tuple[str, ...]
    weights: Mapping[str, float] = field(default_factory=dict)
    obstacle_scale: float = 0.05

    @property
    def name(self) -> str:
        """The reward as it is written (``"c2+rmse"``)."""
        return "+".join(self.terms)

    def weight(self, term: str) -> float:
        return float(self.weights.get(term, 1.0))

    def as_dict(self) -> dict:
        """JSON-ready: name, terms, every term's weight, the obstacle scale."""
        out: dict[str, Any] = {"name": self.name, "weights": {t: self.weight(t) for t in self.terms}}
        if "obstacle" in self.terms:
            out["obstacle_scale"] = self.obstacle_scale
        return out

    def low_level(self, result, obstacle_cost: float = 0.0) -> float:
        """The reward of a finished, collision-free trajectory (a :class:`TrajectoryResult`)."""
        total = 0.0
        for t in self.terms:
            if t == "c1":
                value = -result.sum_trace_K
            elif t == "c2":
                value = -result.sum_trace_P
            elif t == "rmse":
                value = -(_finite(result.rmse_position) + _finite(result.rmse_landmarks))
            else:  # obstacle
                value = -obstacle_cost
            total += self.weight(t) * value
        return float(total)

    def high_level(self, coverage_before: float, coverage_after: float, explored_gain: float) -> float:
        """The reward of a collision-free sensing location (coverages in percent, gain in [0, 1])."""
        total = 0.0
        for t in self.terms:
            if t == "landmarks":
                value = coverage_after
            elif t == "new-landmarks":
                value = coverage_after - coverage_before
            else:  # explored
                value = 100.0 * explored_gain
            total += self.weight(t) * value
        return float(total)


def _finite(x: float) -> float:
    """NaN (no landmark observed yet) counts as no error."""
    return float(x) if np.isfinite(x) else 0.0


def parse_reward(reward: str | RewardSpec, level: str, weights: Mapping[str, float] | None = None,
                 obstacle_scale: float = 0.05) -> RewardSpec:
    """Parse ``"c2+rmse"`` for ``level`` into a :class:`RewardSpec`.

    Raises:
        ValueError: an unknown, repeated or other level's term, a weight for a term the
            reward lacks, a non-finite weight, or a non-positive obstacle scale.
    """
    if isinstance(reward, RewardSpec):
        return reward
    if level not in ("high", "low"):
        raise ValueError(f"level must be 'high' or 'low', got {level!r}")
    known = LOW_TERMS if level == "low" else HIGH_TERMS
    if not isinstance(reward, str) or not reward.strip():
        raise ValueError(f"reward must be terms joined by '+' (one of {', '.join(known)}), got {reward!r}")
    terms = tuple(t.strip() for t in reward.split("+"))
    for t in terms:
        if t not in known:
            other = HIGH_TERMS if level == "low" else LOW_TERMS
            hint = f" ({t!r} is a {'high' if level == 'low' else 'low'}-level term)" if t in other else ""
            raise ValueError(f"unknown {level}-level reward term {t!r}{hint}; one of {', '.join(known)}")
    if len(set(terms)) != len(terms):
        raise ValueError(f"reward {reward!r} repeats a term")
    weights = dict(weights or {})
    for k, v in weights.items():
        if k not in terms:
            raise ValueError(f"a weight for {k!r}, which the reward {reward!r} does not have")
        if not np.isfinite(float(v)):
            raise ValueError(f"the weight of {k!r} must be finite, got {v!r}")
    if not obstacle_scale > 0:
        raise ValueError(f"obstacle_scale must be > 0 m, got {obstacle_scale!r}")
    return RewardSpec(level, terms, {k: float(v) for k, v in weights.items()}, float(obstacle_scale))


class ObstacleCost:
    """Collects the true clearance of every tick of a trajectory (an ``Episode.on_tick`` observer).

    :meth:`take` returns the mean of ``exp(-clearance / scale)`` over the ticks seen since
    the last call, the clearance being measured from the robot's edge to the arena's boxes.
    """

    def __init__(self, episode, scale: float, robot_radius: float) -> None:
        self.episode = episode
        self.scale = float(scale)
        self.robot_radius = float(robot_radius)
        self.points: list[np.ndarray] = []

    def __call__(self, record) -> None:
        self.points.append(np.asarray(record.pose_true[:2], float))

    def take(self) -> float:
        if not self.points:
            return 0.0
        clearance = self.episode.arena.clearance(np.array(self.points)) - self.robot_radius
        self.points = []
        return float(np.mean(np.exp(-np.maximum(clearance, 0.0) / self.scale)))


class ExploredShare:
    """Explored share of the true free space of an episode's arena (the ground-truth mask is cached)."""

    def __init__(self) -> None:
        self._key: tuple[int | None, GridSpec] | None = None  # (episode seed, grid) the mask is of
        self._free: np.ndarray | None = None

    def __call__(self, episode) -> float:
        key = (episode.world.episode_seed, episode.spec)
        if key != self._key or self._free is None:  # the mask and its key are set together
            self._free = episode.ground_truth_grid() >= 128
            self._key = key
        n = int(np.count_nonzero(self._free))
        if n == 0:
            return 0.0
        from trajslam_bench.mapping.occupancy_grid import FREE

        return float(np.count_nonzero((episode.mapper.grid == FREE) & self._free)) / n
