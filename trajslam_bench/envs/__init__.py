"""The closed loop: the episode, the decisions it asks agents for, the Gymnasium environments of both levels.

Importing ``trajslam_bench`` registers ``trajslam_bench/LowLevel-v0`` and
``trajslam_bench/HighLevel-v0`` with Gymnasium::

    import gymnasium as gym
    import trajslam_bench  # noqa: F401  (registers the environments)
    env = gym.make("trajslam_bench/LowLevel-v0", scenario="landmarks-30", reward="c2")
"""

from trajslam_bench.envs.episode import Episode, EpisodeConfig, TickRecord, TrajectoryResult
from trajslam_bench.envs.high_level import HighLevelEnv
from trajslam_bench.envs.low_level import LowLevelEnv

__all__ = ["Episode", "EpisodeConfig", "TickRecord", "TrajectoryResult", "LowLevelEnv", "HighLevelEnv"]

