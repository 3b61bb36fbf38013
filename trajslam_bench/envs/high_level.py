"""``trajslam_bench/HighLevel-v0``: one step = one sensing location, reached by a low-level planner.

The agent picks a sensing location in polar form around the robot (thesis 4.3.2; invalid
directions snap to the LIDAR's valid region, distances are clipped to it), or with
``high_action="goal"`` a long-term goal on the map that a planner leads it towards
(:mod:`trajslam_bench.agents.map_goal`); a pluggable low-level planner shapes the
trajectory there. Reward (eq. 4.11):
``100 - 100 * L_undiscovered / L_all`` after the trajectory, ``collision_penalty_high``
(-200) on a collision. An episode has at most ``n_trajectories`` (10) steps and ends when
every landmark is discovered. Other rewards (the landmarks found on this trajectory, the
explored share of the true free space) are in :mod:`trajslam_bench.envs.rewards`.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces

from trajslam_bench.agents.map_goal import goal_to_action
from trajslam_bench.contract import DEFAULT_PARTNER, Agent, check_high_action
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.envs.episode_env import EpisodeEnv
from trajslam_bench.envs.observations import high_level_observation, high_level_space
from trajslam_bench.envs.decisions import choose_trajectory_action
from trajslam_bench.envs.infos import sensing_info, text, trajectory_info
from trajslam_bench.envs.rewards import ExploredShare, parse_reward
from trajslam_bench.registry import make_agent
from trajslam_bench.seeding import agent_seed

__all__ = ["HighLevelEnv"]


class HighLevelEnv(EpisodeEnv):
    """Gymnasium environment of the sensing-location (high-level) policy.

    Args:
        scenario: scenario name or MJCF path.
        low: the low-level planner: an agent name (``shortest-path`` by default) or an
            :class:`Agent` (for instance a trained TD3 trajectory policy).
        reward: ``"landmarks"`` (eq. 4.11, the default), ``"new-landmarks"``, ``"explored"``
            or terms joined by ``+`` (see :mod:`trajslam_bench.envs.rewards`).
        reward_weights: weight per reward term (default 1 each).
        high_action: ``"polar"`` (the thesis's sensing location, the default) or ``"goal"``: the
            action is a goal on the map (:func:`~trajslam_bench.agents.map_goal.goal_to_action`
            turns it into the polar action the episode takes).
        config: further :class:`EpisodeConfig` fields.
        render_mode: ``None``, ``"rgb_array"`` (the picture of the last tick) or
            ``"rgb_array_list"`` (every tick's frame); see
            :class:`~trajslam_bench.envs.episode_env.EpisodeEnv`.

    Every ``info`` key has the same type and shape at every step (so
    ``gymnasium.make_vec`` can stack them); "none" is a sentinel (see
    :mod:`trajslam_bench.envs.infos`):

    * ``reset``: ``episode_seed`` (int), ``coverage`` (float, % of landmarks seen),
      ``aborted`` (str, ``""``);
    * ``step``: ``sensing``, where the action put the sensing location: ``distance`` (m),
      ``angle`` (rad, robot frame) (floats, nan when none was placed), ``angle_snapped``,
      ``distance_clipped``, ``backed_off`` (bools); the trajectory's metrics, the same keys
      as :class:`~trajslam_bench.envs.LowLevelEnv`'s (``index`` -1, counts 0, metrics nan
      when no trajectory ran), ``predicted_collision`` among them; ``coverage`` (float) and
      ``aborted`` (str, ``""`` unless a fault or no valid sensing location ended the episode);
      with ``high_action="goal"`` also ``goal``, the world point the action named, and
      ``goal_target``, the reachable point nearest it that the plan leads to (``(2,)`` each).
    """

    def __init__(self, scenario: str = "landmarks-15", low: str | Agent = DEFAULT_PARTNER["high"],
                 render_mode: str | None = None, reward: str = "landmarks",
                 reward_weights: Mapping[str, float] | None = None, high_action: str = "polar",
                 **config: Any) -> None:
        self.high_action = check_high_action(high_action)
        self.reward_spec = parse_reward(reward, "high", reward_weights)
        super().__init__(EpisodeConfig(scenario=scenario, **config), render_mode)
        self._explored = ExploredShare() if "explored" in self.reward_spec.terms else None
        self.low = make_agent("low", low)
        self.observation_space = high_level_space(self.config.max_landmarks, self.config.lidar.n_rays,
                                                  grid_view=self.config.grid_view)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        return high_level_observation(self.episode, self.config.max_landmarks)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start_episode(seed)
        self.episode.follow_fixed = False
        self.low.reset(agent_seed(self._episode_seed, "low"))
        return self._obs(), self._reset_info()

    def step(self, action):
        ep = self.episode
        self._check_running()
        coverage_before = ep.coverage
        explored_before = self._explored(ep) if self._explored is not None else 0.0
        n_before = ep.n_done
        action = np.asarray(action, dtype=float)
        plan = goal_to_action(ep.context("high"), action, self.high_action) if self.high_action != "polar" else None
        placed = ep.set_target(plan.action if plan is not None else action)
        end = None
        if not ep.done:
            ep.run_trajectory(choose_trajectory_action(ep, self.low))
            end = ep.trajectory.goals[-1]
        # a back-off that touched a wall is scored as this step's trajectory
        result = ep.trajectories[-1] if ep.n_done > n_before else None
        info: dict = {"sensing": sensing_info(placed), **trajectory_info(result, end)}
        if plan is not None:
            info.update(goal=plan.goal.copy(), goal_target=plan.target.copy())
        if ep.collided:
            reward = self.config.collision_penalty_high
        else:
            gain = self._explored(ep) - explored_before if self._explored is not None else 0.0
            reward = self.reward_spec.high_level(coverage_before, ep.coverage, gain)
        terminated = bool(ep.collided or ep.all_discovered)
        truncated = bool(ep.done and not terminated)
        info.update(coverage=float(ep.coverage), aborted=text(ep.aborted))
        return self._obs(), float(reward), terminated, truncated, info
