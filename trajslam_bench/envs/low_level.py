"""``trajslam_bench/LowLevel-v0``: one step = one trajectory to a sensing location.

The agent shapes the cubic Bezier (eq. 4.13 to 4.17) from the robot to the sensing
location a pluggable high-level planner chose; the loop follows its 25 goals with the PD
controller through the physics, the filter and the mapper. Reward (eq. 4.18):
``R_c1 = -sum trace(K)`` or ``R_c2 = -sum trace(P)`` over the trajectory's ticks, and
``collision_penalty_low`` (-2000) on a collision, which ends the episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from trajslam_bench.contract import Agent
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.envs.episode_env import EpisodeEnv
from trajslam_bench.envs.observations import low_level_observation, low_level_space
from trajslam_bench.envs.decisions import FIXED, choose_target
from trajslam_bench.registry import make_agent
from trajslam_bench.seeding import agent_seed

__all__ = ["LowLevelEnv"]

REWARDS = ("c1", "c2")


class LowLevelEnv(EpisodeEnv):
    """Gymnasium environment of the trajectory (low-level) policy.

    Args:
        scenario: scenario name or MJCF path.
        reward: ``"c2"`` (``-sum trace(P)``, the thesis's better reward) or ``"c1"``
            (``-sum trace(K)``).
        high: the high-level planner choosing sensing locations: an agent name
            (``nearest-landmark`` by default), an :class:`Agent`, or ``"fixed"`` for the
            scenario's prescribed locations (the default where a scenario has them).
        config: further :class:`EpisodeConfig` fields (noise, n_trajectories, ...).

    ``info`` after each step holds the trajectory's metrics (RMSEs, traces, collided,
    target error), the coverage so far and, at the end, ``"aborted"`` if the episode was
    cut short by a fault or by no valid sensing location.
    """

    def __init__(self, scenario: str = "landmarks-30", reward: str = "c2", high: str | Agent | None = None,
                 render_mode: str | None = None, **config: Any) -> None:
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        self.reward_kind = reward
        super().__init__(EpisodeConfig(scenario=scenario, **config), render_mode)
        high = high if high is not None else (FIXED if self.episode.world.scenario.has_fixed_locations
                                              else "nearest-landmark")
        self.high = None if high == FIXED else make_agent("high", high)
        n_rays = self.config.lidar.n_rays
        self.observation_space = low_level_space(self.config.max_landmarks, n_rays)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        return low_level_observation(self.episode, self.config.max_landmarks)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._start_episode(seed)
        if self.high is not None:
            self.high.reset(agent_seed(self.episode.world.episode_seed, "high"))
        self.episode.follow_fixed = self.high is None
        choose_target(self.episode, self.high)
        return self._obs(), {"episode_seed": self.episode.world.episode_seed, "aborted": self.episode.aborted}

    def step(self, action):
        ep = self.episode
        self._check_running()
        result = ep.run_trajectory(np.asarray(action, dtype=float))
        if result.collided:
            reward = self.config.collision_penalty_low
        else:
            reward = -(result.sum_trace_K if self.reward_kind == "c1" else result.sum_trace_P)
        if not ep.done:
            choose_target(ep, self.high)
        terminated = bool(ep.collided or (ep.done and ep.aborted is None and ep.n_done < self.config.n_trajectories))
        truncated = bool(ep.done and not terminated)
        info = {**result.as_dict(), "coverage": ep.coverage, "aborted": ep.aborted}
        return self._obs(), float(reward), terminated, truncated, info
