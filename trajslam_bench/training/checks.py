"""Stable-Baselines3's ``VecCheckNan``, stopping a training run with a :class:`TrainingError` that says where.

``VecCheckNan`` finds the NaN or infinity in an action, observation or reward; this
subclass adds what a training run needs beyond it: the workers whose values are bad, the
vector steps taken, and that the last checkpoint is kept, in an error the command line
reports as such.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv

from trajslam_bench.training.checkpoints import TrainingError

__all__ = ["FiniteCheck"]

# VecCheckNan's names of the checked values -> the words of the error
_WHAT = {"actions": "action", "observations": "observation", "rewards": "reward", "dones": "done flag"}
_EVENT = {"step_async": "(from the policy)", "step_wait": "(from the environment)", "reset": "(at reset)"}


class FiniteCheck(VecCheckNan):
    """``VecCheckNan(raise_exception=True)`` whose error is a :class:`TrainingError` naming the workers.

    Args:
        venv: the training environments.
        checkpoints: the run's checkpoint folder (named in the error as kept).
    """

    def __init__(self, venv: VecEnv, checkpoints: Path) -> None:
        super().__init__(venv, raise_exception=True)
        self.checkpoints = checkpoints
        self.steps = 0
        self._bad: list[tuple[str, list[int]]] = []

    def check_array_value(self, name: str, value: np.ndarray) -> list[tuple[str, str]]:
        """VecCheckNan's check of one array, remembering which workers (rows) are not finite."""
        found = super().check_array_value(name, value)
        if found:
            arr = np.asarray(value, dtype=float)
            rows = ~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1) if arr.ndim else np.array([True])
            self._bad.append((name, [int(i) for i in np.flatnonzero(rows)]))
        return found

    def _raise(self, exc: ValueError, event: str) -> NoReturn:
        if not self._bad:  # a ValueError of the environments themselves, not of the check
            raise exc
        name, workers = self._bad[0]
        kind, _, key = name.partition(".")
        what = _WHAT.get(kind, kind) + (f" {key!r}" if key else "")
        raise TrainingError(f"non-finite value (NaN or inf) in the {what} of worker(s) {workers} {_EVENT[event]} "
                            f"after {self.steps} vector steps of this session; training stopped, the last "
                            f"checkpoint in {self.checkpoints} is kept") from exc

    def step_async(self, actions: np.ndarray) -> None:
        try:
            super().step_async(actions)
        except ValueError as exc:
            self._raise(exc, "step_async")

    def step_wait(self) -> Any:
        self.steps += 1
        try:
            return super().step_wait()
        except ValueError as exc:
            self._raise(exc, "step_wait")

    def reset(self) -> Any:
        try:
            return super().reset()
        except ValueError as exc:
            self._raise(exc, "reset")
