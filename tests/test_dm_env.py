"""The dm_env view of both levels: dm_env's conformance checks, and step for step against Gymnasium."""

from __future__ import annotations

import pickle
import unittest

import dm_env
import numpy as np
import pytest
from dm_control.suite.wrappers import action_scale
from dm_env import test_utils

import trajslam_bench.dm as dm
from trajslam_bench.envs import HighLevelEnv, LowLevelEnv
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.scenarios import scenario_names

FAST = dict(n_trajectories=3)


class _Conformance(test_utils.EnvironmentTestMixin):
    """dm_env's own checks; the action sequence is long enough to end episodes."""

    level, scenario, environment_kwargs = "low", "landmarks-15", None

    def make_object_under_test(self):
        return dm.load(self.level, self.scenario, task_kwargs={"random": 12, **FAST},
                       environment_kwargs=self.environment_kwargs)

    def make_action_sequence(self):
        rng = np.random.default_rng(0)
        spec = self.environment.action_spec()
        for _ in range(8):
            yield rng.uniform(spec.minimum, spec.maximum).astype(spec.dtype)

    def test_action_sequence_reaches_an_episode_end(self):
        """So that the mixin's longer-sequence test really checks the LAST -> FIRST contract."""
        self.reset_environment()
        assert any(self.step_environment(a).last() for a in self.make_action_sequence())


class LowLevelConformanceTest(_Conformance, unittest.TestCase):
    pass


class LowLevelFlatConformanceTest(_Conformance, unittest.TestCase):
    scenario, environment_kwargs = "fixed-sensing", {"flat_observation": True}


class HighLevelConformanceTest(_Conformance, unittest.TestCase):
    level, scenario = "high", "wall-1"


def _gym_rollout(env, seed, actions):
    """Gymnasium: reset(seed) then step; after an episode ends, reset() and go on."""
    obs, _ = env.reset(seed=seed)
    out = [("first", obs, None, None)]
    for a in actions:
        if out[-1][0] == "last":
            obs, _ = env.reset()
            out.append(("first", obs, None, None))
            continue
        obs, reward, terminated, truncated, _ = env.step(a)
        kind = "last" if terminated or truncated else "mid"
        out.append((kind, obs, reward, 0.0 if terminated else 1.0))
    return out


def _dm_rollout(env, actions):
    names = {dm_env.StepType.FIRST: "first", dm_env.StepType.MID: "mid", dm_env.StepType.LAST: "last"}
    ts = env.reset()
    out = [(names[ts.step_type], ts.observation, ts.reward, ts.discount)]
    for a in actions:
        ts = env.step(a)
        out.append((names[ts.step_type], ts.observation, ts.reward, ts.discount))
    return out


@pytest.mark.parametrize("level,scenario,gym_env", [
    ("low", "landmarks-30", lambda: LowLevelEnv("landmarks-30", **FAST)),
    ("high", "walls-5", lambda: HighLevelEnv("walls-5", **FAST)),
])
@pytest.mark.slow
def test_dm_and_gym_agree_step_for_step_over_episodes(level, scenario, gym_env):
    env = dm.load(level, scenario, task_kwargs={"random": 4321, **FAST})
    actions = list(np.random.default_rng(1).uniform(-1, 1, (9, env.action_spec().shape[0])).astype(np.float32))
    ours, theirs = _dm_rollout(env, actions), _gym_rollout(gym_env(), 4321, actions)
    assert [o[0] for o in ours] == [t[0] for t in theirs]
    assert [o[0] for o in ours].count("first") >= 2  # later resets follow the same sequence
    for o, t in zip(ours, theirs):
        np.testing.assert_equal(o[1], t[1])
        assert o[2] == t[2] and o[3] == t[3]


def test_termination_has_discount_zero_and_truncation_one():
    """A collision terminates (discount 0.0, the -2000 penalty); the budget truncates (1.0)."""
    env = dm.load("low", "walls-15", task_kwargs={"random": 4, "high": "random", "n_trajectories": 4})
    ts = env.reset()
    while not ts.last():
        # the widest loops the action space allows leave the corridors between 15 walls
        ts = env.step(np.array([1.0, 1.0, -1.0], np.float32))
    assert env.info["collided"] and ts.discount == 0.0 and ts.reward == -2000.0
    short = dm.load("low", "landmarks-15", task_kwargs={"random": 12, "n_trajectories": 1})
    short.reset()
    last = short.step(np.zeros(3, np.float32))
    assert last.last() and last.discount == 1.0 and not short.info["collided"] and short.info["aborted"] == ""
    assert short.step(np.zeros(3, np.float32)).first()  # a step after LAST starts the next episode


