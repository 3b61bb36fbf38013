"""A goal on the map as a high-level action: Active Neural SLAM's long-term goal, planned to.

The thesis's high-level action is a sensing location in polar form, at most ``d_max``
(0.5 m) from the robot, so a policy can only ever pick among the places it could reach in
one trajectory. Active Neural SLAM's global policy instead picks a *long-term goal* anywhere
on the map and leaves the way there to a planner. With ``high_action="goal"`` the
high-level action ``(a0, a1)`` in ``[-1, 1]^2`` is such a goal, in the frame of the
arena-scale map channels (:mod:`trajslam_bench.mapping.map_channels`):

* ``a0`` forward and ``a1`` to the left of the robot, in units of the arena window's half
  side (:func:`~trajslam_bench.mapping.map_channels.arena_reach`, the grid's diagonal),
  so ``(1, 1)`` is the window's top-left pixel and every point of the map is in reach
  from anywhere in it; with ``high_action="world-goal"`` instead ``a0`` along ``+x`` and
  ``a1`` along ``+y`` from the centre of the world frame's window, in units of its half
  side (:func:`~trajslam_bench.mapping.map_channels.world_window`), so the action box is
  the ``grid_view="world-maps"`` picture and nearly all of it lies on the map;
* the goal is moved to the point nearest it that is reachable through the known free
  space (:class:`~trajslam_bench.planning.paths.FreeSpacePaths`, as ``frontier`` plans):
  a goal in unexplored space becomes the edge of the explored space closest to it;
* the sensing location is the farthest point along the shortest path there that the
  episode would place where it lies (the pure-pursuit carrot ``frontier`` uses,
  :func:`~trajslam_bench.agents.high_level.carrot_action`).

What reaches the episode is still a polar action, so a goal policy plays every track: the
Gymnasium environment converts its learner's actions with :func:`goal_to_action`, and a
trained agent converts its own (:class:`~trajslam_bench.agents.sb3_policy.SB3Policy`).
Everything here reads only the decision context (the estimated map and pose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajslam_bench.agents.high_level import carrot_action
from trajslam_bench.contract import DecisionContext
from trajslam_bench.mapping.map_channels import arena_reach, world_window
from trajslam_bench.planning.paths import FreeSpacePaths

__all__ = ["GoalPlan", "goal_point", "world_goal_point", "goal_to_action"]

CELL_SIZE = 0.02
"""Planning cell (m), ``frontier``'s."""


@dataclass(frozen=True)
class GoalPlan:
    """How a goal action became a sensing-location action.

    Attributes:
        action: the polar action the episode receives.
        goal: the world point the goal action names.
        target: the reachable point nearest ``goal`` that the path leads to.
        path: ``(k, 2)`` the shortest path from the robot to ``target`` (cell centres).
    """

    action: np.ndarray
    goal: np.ndarray
    target: np.ndarray
    path: np.ndarray


def _goal_action(action) -> np.ndarray:
    a = np.asarray(action, float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):  # before clipping, which would make inf 1
        raise ValueError(f"a goal action is 2 finite numbers, got {action!r}")
    return np.clip(a, -1.0, 1.0)


def goal_point(pose, action, reach: float) -> np.ndarray:
    """The world point of goal action ``(a0, a1)``: ``a0 * reach`` ahead of the robot and ``a1 * reach`` to its left."""
    x, y, theta = (float(v) for v in np.asarray(pose, float).reshape(-1)[:3])
    forward, left = _goal_action(action) * reach
    c, s = math.cos(theta), math.sin(theta)  # libm's, whatever SIMD kernels numpy dispatches to
    return np.array([x + c * forward - s * left, y + s * forward + c * left])


def world_goal_point(spec, action) -> np.ndarray:
    """The world point of world-frame goal action ``(a0, a1)``: the world window's centre plus ``a`` half sides."""
    centre, half = world_window(spec)
    return centre + _goal_action(action) * half


def goal_to_action(context: DecisionContext, action, high_action: str = "goal",
                   cell_size: float = CELL_SIZE) -> GoalPlan:
    """Plan from the robot to goal ``action`` over the known free space; the polar action of the first leg.

    ``high_action`` is the goal's frame: ``"goal"`` the robot's, ``"world-goal"`` the world's.

    Raises:
        ValueError: an action that is not 2 finite numbers, or a ``high_action`` that is no goal.
    """
    if high_action == "goal":
        goal = goal_point(context.pose, action, arena_reach(context.grid_spec))
    elif high_action == "world-goal":
        goal = world_goal_point(context.grid_spec, action)
    else:
        raise ValueError(f"high_action must be 'goal' or 'world-goal' to plan a goal, got {high_action!r}")
    position = np.asarray(context.pose, float)[:2]
    paths = FreeSpacePaths(context.grid, context.grid_spec, position, context.safety.margin,
                           context.safety.robot_radius, cell_size=cell_size)
    rows, cols = np.nonzero(np.isfinite(paths.distance))
    centres = paths.spec.to_world(np.column_stack((cols, rows)))
    # the first of the nearest in row-major order: a tie always goes the same way
    target = centres[int(np.argmin(np.sum((centres - goal) ** 2, axis=1)))]
    path = paths.path_to(target)
    return GoalPlan(carrot_action(context, path, target), goal, target, path)
