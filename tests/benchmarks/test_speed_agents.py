"""Speed of the classic agents' decisions (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_agents.py --benchmark-enable --benchmark-only``.

``frontier decision``: one :class:`FrontierExploration` decision (reset + act) on the full
620 x 620 grid of landmarks-15, seed 12, after 20 ticks of exploration: the workload
``tests/test_agents.py`` checks for behaviour. Goal: a median under 50 ms; the decision is
made once per trajectory (2.5 s of simulated time).
"""

from __future__ import annotations

import numpy as np
from test_agents import Run

from trajslam_bench.agents.high_level import FrontierExploration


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
