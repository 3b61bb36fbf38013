"""Pickling and deep-copying at any point: the copy continues bit for bit as the original.

Each test runs the original to some point, copies it (``pickle`` round trip or
``copy.deepcopy``), then drives the original to the end *first* and the copy afterwards
with the same actions: any state the two still shared, or any state the copy lost, shows
up as a difference in observations, rewards, flags or infos.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import trajslam_bench  # noqa: F401  (registers the environments)
from trajslam_bench.agents import make_agent
from trajslam_bench.bench.harness import contenders
from trajslam_bench.envs import Episode, EpisodeConfig, HighLevelEnv, LowLevelEnv
from trajslam_bench.envs.decisions import choose_target, choose_trajectory_action
from trajslam_bench.seeding import agent_seed
from trajslam_bench.estimation import EKFSLAM
from trajslam_bench.world import World

FAST = dict(n_trajectories=3)


def pickle_copy(obj):
    return pickle.loads(pickle.dumps(obj))


COPIES = {"pickle": pickle_copy, "deepcopy": copy.deepcopy}


def _continue(env, actions, reset_seed=None):
    """Step ``env`` through ``actions`` (resetting first when the episode is over)."""
    out = []
    if reset_seed is not None:
        out.append(env.reset(seed=reset_seed))
    for a in actions:
        if env.unwrapped.episode.ekf is None or env.unwrapped.episode.done:
            out.append(env.reset())
            continue
        out.append(env.step(a))
    return out


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        # assert_equal compares nested dicts / tuples / arrays exactly, NaN equal to NaN
        np.testing.assert_equal(x, y)


def _run_to(env, point, actions, seed):
    """Bring ``env`` to ``point``; returns the seed the continuation must reset with (or None)."""
    if point == "before-reset":
        return seed
    env.reset(seed=seed)
    if point == "after-reset":
        return None
    if point == "mid-episode":
        env.step(actions[0])
        return None
    while not env.unwrapped.episode.done:  # "ended"
        env.step(actions[0])
    return None


ENVS = {
    "low-landmarks-30": lambda: LowLevelEnv("landmarks-30", **FAST),
    "low-wall-1-frontier": lambda: LowLevelEnv("wall-1", high="frontier", **FAST),
    "low-maze": lambda: LowLevelEnv("maze", **FAST),
    "high-walls-5-random": lambda: HighLevelEnv("walls-5", low="random", **FAST),
}


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("point", ["before-reset", "after-reset", "mid-episode", "ended"])
@pytest.mark.parametrize("name", sorted(ENVS))
@pytest.mark.slow
def test_env_copy_continues_bit_for_bit(name, point, how):
    env = ENVS[name]()
    actions = list(np.random.default_rng(7).uniform(-1, 1, (6, env.action_space.shape[0])))
    reset_seed = _run_to(env, point, actions, seed=1111)
    clone = COPIES[how](env)
    assert clone is not env and clone.episode.world is not env.episode.world
    original = _continue(env, actions[1:], reset_seed)
    copied = _continue(clone, actions[1:], reset_seed)
    _assert_same(original, copied)
    np.testing.assert_array_equal(env.episode.ekf.covariance, clone.episode.ekf.covariance)
    np.testing.assert_array_equal(env.episode.world.data.qacc_warmstart, clone.episode.world.data.qacc_warmstart)


def test_gym_make_wrapped_env_deepcopies_and_pickles():
    env = gym.make("trajslam_bench/HighLevel-v0", scenario="landmarks-15", **FAST)
    env.reset(seed=12)
    env.step(np.array([0.3, -0.2]))
    actions = [np.array([0.5, 0.1]), np.array([-0.4, 0.8])]
    for clone in (copy.deepcopy(env), pickle_copy(env)):
        fresh = copy.deepcopy(env)  # a second copy as the reference, so `env` itself stays put
        _assert_same(_continue(fresh, actions), _continue(clone, actions))


def test_copied_env_keeps_the_reset_sequence():
    """After a seeded reset, later ``reset()`` calls of a copy follow the original's sequence."""
    env = LowLevelEnv("landmarks-15", **FAST)
    env.reset(seed=98)
    clone = pickle_copy(env)
    seeds = [env.reset()[1]["episode_seed"] for _ in range(3)]
    assert [clone.reset()[1]["episode_seed"] for _ in range(3)] == seeds
    assert len(set(seeds)) == 3


