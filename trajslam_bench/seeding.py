"""Episode identity: every episode is a pure function of (protocol seed, episode index).

The thesis's protocol runs 20 episodes per seed. Episode ``k`` of seed ``s`` is the world
episode :func:`episode_seed` ``(s, k)`` defines (arena and sensor noise); the agents of both
levels are seeded with :func:`agent_seed` of that episode seed. The Gymnasium environments
(``reset(seed=s)`` then ``reset()`` ...), the benchmark's runner, a process pool and a Ray
worker all use these two functions, so the same episode scores the same everywhere.
"""

from __future__ import annotations

import numpy as np

__all__ = ["episode_seed", "agent_seed", "MAX_SEED", "TEST_SEEDS", "CALIBRATION_SEEDS", "CONSISTENCY_SEEDS"]

TEST_SEEDS: tuple[int, ...] = (12, 1111, 98, 4321, 123)
"""The thesis's five test seeds: the protocol seeds of every track and the commands' default.

Training and held-out evaluation never use them."""

CALIBRATION_SEEDS: tuple[int, ...] = tuple(range(1, 7))
"""The protocol seeds the filter's default noise was fitted on (``calibrated``: the odometry
calibration and noise of the simulated base, landmarks-30). Never a test seed."""

CONSISTENCY_SEEDS: tuple[int, ...] = tuple(range(200, 300))
"""The 100 protocol seeds ``trajslam-bench consistency`` measures the filter on by default:
neither a test seed nor a seed the noise was fitted on, so the figure is out of sample.

A hundred, because one episode's NEES is one correlated sample: over 20 episodes the 95 %
interval of the default filter's mean NEES spans about 2.6 to 5.1, too wide to tell a
consistent filter (3) from an overconfident one; over 100 it spans about 2.9 to 3.9."""

MAX_SEED = 2**31 - 1
"""Episode seeds are drawn from ``[0, MAX_SEED)``."""


def episode_seed(seed: int, k: int) -> int:
    """The world seed of episode ``k`` (0-based) of protocol seed ``seed``.

    Episode 0 is ``seed`` itself; episode ``k > 0`` is the ``k``-th draw of
    ``numpy.random.default_rng(seed).integers(0, MAX_SEED)``, the sequence a world reset
    with ``seed`` follows on later resets without a seed.
    """
    seed, k = int(seed), int(k)
    if seed < 0 or k < 0:
        raise ValueError(f"seed and episode index must be >= 0, got {seed}, {k}")
    if k == 0:
        return seed
    rng = np.random.default_rng(seed)
    for _ in range(k - 1):
        rng.integers(0, MAX_SEED)
    return int(rng.integers(0, MAX_SEED))


def agent_seed(world_seed: int, level: str) -> int:
    """The seed an agent of ``level`` gets for the episode of ``world_seed``.

    Independent of the world's own streams, and different for the two levels.
    """
    if level not in ("high", "low"):
        raise ValueError(f"level must be 'high' or 'low', got {level!r}")
    return int(np.random.SeedSequence([int(world_seed), 1 if level == "high" else 2]).generate_state(1)[0])
