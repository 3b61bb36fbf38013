"""A level's Gymnasium environment seen through DeepMind's ``dm_env.Environment`` interface."""

from __future__ import annotations

from typing import Any, cast

import dm_env
import numpy as np
from dm_control.rl.control import FLAT_OBSERVATION_KEY, flatten_observation
from dm_env import specs
from gymnasium import spaces

from trajslam_bench.envs.episode_env import EpisodeEnv

__all__ = ["Environment", "box_spec"]


def box_spec(box: spaces.Box, name: str) -> specs.BoundedArray:
    """The ``dm_env`` spec of a Gymnasium ``Box``: same shape, dtype and bounds."""
    return specs.BoundedArray(box.shape, box.dtype, box.low, box.high, name=name)


class Environment(dm_env.Environment):
    """``dm_env.Environment`` over one of the suite's Gymnasium environments.

    One ``step`` is one step of the Gymnasium environment (a trajectory at the low level,
    a sensing location at the high level), with the same observations and rewards.
    Episodes end with a ``LAST`` step whose discount is 0.0 when the Gymnasium environment
    *terminated* (collision; at the high level also every landmark found) and 1.0 when it
    was *truncated* (trajectory budget spent, or the episode aborted), as ``dm_env``
    defines termination and truncation. An episode that is over at its reset already (no
    valid sensing location from the start) gives, on the next ``step``, a ``LAST`` step with
    reward 0.0 and discount 1.0 where the Gymnasium environment would refuse to step.

    Seeding follows the Gymnasium environment: the first ``reset()`` is its
    ``reset(seed=seed)``, later ones its ``reset()``, so the sequence of episodes is the one
    the Gymnasium environment plays from that seed.

    Args:
        gym_env: the Gymnasium environment (``LowLevelEnv`` or ``HighLevelEnv``).
        seed: seed of the first episode; ``None`` lets the environment draw one.
        flat_observation: concatenate the observation entries into one float32 vector
            under ``"observations"`` (dm_control's ``flatten_observation``: keys in sorted
            order; the uint8 grid becomes float32 with the same values).
    """

    def __init__(self, gym_env: EpisodeEnv, seed: int | None = None, flat_observation: bool = False) -> None:
        if not isinstance(gym_env, EpisodeEnv):
            raise TypeError(f"gym_env must be a trajslam_bench LowLevelEnv or HighLevelEnv, "
                            f"got {type(gym_env).__name__}")
        self._env = gym_env
        self._seed = None if seed is None else int(seed)
        self._flat = bool(flat_observation)
        self._started = False  # the first reset uses the seed
        self._need_reset = True
        self._info: dict = {}
        self._last: dict[str, np.ndarray] | None = None
        # every entry of the levels' observation spaces is a Box
        entries = cast("dict[str, spaces.Box]", gym_env.observation_space.spaces)
        if self._flat:
            low = flatten_observation({k: box.low for k, box in entries.items()})[FLAT_OBSERVATION_KEY]
            high = flatten_observation({k: box.high for k, box in entries.items()})[FLAT_OBSERVATION_KEY]
            self._observation_spec = {FLAT_OBSERVATION_KEY: specs.BoundedArray(
                low.shape, np.float32, low.astype(np.float32), high.astype(np.float32), name=FLAT_OBSERVATION_KEY)}
        else:
            self._observation_spec = {k: box_spec(box, k) for k, box in entries.items()}
        self._action_spec = box_spec(gym_env.action_space, "action")

    # ------------------------------------------------------------------ dm_env API
    def reset(self) -> dm_env.TimeStep:
        """Start the next episode; a ``FIRST`` step."""
        if self._started:
            obs, info = self._env.reset()
        else:
            obs, info = self._env.reset(seed=self._seed)
            self._started = True
        self._info = info
        self._need_reset = False
        self._last = self._observation(obs)
        return dm_env.restart(self._last)

    def step(self, action) -> dm_env.TimeStep:
        """One step of the Gymnasium environment (a new episode after ``LAST`` or at first)."""
        if self._need_reset:
            return self.reset()
        episode = self._env.episode
        if episode.done:  # over at its reset already (no valid sensing location): nothing to do
            self._need_reset = True
            self._info = {"aborted": episode.aborted or ""}
            return dm_env.truncation(0.0, self._last)
        obs, reward, terminated, truncated, info = self._env.step(np.asarray(action))
        self._info = info
        observation = self._observation(obs)
        if terminated:
            self._need_reset = True
            return dm_env.termination(reward, observation)
        if truncated:
            self._need_reset = True
            return dm_env.truncation(reward, observation)
        return dm_env.transition(reward, observation)

    def observation_spec(self) -> dict[str, specs.BoundedArray]:
        """One ``BoundedArray`` per observation entry (the Gymnasium ``Dict`` of ``Box``es)."""
        return dict(self._observation_spec)

    def action_spec(self) -> specs.BoundedArray:
        """``BoundedArray`` in ``[-1, 1]``: 3 values at the low level, 2 at the high level."""
        return self._action_spec

    def close(self) -> None:
        self._env.close()

    # ------------------------------------------------------------------ extras
    @property
    def gym_env(self) -> EpisodeEnv:
        """The Gymnasium environment underneath (its ``episode``, ``config``, ``render``)."""
        return self._env

    @property
    def info(self) -> dict[str, Any]:
        """The Gymnasium ``info`` of the last ``reset``/``step`` (metrics, coverage, aborted)."""
        return self._info

    def _observation(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self._flat:
            return {FLAT_OBSERVATION_KEY: flatten_observation(dict(obs))[FLAT_OBSERVATION_KEY].astype(np.float32)}
        return obs