def test_world_copy_continues_frame_for_frame():
    world = World("walls-15")
    world.reset(seed=12)
    commands = np.random.default_rng(3).uniform([-0.1, -3.0], [0.5, 3.0], (40, 2))
    for u in commands[:15]:
        world.step(u)
    xml = world.xml
    for clone in (pickle_copy(world), copy.deepcopy(world)):
        assert clone.xml == xml  # the MjSpec was rebuilt from the arena
        assert clone.lidar.model is clone.model and clone.detector.model is clone.model
    clone = pickle_copy(world)
    frames = [world.step(u) for u in commands[15:]]
    copied = [clone.step(u) for u in commands[15:]]
    for f, g in zip(frames, copied):
        np.testing.assert_equal(vars(f), vars(g))
    np.testing.assert_array_equal(world.data.qpos, clone.data.qpos)
    np.testing.assert_array_equal(world.data.qvel, clone.data.qvel)
    assert world.data.time == clone.data.time


def test_world_from_an_arena_file_pickles():
    from trajslam_bench.world.mjcf_builder import MJCF_DIR

    world = World(str(MJCF_DIR / "maze.xml"))  # a path, not the registered name
    world.reset(seed=5)
    world.step((0.2, 0.5))
    clone = pickle_copy(world)
    np.testing.assert_equal(vars(world.step((0.1, -0.3))), vars(clone.step((0.1, -0.3))))


def test_world_copy_keeps_warning_counters():
    """A restored world must not report MuJoCo warnings that were already counted."""
    world = World("landmarks-15")
    world.reset(seed=1)
    world.data.warning[0].number = 3  # as if a warning had been raised and counted
    world._warnings = world._warning_count()
    clone = pickle_copy(world)
    assert clone._warning_count() == 3
    clone.step((0.2, 0.0))  # no PhysicsError from a counter that went back to zero


def test_unpickled_filter_updates_its_own_buffers():
    """``x`` and ``P`` are views of the filter's buffers; a copy must re-bind them."""
    ekf = EKFSLAM(x0=(0.1, -0.2, 0.3), noise="thesis")
    ekf.step((0.2, 0.1), np.array([[0.4, 0.2], [0.5, -1.0]]))
    for how, copier in COPIES.items():
        clone, reference = copier(ekf), copy.deepcopy(ekf)
        assert np.shares_memory(clone.x, clone._state.xbuf) and np.shares_memory(clone.P, clone._state.Pbuf), how
        for filt in (reference, clone):
            filt.step((0.3, -0.2), np.array([[0.45, 0.25]]))
        np.testing.assert_array_equal(reference.state, clone.state)
        np.testing.assert_array_equal(reference.covariance, clone.covariance)
        np.testing.assert_array_equal(clone.x[:, 0], clone.state)
        assert clone.backend == ekf.backend


@pytest.mark.parametrize("level,name", [(s.level, s.name) for s in contenders()])
@pytest.mark.slow
def test_agent_and_episode_copy_together(level, name):
    """Every registered agent, copied with its episode mid-run, decides as the original would."""
    config = EpisodeConfig(scenario="wall-1", n_trajectories=4)
    episode = Episode(config)
    episode.reset(1111)
    agent = make_agent(level, name)
    agent.reset(agent_seed(1111, level))
    partner = make_agent("low" if level == "high" else "high", "shortest-path" if level == "high" else "frontier")
    partner.reset(agent_seed(1111, partner.level))
    high, low = (agent, partner) if level == "high" else (partner, agent)

    def decide(ep, hi, lo):
        choose_target(ep, hi)
        if ep.aborted is not None:
            return None
        return ep.run_trajectory(choose_trajectory_action(ep, lo)).as_dict()

    decide(episode, high, low)
    clone = pickle_copy((episode, high, low))
    results = [decide(episode, high, low) for _ in range(2) if not episode.done]
    copied = [decide(*clone) for _ in range(len(results))]
    np.testing.assert_equal(results, copied)
