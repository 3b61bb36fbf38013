"""trajslam-bench: a MuJoCo-physics benchmark suite for learned active-SLAM exploration."""

import os as _os

# dm_control probes an OpenGL backend on import; the suite renders top-down with OpenCV,
# so say there is none unless the user chose one.
_os.environ.setdefault("MUJOCO_GL", "disable")

__version__ = "0.1.0"


MAX_EPISODE_STEPS = 10
"""Steps of an episode at most, at both levels: trajectories per episode (thesis 5.2.4).

``EpisodeConfig.n_trajectories`` defaults to it, as do the ``--trajectories`` options of
``run`` and ``consistency``.

Registered as ``max_episode_steps`` so wrappers that need it (``TimeLimit``, the zoo's
evaluation) know the horizon. A larger ``n_trajectories`` given to ``gym.make`` lengthens
that ``TimeLimit`` to it (:class:`trajslam_bench.envs.horizon.FollowHorizon`); a
``max_episode_steps=`` of ``gym.make`` other than this one is kept as given.
"""

DECISION_TIMEOUT_S = 120.0
"""Default limit (s) on one call into the agent under test (building it, ``reset``, ``act``).

The slowest built-in decision (``greedy-uncertainty``) takes well under a second and
loading a learned agent a few seconds, so this only catches an agent that hangs; a run can
change it (``--decision-timeout``). Here rather than in the harness so that building the
command line's parser imports nothing heavy.
"""


def _register_envs() -> None:
    """Register both Gymnasium environments (string entry points: nothing heavy is imported)."""
    import gymnasium as gym
    from gymnasium.envs.registration import WrapperSpec

    # by name: importing trajslam_bench.envs.horizon here would import the environments
    follow = WrapperSpec(name="FollowHorizon", entry_point="trajslam_bench.envs.horizon:FollowHorizon", kwargs={})
    for name, entry in (("trajslam_bench/LowLevel-v0", "trajslam_bench.envs.low_level:LowLevelEnv"),
                        ("trajslam_bench/HighLevel-v0", "trajslam_bench.envs.high_level:HighLevelEnv")):
        if name not in gym.registry:
            gym.register(id=name, entry_point=entry, max_episode_steps=MAX_EPISODE_STEPS,
                         additional_wrappers=(follow,))


_register_envs()
