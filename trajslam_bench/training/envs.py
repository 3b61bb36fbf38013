"""Training and evaluation environments: which episodes each worker plays.

Training draws its episodes from one protocol seed's sequence (:func:`~trajslam_bench.seeding.episode_seed`):
with ``n`` workers, worker ``i`` plays episodes ``i, i + n, i + 2n, ...`` of it, so the run
sees each episode of the sequence once whatever the number of workers, and a resumed run
continues with the episodes it has not played. Evaluation plays episodes ``0..E-1`` of a
held-out seed (never one of the benchmark's test seeds).
"""

from __future__ import annotations

from typing import Any
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from trajslam_bench.seeding import TEST_SEEDS
from trajslam_bench.seeding import MAX_SEED

__all__ = ["EpisodeSequence", "level_env", "make_env", "make_vec_env", "held_out_seeds"]


class _SeedStream:
    """The episode seeds of one protocol seed, computed in order (episode ``k`` is ``episode_seed(seed, k)``)."""

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)
        self._restart()

    def _restart(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._k = 1  # the episode the next draw gives
        self._last: int | None = None

    def __getitem__(self, k: int) -> int:
        if k == 0:
            return self.seed
        if k < self._k - 1:
            self._restart()
        while self._k <= k:
            self._last = int(self._rng.integers(0, MAX_SEED))
            self._k += 1
        if self._last is None:  # only a negative k draws nothing
            raise IndexError(f"episode {k}: episodes count from 0")
        return self._last


class EpisodeSequence(gym.Wrapper):
    """Reset the wrapped environment to episodes ``start, start + stride, ...`` of ``seed``'s sequence.

    The seed a caller passes to :meth:`reset` is ignored: the sequence decides. ``episode``
    is the index of the episode being played (``None`` before the first reset).
    """

    def __init__(self, env: gym.Env, seed: int, start: int = 0, stride: int = 1) -> None:
        super().__init__(env)
        if start < 0 or stride < 1:
            raise ValueError(f"start must be >= 0 and stride >= 1, got {start}, {stride}")
        self._stream = _SeedStream(seed)
        self.next_index = int(start)
        self.stride = int(stride)
        self.episode: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.episode = self.next_index
        self.next_index += self.stride
        obs, info = self.env.reset(seed=self._stream[self.episode], options=options)
        info = {**info, "episode_index": self.episode}
        return obs, info


def level_env(level: str, env_options: dict[str, Any]) -> gym.Env:
    """The Gymnasium environment of ``level`` (``"low"`` or ``"high"``) built with ``env_options``."""
    from trajslam_bench.envs import HighLevelEnv, LowLevelEnv

    return (LowLevelEnv if level == "low" else HighLevelEnv)(**env_options)


def make_env(level: str, env_options: dict[str, Any], seed: int, start: int = 0, stride: int = 1) -> gym.Env:
    """One environment of ``level`` playing ``seed``'s episodes ``start, start + stride, ...``."""
    return EpisodeSequence(level_env(level, env_options), seed, start, stride)


def _factory(level: str, env_options: dict[str, Any], seed: int, start: int, stride: int) -> Callable[[], gym.Env]:
    def build() -> gym.Env:
        return make_env(level, env_options, seed, start, stride)
    return build


def make_vec_env(level: str, env_options: dict[str, Any], seed: int, n_envs: int,
                 first_episode: list[int] | None = None, subprocess: bool | None = None):
    """``n_envs`` environments as one SB3 VecEnv.

    ``subprocess``: one process each (default: when there are several; ``True`` also for one,
    which :class:`OverlappedVecEnv` needs, ``False`` never).

    ``first_episode[i]`` is the first episode index worker ``i`` plays (default ``i``); it
    must be ``i`` modulo ``n_envs``.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    first = list(first_episode) if first_episode is not None else list(range(n_envs))
    if len(first) != n_envs or any(f % n_envs != i for i, f in enumerate(first)):
        raise ValueError(f"first_episode must hold, for each of the {n_envs} workers, an index equal to the worker "
                         f"modulo {n_envs}; got {first}")
    fns = [_factory(level, env_options, seed, first[i], n_envs) for i in range(n_envs)]
    if subprocess or (subprocess is None and n_envs > 1):
        return SubprocVecEnv(fns)
    return DummyVecEnv(fns)


def held_out_seeds(seed: int, n: int, exclude: tuple[int, ...] = ()) -> list[int]:
    """The first ``n`` episode seeds of ``seed``'s sequence that are not test seeds or in ``exclude``."""
    stream, k = _SeedStream(seed), 0
    out: list[int] = []
    banned = set(TEST_SEEDS) | set(exclude)
    while len(out) < n:
        s = stream[k]
        if s not in banned:
            out.append(s)
        k += 1
    return out
