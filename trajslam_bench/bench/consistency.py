"""Filter consistency under each noise profile: pose NEES and innovation NIS in the closed loop.

The thesis never measured it. Here each profile drives both the simulated sensors (its
``sim_q`` / ``sim_r``) and the filter (its ``q`` / ``r`` / ``cx``), the robot explores with
the given agents, and the filter's trace gives NEES (3 dof, expected mean 3) per tick and
NIS (2 dof, expected mean 2) per landmark update.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
from tqdm import tqdm

from trajslam_bench.envs.episode import Episode, EpisodeConfig
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.estimation import consistency_summary, nees

__all__ = ["profile_consistency", "format_consistency"]


def profile_consistency(scenario: str, profiles: Iterable[str], seeds: Iterable[int], high: str = "frontier",
                        low: str = "shortest-path", n_trajectories: int = 10, progress: bool = False) -> list[dict]:
    """One row per profile: NEES / NIS summaries and the mean RMSEs over the seeds' episodes."""
    rows = []
    seeds = list(seeds)
    for name in tqdm(list(profiles), desc="profiles", unit="profile", disable=not progress):
        episode = Episode(EpisodeConfig(scenario=scenario, noise=name, filter_noise=name,
                                        n_trajectories=n_trajectories), record_trace=True)
        nees_all, nis_all, rmse = [], [], []
        for seed in seeds:
            result = run_episode(episode, high, low, seed)
            rec = episode.recorder
            arrays = rec.to_arrays()
            nees_all.append(nees(arrays["x_true"], arrays["x_est"][:, :3], np.array(rec.pose_covariances)))
            nis_all.extend(rec.nis)
            rmse.append([result["rmse_position"], result["rmse_orientation"], result["rmse_landmarks"]])
        summary = consistency_summary(np.concatenate(nees_all), np.array(nis_all))
        mean_rmse = np.nanmean(np.array(rmse, float), axis=0)
        rows.append({"profile": name, **summary, "rmse_position": float(mean_rmse[0]),
                     "rmse_orientation": float(mean_rmse[1]), "rmse_landmarks": float(mean_rmse[2])})
    return rows


def format_consistency(rows: list[dict]) -> str:
    """A plain-text table of :func:`profile_consistency` rows."""
    head = (f"{'profile':<12} {'NEES mean':>10} {'in 95%':>7} {'NIS mean':>9} {'in 95%':>7} "
            f"{'pos m':>8} {'orient':>8} {'lmk m':>8}")
    lines = [head, "-" * len(head), f"{'(expected)':<12} {3.0:>10.2f} {0.95:>7.2f} {2.0:>9.2f} {0.95:>7.2f}"]
    for r in rows:
        ne, ni = r["nees"], r["nis"]
        lines.append(f"{r['profile']:<12} {ne['mean']:>10.2f} {ne.get('fraction_within', float('nan')):>7.2f} "
                     f"{ni['mean']:>9.2f} {ni.get('fraction_within', float('nan')):>7.2f} "
                     f"{r['rmse_position']:>8.4f} {r['rmse_orientation']:>8.4f} {r['rmse_landmarks']:>8.4f}")
    return "\n".join(lines)
