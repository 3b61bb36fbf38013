"""Speed of the classic agents' decisions (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_agents.py --benchmark-enable --benchmark-only``.

``frontier decision``: one :class:`FrontierExploration` decision (reset + act) on the full
620 x 620 grid of landmarks-15, seed 12, after 20 ticks of exploration: the workload
``tests/test_agents.py`` checks for behaviour. Goal: a median under 50 ms; the decision is
made once per trajectory (2.5 s of simulated time).

``frontier decision mid-episode``: the same decision in the context an episode of the
landmarks-15-high and walls-15-high tracks gives it after four trajectories (frontier
above shortest-path), with the episode's clearance map of that tick, fresh for every
round as the episode builds one per tick (its first distance transform is part of the
decision, which the episode's own placement then reuses). Goal: a median under 5 ms on
an idle machine.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_agents import Run

from trajslam_bench.agents.high_level import FrontierExploration
from trajslam_bench.bench.tracks import get_track
from trajslam_bench.envs.decisions import choose_target, choose_trajectory_action
from trajslam_bench.envs.episode import Episode
from trajslam_bench.planning.collision import ClearanceMap
from trajslam_bench.registry import make_agent
from trajslam_bench.seeding import agent_seed, episode_seed


def test_frontier_decision_full_grid(benchmark):
    ctx = Run("landmarks-15", 12, 20).context()
    agent = FrontierExploration()

    def decide():
        agent.reset(0)
        return agent.act({}, ctx)

    benchmark.group = "frontier decision (landmarks-15, 620 x 620 grid)"
    action = benchmark(decide)
    benchmark.extra_info.update({"grid_cells": int(ctx.grid.size), "frontiers": len(agent.last_frontiers)})
    assert np.all(np.abs(action) <= 1.0) and agent.last_target is not None


def _mid_episode(track: str, trajectories: int = 4):
    """The high-level context of episode 0 of seed 12 of ``track`` after ``trajectories`` trajectories."""
    t = get_track(track)
    episode = Episode(t.episode_config())
    seed = episode_seed(12, 0)
    episode.reset(seed)
    high, low = FrontierExploration(), make_agent("low", t.partner)
    high.reset(agent_seed(seed, "high"))
    low.reset(agent_seed(seed, "low"))
    for _ in range(trajectories):
        choose_target(episode, high)
        episode.run_trajectory(choose_trajectory_action(episode, low))
    assert not episode.done
    return episode.context("high")


@pytest.mark.parametrize("track", ["landmarks-15-high", "walls-15-high"])
def test_frontier_decision_mid_episode(benchmark, track):
    ctx = _mid_episode(track)
    agent = FrontierExploration()

    around = ctx.clearance_map.around  # the episode's: the robot and its farthest sensing location

    def fresh():  # the episode's state of that tick: a new clearance map and placement cache
        return (replace(ctx, clearance_map=ClearanceMap(ctx.grid, ctx.grid_spec, around=around),
                        placement_cache={}),), {}

    def decide(context):
        agent.reset(0)
        return agent.act({}, context)

    benchmark.group = "frontier decision mid-episode"
    action = benchmark.pedantic(decide, setup=fresh, rounds=30, iterations=1)
    benchmark.extra_info.update({"frontiers": len(agent.last_frontiers)})
    if benchmark.stats is not None:
        benchmark.extra_info["median_ms"] = 1000 * benchmark.stats.stats.median
    assert np.all(np.abs(action) <= 1.0) and agent.last_target is not None
