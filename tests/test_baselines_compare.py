"""The project's acceptance criterion for the low-level baselines, on the real closed loop.

Over the five test seeds, in both 15-landmark scenarios, with the ``nearest-landmark`` high
level and the default :class:`EpisodeConfig` (Mahalanobis association, calibrated filter
noise), ``greedy-uncertainty`` must map the landmarks more accurately than ``random``
trajectories. Measured with the defaults of :class:`GreedyUncertainty` (mean landmark RMSE):
landmarks-15 0.0200 against random's 0.0288, wall-1 0.0314 against 0.0392. The whole test
runs in about 10 s on one core (one Episode per scenario, reused across seeds and agents).
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.bench import run_episode
from trajslam_bench.envs import Episode, EpisodeConfig

TEST_SEEDS = (12, 1111, 98, 4321, 123)


@pytest.mark.parametrize("scenario", ["landmarks-15", "wall-1"])
def test_greedy_uncertainty_maps_better_than_random(scenario):
    episode = Episode(EpisodeConfig(scenario=scenario))
    rmse = {}
    for low in ("random", "greedy-uncertainty"):
        results = [run_episode(episode, "nearest-landmark", low, seed) for seed in TEST_SEEDS]
        assert all(r["aborted"] is None for r in results)
        rmse[low] = float(np.mean([r["rmse_landmarks"] for r in results]))
    assert rmse["greedy-uncertainty"] < rmse["random"], rmse
    # not a tie on noise: the measured margin is 20 % or more on both scenarios
    assert rmse["greedy-uncertainty"] < 0.9 * rmse["random"], rmse
