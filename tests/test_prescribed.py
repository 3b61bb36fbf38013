"""``fixed``: the registered high-level agent that follows a scenario's prescribed sensing locations."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.agents import make_agent
from trajslam_bench.bench.harness import contenders, plan, run_batch
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.bench.tracks import get_track, one_off_track
from trajslam_bench.bench.worker import EpisodeTask
from trajslam_bench.contract import PRESCRIBED
from trajslam_bench.envs import Episode, EpisodeConfig
from trajslam_bench.envs.decisions import choose_target
from trajslam_bench.registry import agent_spec


def test_fixed_is_a_registered_partner_only_high_level_agent():
    spec = agent_spec("high", PRESCRIBED)
    assert spec.source == "built-in" and spec.partner_only and not spec.privileged
    agent = make_agent("high", PRESCRIBED)
    assert agent.prescribed and agent.name == PRESCRIBED
    # never scored itself: not a contender, not planned on a high-level track
    assert PRESCRIBED not in {s.name for s in contenders("high")}
    assert plan([get_track("landmarks-15-high")], [PRESCRIBED, "random"], episodes=1, seeds=[12]) == \
        plan([get_track("landmarks-15-high")], ["random"], episodes=1, seeds=[12])


def test_its_targets_are_the_prescribed_locations_in_order():
    episode = Episode(EpisodeConfig(scenario="fixed-sensing"))
    episode.reset(12)
    sites = episode.arena.sensing_locations.copy()
    assert len(sites) >= 2
    agent = make_agent("high", PRESCRIBED)
    agent.reset(0)
    for site in sites[:2]:
        assert choose_target(episode, agent) == {}
        np.testing.assert_array_equal(episode.target, site)
        episode.run_trajectory(np.zeros(3))
    agent.reset(1)  # a new episode starts from the first one again
    assert agent.act({}, episode.context("high")).tolist() == sites[0].tolist()


def test_the_episode_lasts_until_every_location_was_visited():
    record = run_episode(EpisodeConfig(scenario="fixed-sensing", n_trajectories=10), PRESCRIBED, "shortest-path", 98)
    assert record.high == PRESCRIBED
    sites = Episode(EpisodeConfig(scenario="fixed-sensing"))
    sites.reset(0)
    assert record.trajectories == len(sites.arena.sensing_locations) < 10


def test_without_prescribed_locations_it_says_so():
    episode = Episode(EpisodeConfig(scenario="wall-1"))
    episode.reset(12)
    agent = make_agent("high", PRESCRIBED)
    with pytest.raises(ValueError, match="no fixed sensing locations"):
        choose_target(episode, agent)


def test_a_low_level_track_behind_it_scores_through_the_worker_and_it_is_refused_under_test():
    track = one_off_track("fixed-sensing", "low", PRESCRIBED, seeds=(12,), episodes=1, config={"n_trajectories": 3})
    (key, record), = run_batch([EpisodeTask(track, agent_spec("low", "shortest-path"), 12, 0)], isolation=False)
    direct = run_episode(track.episode_config(), PRESCRIBED, "shortest-path", 12, 0, track=track.name)
    assert record.status == "ok" and record.high == PRESCRIBED
    assert record.per_trajectory == direct.per_trajectory
    high_track = one_off_track("fixed-sensing", "high", "shortest-path", seeds=(12,), episodes=1)
    (_, refused), = run_batch([EpisodeTask(high_track, agent_spec("high", PRESCRIBED), 12, 0)], isolation=False)
    assert refused.status == "failed" and "only as a partner" in refused.error
