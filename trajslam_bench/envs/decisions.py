"""The two decisions of the hierarchy, as the loop asks agents for them.

Both Gymnasium environments and the benchmark's runner call these, so an agent sees the
same observation and context whichever of them drives the episode.
"""

from __future__ import annotations

import numpy as np

from trajslam_bench.contract import Agent
from trajslam_bench.envs.episode import Episode
from trajslam_bench.envs.observations import high_level_observation, low_level_observation

__all__ = ["choose_target", "choose_trajectory_action"]


def _privileged(agent: Agent) -> bool:
    # only an agent that declares it (and is marked on the leaderboard for it) sees the truth
    return getattr(agent, "privileged", False) is True


def choose_target(episode: Episode, high: Agent) -> dict:
    """Let ``high`` pick the next sensing location.

    Returns the placement details of :meth:`Episode.set_target` (``{}`` for the location
    of a ``prescribed`` agent, which is used as it is).
    """
    obs = high_level_observation(episode, episode.config.max_landmarks)
    action = high.act(obs, episode.context("high", privileged=_privileged(high)))
    if high.prescribed:
        episode.set_target_point(action)
        return {}
    return episode.set_target(action)


def choose_trajectory_action(episode: Episode, low: Agent) -> np.ndarray:
    """Let ``low`` shape the trajectory to the current sensing location."""
    obs = low_level_observation(episode, episode.config.max_landmarks)
    return np.asarray(low.act(obs, episode.context("low", privileged=_privileged(low))), float)
