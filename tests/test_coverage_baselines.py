"""Classic exploration beats random sensing locations on coverage (the suite's first bar).

Over the five test seeds of the 15-landmark scenarios, with straight trajectories, both the
frontier planner and the thesis's nearest-unobserved-landmark heuristic discover more of the
arena's landmarks than random sensing locations.
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.bench import run_episode
from trajslam_bench.envs import Episode, EpisodeConfig
from trajslam_bench.world import TEST_SEEDS


@pytest.fixture(scope="module", params=["landmarks-15", "wall-1"])
def coverage_by_agent(request):
    episode = Episode(EpisodeConfig(scenario=request.param))
    return request.param, {high: np.mean([run_episode(episode, high, "shortest-path", s)["coverage"] for s in TEST_SEEDS])
                           for high in ("random", "frontier", "nearest-landmark")}


@pytest.mark.parametrize("planner", ["frontier", "nearest-landmark"])
@pytest.mark.slow
def test_classic_planner_beats_random_sensing_locations(coverage_by_agent, planner):
    scenario, coverage = coverage_by_agent
    assert coverage[planner] > coverage["random"] + 5.0, (scenario, coverage)
