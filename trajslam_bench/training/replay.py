"""A replay buffer that stores the high level's map views as its network's first layer reads them.

With ``grid_pool=2`` the extractor's first operation on a map view is fixed: scale the
``uint8`` cells to ``[0, 1]`` (Stable-Baselines3's ``preprocess_obs``) and average each
2 x 2 block (:class:`~trajslam_bench.agents.td3_policy.MeanPool2x2`). Neither has
parameters, so their result is a function of the stored observation alone, yet a gradient
step computes it two or three times per side of its batch: about a quarter of the step.
:class:`PooledMapsReplayBuffer` computes it once, when a transition is added, and stores
the float32 result, which takes as many bytes as the ``uint8`` view it replaces
(8 x 36 x 36 x 4 = 8 x 72 x 72). Each element goes through the same operations as in the
network's own path, so the numbers a gradient step sees are the same bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer

from trajslam_bench.agents.td3_policy import MeanPool2x2

__all__ = ["PooledMapsReplayBuffer", "pooled_maps"]

_POOL = MeanPool2x2()


def pooled_maps(views: np.ndarray) -> np.ndarray:
    """``uint8`` map views ``(..., C, H, W)`` scaled to ``[0, 1]`` and 2 x 2 averaged, as the extractor does."""
    with th.no_grad():
        return _POOL(th.as_tensor(np.asarray(views)).float().div_(255.0)).numpy()


class PooledMapsReplayBuffer(DictReplayBuffer):
    """Stable-Baselines3's ``DictReplayBuffer`` with ``key``'s map views stored as :func:`pooled_maps` gives them.

    Its samples hold that entry as float32 ``(C, H / 2, W / 2)``; the extractor reads it
    with ``grid_pooled=True`` (see :meth:`ActionPriorTD3.preprocessed
    <trajslam_bench.training.prior_td3.ActionPriorTD3.preprocessed>`). The other entries,
    and every random draw of the sampling, are the parent's.

    Args:
        key: the observation entry of the map views (``uint8``, three dimensions, even sides).
        Other arguments: those of ``DictReplayBuffer``.
    """

    def __init__(self, buffer_size: int, observation_space: spaces.Dict, action_space: spaces.Space,
                 device: Any = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, key: str = "grid") -> None:
        space = observation_space.spaces.get(key) if isinstance(observation_space, spaces.Dict) else None
        shape = getattr(space, "shape", None)
        if (space is None or shape is None or len(shape) != 3 or shape[1] % 2 or shape[2] % 2
                or space.dtype != np.uint8):
            raise ValueError(f"PooledMapsReplayBuffer needs a uint8 (C, H, W) entry {key!r} with even H and W, "
                             f"the observation space has {space}")
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=optimize_memory_usage,
                         handle_timeout_termination=handle_timeout_termination)
        self.pooled_key = key
        pooled = (shape[0], shape[1] // 2, shape[2] // 2)
        for store in (self.observations, self.next_observations):
            store[key] = np.zeros((self.buffer_size, self.n_envs, *pooled), dtype=np.float32)

    def _pooled(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**obs, self.pooled_key: pooled_maps(obs[self.pooled_key])}

    def add(self, obs: dict[str, np.ndarray], next_obs: dict[str, np.ndarray],  # type: ignore[override]
            action: np.ndarray, reward: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """``DictReplayBuffer.add`` with the map views pooled first."""
        super().add(self._pooled(obs), self._pooled(next_obs), action, reward, done, infos)

    def to_torch(self, array: np.ndarray, copy: bool = True) -> th.Tensor:
        """The samples' arrays as tensors without the parent's second copy.

        ``_get_samples`` hands this only arrays it has just made (fancy-indexed copies and
        the results of arithmetic on them), never a view of the stored transitions.
        """
        return th.as_tensor(array, device=self.device)
