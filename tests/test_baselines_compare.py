"""The project's acceptance criterion for the low-level baselines, on the real closed loop.

Over the five test seeds, on the scenarios of the thesis's low-level tables (landmarks-30,
Table 5.4, and wall-1, Table 5.6), with the ``nearest-landmark`` high level and the default
:class:`EpisodeConfig` (the tracks' own: the invariant filter, exclusive association, the
suite's safety margin and rotate-to-heading follower), ``greedy-uncertainty`` must map the
landmarks more accurately than ``random`` trajectories on each scenario, and by at least 10 %
over the two together. Episodes are short and one association slip moves a seed's score by
tens of percent, so the per-scenario margin is not asserted (the leaderboard has the RMSEs
over 100 episodes). One Episode per scenario is reused across seeds and agents.

On landmarks-15, the high-level tracks' arena, ``greedy-uncertainty`` no longer beats
``random`` since track version 3: 0.0292 against 0.0270 m over three episodes per seed. Its
rollouts are not the cause: they apply zero-innovation updates, which leave the estimate where
it is, so the invariant filter's re-framing is the identity there (rollouts run with it choose
the same trajectories, to the last digit of those 30 episodes' RMSE).
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.bench import run_episode
from trajslam_bench.envs import Episode, EpisodeConfig
from trajslam_bench.seeding import TEST_SEEDS


@pytest.mark.slow
def test_greedy_uncertainty_maps_better_than_random():
    ratios = []
    for scenario in ("landmarks-30", "wall-1"):
        episode = Episode(EpisodeConfig(scenario=scenario))
        rmse = {}
        for low in ("random", "greedy-uncertainty"):
            results = [run_episode(episode, "nearest-landmark", low, seed) for seed in TEST_SEEDS]
            assert all(r["aborted"] is None for r in results)
            rmse[low] = float(np.mean([r["rmse_landmarks"] for r in results]))
        assert rmse["greedy-uncertainty"] < rmse["random"], (scenario, rmse)
        ratios.append(rmse["greedy-uncertainty"] / rmse["random"])
    assert np.mean(ratios) < 0.9, ratios
