"""Where an episode's time goes: the one stopwatch helper, on the real loop."""

from __future__ import annotations

import time

import pytest

from trajslam_bench.bench.runner import run_episode
from trajslam_bench.envs import Episode, EpisodeConfig
from trajslam_bench.timing import Timings


def test_a_timed_block_adds_its_time_also_when_it_raises():
    timings = Timings("a", "b")
    assert timings == {"a": 0.0, "b": 0.0}
    with timings.timed("a"):
        time.sleep(0.01)
    with pytest.raises(RuntimeError), timings.timed("b"):
        time.sleep(0.01)
        raise RuntimeError("the block fails")
    assert timings["a"] >= 0.01 and timings["b"] >= 0.01
    with pytest.raises(KeyError):  # only the parts named up front
        with timings.timed("c"):
            pass


def test_an_episode_record_splits_its_time_between_the_parts_of_the_loop():
    episode = Episode(EpisodeConfig(scenario="wall-1", n_trajectories=2))
    record = run_episode(episode, "frontier", "shortest-path", 12)
    parts = record.timings_s
    assert set(parts) == {"filter", "mapper", "planning", "physics", "sensing"}
    assert all(v > 0 for v in parts.values()), parts
    # the parts are measured inside the episode's wall time, so they never add up to more
    assert sum(parts.values()) <= record.wall_time_s
    again = run_episode(episode, "frontier", "shortest-path", 12)  # per episode, not summed over the Episode's life
    assert sum(again.timings_s.values()) <= again.wall_time_s