def test_episode_over_at_reset_ends_with_a_truncation():
    env = dm.load("low", "landmarks-15", task_kwargs={"random": 12, **FAST})
    first = env.reset()
    env.gym_env.episode.aborted = "no valid sensing location: boxed in"  # as choose_target records it
    last = env.step(np.zeros(3, np.float32))
    assert last.last() and last.reward == 0.0 and last.discount == 1.0
    np.testing.assert_equal(last.observation, first.observation)
    assert env.info["aborted"].startswith("no valid sensing location")
    assert env.step(np.zeros(3, np.float32)).first()


def test_specs_match_the_gym_spaces_for_every_task():
    assert set(dm.ALL_TASKS) == {(lv, s) for lv in ("low", "high") for s in scenario_names()}
    for level, scenario in dm.ALL_TASKS:
        env = dm.load(level, scenario)
        space = env.gym_env.observation_space
        spec = env.observation_spec()
        assert set(spec) == set(space.spaces)
        for key, box in space.spaces.items():
            assert spec[key].shape == box.shape and spec[key].dtype == box.dtype
            np.testing.assert_array_equal(spec[key].minimum, box.low)
            np.testing.assert_array_equal(spec[key].maximum, box.high)
        action = env.action_spec()
        assert action.shape == env.gym_env.action_space.shape == ((3,) if level == "low" else (2,))
        np.testing.assert_array_equal(action.minimum, -1.0)


def test_random_state_seeds_like_dm_control():
    ints = dm.load("low", "landmarks-15", task_kwargs={"random": 98})
    assert ints.reset() and ints.info["episode_seed"] == 98
    a = dm.load("low", "landmarks-15", task_kwargs={"random": np.random.RandomState(5)})
    b = dm.load("low", "landmarks-15", task_kwargs={"random": np.random.RandomState(5)})
    expected = int(np.random.RandomState(5).randint(2**31 - 1))
    a.reset(), b.reset()
    assert a.info["episode_seed"] == b.info["episode_seed"] == expected


def test_flat_observation_is_dm_controls_flattening():
    nested = dm.load("high", "wall-1", task_kwargs={"random": 12})
    flat = dm.load("high", "wall-1", task_kwargs={"random": 12}, environment_kwargs={"flat_observation": True})
    obs, vec = nested.reset().observation, flat.reset().observation["observations"]
    expected = np.concatenate([obs[k].ravel() for k in sorted(obs)]).astype(np.float32)
    np.testing.assert_array_equal(vec, expected)
    assert vec.shape == flat.observation_spec()["observations"].shape


def test_dm_control_action_scale_wrapper_applies():
    plain = dm.load("low", "landmarks-15", task_kwargs={"random": 12, **FAST})
    scaled = action_scale.Wrapper(dm.load("low", "landmarks-15", task_kwargs={"random": 12, **FAST}),
                                  minimum=-2.0, maximum=2.0)
    plain.reset(), scaled.reset()
    a = np.array([0.5, -0.25, 0.75], np.float32)
    p, s = plain.step(a), scaled.step(2 * a)
    np.testing.assert_equal(p.observation, s.observation)
    assert p.reward == s.reward


def test_dm_env_pickles_mid_episode_and_continues():
    env = dm.load("low", "landmarks-30", task_kwargs={"random": 12, **FAST})
    env.reset()
    env.step(np.zeros(3, np.float32))
    clone = pickle.loads(pickle.dumps(env))
    actions = [np.array([0.2, -0.4, 0.1], np.float32)] * 3
    for a in actions:
        x, y = env.step(a), clone.step(a)
        np.testing.assert_equal(x.observation, y.observation)
        assert (x.step_type, x.reward, x.discount) == (y.step_type, y.reward, y.discount)


def test_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="level 'middle' does not exist; levels: low, high"):
        dm.load("middle", "landmarks-15")
    with pytest.raises(ArenaError, match="unknown scenario 'nowhere'"):
        dm.load("low", "nowhere")
    with pytest.raises(TypeError, match="unknown task keyword.*colour"):
        dm.load("low", "landmarks-15", task_kwargs={"colour": "red"})
    with pytest.raises(TypeError, match=r"unknown task keyword\(s\) for level 'high': high;"):
        dm.load("high", "landmarks-15", task_kwargs={"high": "frontier"})
    with pytest.raises(ValueError, match="unknown environment option.*time_limit"):
        dm.load("low", "landmarks-15", environment_kwargs={"time_limit": 10})
    with pytest.raises(TypeError, match="random must be an int seed"):
        dm.load("low", "landmarks-15", task_kwargs={"random": 1.5})
