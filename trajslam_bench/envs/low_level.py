"""``trajslam_bench/LowLevel-v0``: one step = one trajectory to a sensing location.

The agent shapes the cubic Bezier (eq. 4.13 to 4.17) from the robot to the sensing
location a pluggable high-level planner chose; the loop follows its 25 goals with the PD
controller through the physics, the filter and the mapper. Reward (eq. 4.18):
``R_c1 = -sum trace(K)`` or ``R_c2 = -sum trace(P)`` over the trajectory's ticks, and
``collision_penalty_low`` (-2000) on a collision, which ends the episode. Further reward
terms (a ground-truth RMSE term, an obstacle-distance penalty) and their weights are in
:mod:`trajslam_bench.envs.rewards`.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces

from trajslam_bench.contract import DEFAULT_PARTNER, PRESCRIBED, Agent
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.envs.episode_env import EpisodeEnv
from trajslam_bench.envs.observations import low_level_observation, low_level_space
from trajslam_bench.envs.decisions import choose_target
from trajslam_bench.envs.infos import text, trajectory_info
from trajslam_bench.envs.rewards import LOW_TERMS, ObstacleCost, parse_reward
from trajslam_bench.registry import make_agent
from trajslam_bench.seeding import agent_seed

__all__ = ["LowLevelEnv"]

REWARDS = LOW_TERMS


class LowLevelEnv(EpisodeEnv):
    """Gymnasium environment of the trajectory (low-level) policy.

    Args:
        scenario: scenario name or MJCF path.
        reward: ``"c2"`` (``-sum trace(P)``, the thesis's better reward), ``"c1"``
            (``-sum trace(K)``), or terms joined by ``+`` (``"c2+rmse+obstacle"``; see
            :mod:`trajslam_bench.envs.rewards`).
        reward_weights: weight per reward term (default 1 each).
        obstacle_scale: length scale (m) of the ``obstacle`` term.
        high: the high-level planner choosing sensing locations: an agent name
            (``nearest-landmark`` by default), an :class:`Agent`, or ``"fixed"`` for the
            scenario's prescribed locations (the default where a scenario has them).
        config: further :class:`EpisodeConfig` fields (noise, n_trajectories, ...).
        render_mode: ``None``, ``"rgb_array"`` (the picture of the last tick) or
            ``"rgb_array_list"`` (every tick's frame); see
            :class:`~trajslam_bench.envs.episode_env.EpisodeEnv`.

    Every ``info`` key has the same type and shape at every step (so
    ``gymnasium.make_vec`` can stack them); "none" is a sentinel (see
    :mod:`trajslam_bench.envs.infos`):

    * ``reset``: ``episode_seed`` (int), ``coverage`` (float, % of landmarks seen),
      ``aborted`` (str, ``""`` unless the episode is over already: no valid sensing location);
    * ``step``: the trajectory's metrics: ``index`` (int), ``steps``, ``turn_ticks``,
      ``backoff_ticks``, ``landmarks_discovered``, ``new_landmarks`` (ints),
      ``rmse_position``, ``rmse_orientation``, ``rmse_landmarks`` (m or rad; nan when
      undefined), ``sum_trace_K``, ``sum_trace_P``, ``target_error`` (m) (floats),
      ``collided`` (bool); ``predicted_collision``, the footprint swept along the planned
      goals before driving: ``collides`` (bool), ``index`` (int, -1 when none), ``point``
      (float64 ``(2,)``, the first contact, else the plan's last goal), ``cause`` (str ``"occupied"`` / ``"unknown"`` /
      ``"outside"``, ``""`` when none), ``clearance`` (float, m); then ``coverage`` (float)
      and ``aborted`` (str: why a fault or no valid sensing location cut the episode short,
      ``""`` otherwise).
    """

    def __init__(self, scenario: str = "landmarks-30", reward: str = "c2", high: str | Agent | None = None,
                 render_mode: str | None = None, reward_weights: Mapping[str, float] | None = None,
                 obstacle_scale: float = 0.05, **config: Any) -> None:
        self.reward_spec = parse_reward(reward, "low", reward_weights, obstacle_scale)
        self.reward_kind = self.reward_spec.name
        super().__init__(EpisodeConfig(scenario=scenario, **config), render_mode)
        self._obstacle = None
        if "obstacle" in self.reward_spec.terms:
            self._obstacle = ObstacleCost(self.episode, obstacle_scale, self.config.safety.robot_radius)
            self._add_tick_observer(self._obstacle)
        high = high if high is not None else (PRESCRIBED if self.episode.world.scenario.has_fixed_locations
                                              else DEFAULT_PARTNER["low"])
        self.high = make_agent("high", high)
        n_rays = self.config.lidar.n_rays
        self.observation_space = low_level_space(self.config.max_landmarks, n_rays)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        return low_level_observation(self.episode, self.config.max_landmarks)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start_episode(seed)
        self.high.reset(agent_seed(self._episode_seed, "high"))
        self.episode.follow_fixed = self.high.prescribed
        choose_target(self.episode, self.high)
        return self._obs(), self._reset_info()

    def step(self, action):
        ep = self.episode
        self._check_running()
        result = ep.run_trajectory(np.asarray(action, dtype=float))
        obstacle = self._obstacle.take() if self._obstacle is not None else 0.0
        if result.collided:
            reward = self.config.collision_penalty_low
        else:
            reward = self.reward_spec.low_level(result, obstacle)
        if not ep.done:
            choose_target(ep, self.high)
        terminated = bool(ep.collided or (ep.done and ep.aborted is None and ep.n_done < self.config.n_trajectories))
        truncated = bool(ep.done and not terminated)
        info = {**trajectory_info(result, ep.trajectory.goals[-1]), "coverage": float(ep.coverage),
                "aborted": text(ep.aborted)}
        return self._obs(), float(reward), terminated, truncated, info
