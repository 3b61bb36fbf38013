"""Environments that step while the learner updates: :class:`OverlappedVecEnv`.

Stable-Baselines3 alternates: the environments step, then the learner runs its gradient
steps, so with the environments in their own processes one core waits while the other
works. Here ``step_async`` sends the actions to the environments' processes and then runs
the learner's held-back gradient steps (:meth:`~trajslam_bench.training.prior_td3.ActionPriorTD3.run_pending`)
before ``step_wait`` collects the results: both happen at once, on different cores.
``trajslam-bench train --overlap`` sets it up.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

__all__ = ["OverlappedVecEnv"]


class OverlappedVecEnv(VecEnvWrapper):
    """Runs ``hook()`` (the learner's held-back gradient steps) while the environments step.

    Args:
        venv: the environments (a ``SubprocVecEnv``, for the two to run at once).
        hook: called once per vector step, after the actions are sent (set it once the
            model exists).
    """

    def __init__(self, venv: VecEnv, hook: Callable[[], None] | None = None) -> None:
        super().__init__(venv)
        self.hook = hook

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)
        if self.hook is not None:
            self.hook()

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def reset(self) -> VecEnvObs:
        return self.venv.reset()
