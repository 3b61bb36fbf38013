"""Actions of a trained Stable-Baselines3 policy that do not depend on the CPU that computes them.

A float32 forward pass gives different last digits under different kernel sets (AVX-512,
AVX2, or torch's generic kernels; a different BLAS blocking; another thread count), and a
last-digit difference in an action can change a later decision and so a whole episode.
The benchmark therefore evaluates learned agents with :class:`CPUIndependentActor`:

1. the policy's actor runs on a float64 copy of its weights (the float32 weights are
   exact in float64), so the kernel sets differ only around 1e-16 of the action;
2. the action is rounded to a grid of :data:`ACTION_GRID` (2^-30, about 1e-9), far coarser
   than that difference and far finer than anything the loop can tell apart.

An action can still differ across CPUs when its exact value lies within ~1e-16 of a grid
boundary: a chance of about 1e-7 per action component, a few in a million episodes.

Supported: deterministic TD3, DDPG and SAC actors (the suite's own and SB3's standard
policies, any observation space SB3 handles). Other algorithms act through SB3's float32
``predict`` and are rounded the same way; their actions may then depend on the CPU.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

__all__ = ["ACTION_GRID", "round_action", "CPUIndependentActor"]

_GRID_EXPONENT = 30
ACTION_GRID = 2.0 ** -_GRID_EXPONENT
"""Spacing of the grid a learned agent's action is rounded to (2^-30: exact in binary)."""


def round_action(action: Any) -> np.ndarray:
    """``action`` rounded to the nearest multiple of :data:`ACTION_GRID` (float64)."""
    a = np.asarray(action, dtype=np.float64)
    return np.ldexp(np.rint(np.ldexp(a, _GRID_EXPONENT)), -_GRID_EXPONENT)


class CPUIndependentActor:
    """The deterministic action of a Stable-Baselines3 model, in float64 and rounded.

    Args:
        model: a loaded SB3 model or its policy (the policy is copied; the original is left
            as it is).
    """

    def __init__(self, model: Any) -> None:
        policy = getattr(model, "policy", model)
        actor = getattr(policy, "actor", None)
        self.kind = ("td3" if actor is not None and hasattr(actor, "mu") and not hasattr(actor, "latent_pi")
                     else "sac" if actor is not None and hasattr(actor, "latent_pi")
                     and not getattr(actor, "use_sde", False) else "predict")
        self._model = model
        if self.kind != "predict":
            # deepcopy keeps shared submodules shared (an actor reading its critic's extractor)
            self._policy = copy.deepcopy(policy).double()
            self._policy.set_training_mode(False)

    def _preprocess(self, obs: Any) -> Any:
        import torch as th
        from gymnasium import spaces
        from stable_baselines3.common.preprocessing import is_image_space

        space = self._policy.observation_space
        normalize = getattr(self._policy, "normalize_images", True)

        def one(t, sp):
            if isinstance(sp, spaces.Box) and normalize and is_image_space(sp):
                return t.to(th.float64) / 255.0
            return t.to(th.float64)

        if isinstance(space, spaces.Dict):
            return {k: one(obs[k], space[k]) for k in space.spaces}
        return one(obs, space)

    def __call__(self, observation: Any) -> np.ndarray:
        """The action for one observation of the model's observation space."""
        if self.kind == "predict":
            action, _ = self._model.predict(observation, deterministic=True)
            return round_action(action).reshape(-1)
        import torch as th

        policy, actor = self._policy, self._policy.actor
        with th.no_grad():
            obs, _ = policy.obs_to_tensor(observation)
            features = actor.features_extractor(self._preprocess(obs))
            if self.kind == "td3":
                out = actor.mu(features)
            else:  # SAC's deterministic action: tanh of the mean
                out = th.tanh(actor.mu(actor.latent_pi(features)))
        action = out.cpu().numpy().reshape((-1, *policy.action_space.shape)).astype(np.float64)
        if policy.squash_output:
            action = policy.unscale_action(action)
        else:
            action = np.clip(action, policy.action_space.low, policy.action_space.high)
        return round_action(action).reshape(-1)
