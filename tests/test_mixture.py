"""Scenario mixtures (``wall-1+walls-5+maze``): each seed plays one member's own episode."""

from __future__ import annotations

import collections
import pickle

import numpy as np
import pytest

from trajslam_bench.envs import HighLevelEnv
from trajslam_bench.world import World
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.mixture import MixedScenario, mixture
from trajslam_bench.world.scenario import Scenario
from trajslam_bench.world.scenarios import get_scenario, is_registered, scenario_names

NAME = "wall-1+walls-5+maze"


def _same_arena(a, b) -> bool:
    return (a.name == b.name and np.array_equal(a.boundary, b.boundary) and np.array_equal(a.landmarks, b.landmarks)
            and np.array_equal(a.start_pose, b.start_pose)
            and [(x.kind, x.center, x.half_size, x.yaw) for x in a.boxes]
            == [(x.kind, x.center, x.half_size, x.yaw) for x in b.boxes])


def test_each_seed_is_one_members_own_arena_and_every_member_plays():
    mix = get_scenario(NAME)
    assert isinstance(mix, MixedScenario) and mix is get_scenario(NAME) and is_registered(mix)
    assert [m.name for m in mix.members] == ["wall-1", "walls-5", "maze"]
    assert NAME not in scenario_names()  # a name that composes, not a registration
    counts = collections.Counter(mix.member_of(s).name for s in range(600))
    assert set(counts) == {"wall-1", "walls-5", "maze"} and min(counts.values()) > 150
    for seed in (0, 3, 12, 98):
        member = mix.member_of(seed)
        assert _same_arena(mix.make(seed), member.make(seed))
    # the draw depends on the seed only: the same on every call
    assert [mix.member_of(s).name for s in range(20)] == [mix.member_of(s).name for s in range(20)]


def test_a_world_on_a_mixture_plays_the_members_episode_tick_for_tick_and_pickles():
    mix = get_scenario(NAME)
    seed = next(s for s in range(50) if mix.member_of(s).name == "walls-5")
    a, b = World(NAME), World("walls-5")
    fa, fb = a.reset(seed), b.reset(seed)
    for _ in range(5):
        fa, fb = a.step((0.05, 0.3)), b.step((0.05, 0.3))
    assert np.array_equal(fa.pose_true, fb.pose_true) and np.array_equal(fa.scan_ranges, fb.scan_ranges)
    copy = pickle.loads(pickle.dumps(a))
    assert copy.scenario is mix
    assert np.array_equal(copy.step((0.04, -0.2)).scan_ranges, a.step((0.04, -0.2)).scan_ranges)


def test_the_high_level_env_keeps_one_observation_space_across_the_members():
    env = HighLevelEnv(NAME, grid_view="maps", n_trajectories=1)
    seen = set()
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        seen.add(env.episode.arena.name)
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    assert len(seen) >= 2


def test_a_changed_member_changes_the_mixtures_version():
    wall, maze = get_scenario("wall-1"), get_scenario("maze")
    bumped = Scenario(maze.name, maze.build, maze.version + 1, maze.randomized, maze.description)
    assert mixture([wall, maze]).version != mixture([wall, bumped]).version
    assert mixture([wall, maze]).version == mixture([wall, maze]).version


@pytest.mark.parametrize("name,match", [
    ("wall-1+nowhere", "unknown scenario 'nowhere'"),
    ("wall-1+wall-1", "once"),
    ("wall-1+fixed-sensing", "prescribing sensing locations"),
])
def test_bad_mixtures_are_refused_with_the_reason(name, match):
    with pytest.raises(ArenaError, match=match):
        get_scenario(name)
    with pytest.raises(ArenaError, match="at least two"):
        mixture([get_scenario("wall-1")])
