"""A horizon longer than the registered one takes effect through ``gymnasium.make``.

Both environments register ``max_episode_steps`` (:data:`trajslam_bench.MAX_EPISODE_STEPS`,
the default ``n_trajectories``) so the wrappers that need a horizon know it. ``gym.make``
wraps every environment in a ``TimeLimit`` of that registered value, which alone would cut
``gym.make(..., n_trajectories=20)`` at 10 steps. :class:`FollowHorizon`, registered as the
environments' additional wrapper, lengthens that ``TimeLimit`` to ``n_trajectories``, unless
``gym.make`` was given a ``max_episode_steps`` of its own other than the registered one.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.wrappers import TimeLimit

__all__ = ["FollowHorizon"]


class FollowHorizon(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Lengthen the registered ``TimeLimit`` beneath it to the environment's ``n_trajectories``.

    A pass-through wrapper otherwise: steps, resets and spaces are the environment's.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        from trajslam_bench import MAX_EPISODE_STEPS

        config = getattr(env.unwrapped, "config", None)
        horizon = int(getattr(config, "n_trajectories", 0) or 0)
        inner: Any = env
        while isinstance(inner, gym.Wrapper):
            if isinstance(inner, TimeLimit):
                # a limit other than the registered one was asked for explicitly: it stands
                if inner._max_episode_steps == MAX_EPISODE_STEPS and horizon > MAX_EPISODE_STEPS:
                    inner._max_episode_steps = horizon
                    inner._cached_spec = None
                break
            inner = inner.env
