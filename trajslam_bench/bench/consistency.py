"""Filter consistency under each noise profile: pose NEES and innovation NIS in the closed loop.

The thesis never measured it. Here each profile drives both the simulated sensors (its
``sim_q`` / ``sim_r``) and the filter (its ``q`` / ``r`` / ``cx`` / ``slip`` and motion
model), the robot explores with the given agents, and the filter's trace gives NEES (3 dof,
expected mean 3) per tick and NIS (2 dof, expected mean 2).

NIS comes two ways (see :mod:`trajslam_bench.estimation.consistency`): ``nis`` over every
re-observation of a mapped landmark against the landmark it truly is (chi2(2) for a
consistent filter), and ``nis_gated`` over the updates the filter applied, which the
association gate truncates (expected 1.68 at the 95 % gate, not 2).

:func:`variant_consistency` is the ablation: the recorded data of the closed-loop runs go
through other filters (motion model, noise, linearization) offline, so every variant sees
the same odometry and observations. :func:`calibrate_odometry_noise` measures the odometry
calibration and noise the ``calibrated`` profile assumes. ``python -m trajslam_bench.bench.consistency``
prints the ablation table of the default filter's variants.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from trajslam_bench.envs.episode import Episode, EpisodeConfig
from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.estimation import fit_odometry_noise, fit_odometry_scale, rerun
from trajslam_bench.metrics import trace_metrics
from trajslam_bench import MAX_EPISODE_STEPS
from trajslam_bench.noise import (CALIBRATED, DEFAULT_NOISE, MEASURED_ODOMETRY_SCALE, MEASURED_THESIS_Q,
                                   MEASURED_THESIS_SLIP)
from trajslam_bench.planning import N_GOALS
from trajslam_bench.seeding import CALIBRATION_SEEDS, CONSISTENCY_SEEDS

__all__ = ["profile_consistency", "format_consistency", "record_traces", "variant_consistency",
           "calibrate_odometry_noise", "DEFAULT_VARIANTS"]



def record_traces(scenario: str, profile: str, seeds: Iterable[int], high: str = "frontier",
                  low: str = "shortest-path", n_trajectories: int = MAX_EPISODE_STEPS, noise: str = DEFAULT_NOISE,
                  progress: bool = False) -> list[tuple[dict[str, np.ndarray], np.ndarray, EpisodeRecord]]:
    """Closed-loop episodes with the filter assuming ``profile``: ``(trace, true landmarks,
    episode record)`` per seed."""
    out = []
    episode = Episode(EpisodeConfig(scenario=scenario, noise=noise, filter_noise=profile,
                                    n_trajectories=n_trajectories), record_trace=True)
    for seed in tqdm(list(seeds), desc=profile, unit="episode", disable=not progress, leave=False):
        result = run_episode(episode, high, low, seed)
        recorder, arena = episode.recorder, episode.arena
        if recorder is None or arena is None:  # record_trace=True and reset() give both
            raise RuntimeError("the episode kept no trace")
        out.append((recorder.to_arrays(), arena.landmarks.copy(), result))
    return out


def _pooled(traces: list[dict]) -> dict:
    """One consistency summary over several traces (samples pooled)."""
    from trajslam_bench.estimation import consistency_summary, episode_interval, nees
    from trajslam_bench.estimation.consistency import _replayed_nis, gated_nis_mean

    nees_all, nis_all, gated_all = [], [], []
    for tr in traces:
        nees_all.append(nees(tr["x_true"], tr["x_est"][:, :3], tr["P_pose"]))
        true_values, applied = _replayed_nis(tr)
        nis_all.append(true_values)
        gated_all.append(applied)
    out = consistency_summary(np.concatenate(nees_all), np.concatenate(nis_all))
    # the estimate's own uncertainty: episodes resampled whole (their ticks are correlated)
    for key, per_episode in (("nees", nees_all), ("nis", nis_all)):
        out[key]["episodes"] = len(per_episode)
        out[key]["interval"] = list(episode_interval(per_episode))
    out["nis_gated"] = {**consistency_summary(nis_values=np.concatenate(gated_all))["nis"],
                        "expected_mean": gated_nis_mean(float(traces[0]["association_threshold"]))}
    return out


def _duplicates(traces: list[dict]) -> int:
    dup = 0
    for tr in traces:
        ids = [int(i) for i in tr["slot_ids"] if i >= 0]
        dup += len(ids) - len(set(ids))
    return dup


def profile_consistency(scenario: str, profiles: Iterable[str], seeds: Iterable[int], high: str = "frontier",
                        low: str = "shortest-path", n_trajectories: int = MAX_EPISODE_STEPS,
                        progress: bool = False) -> list[dict]:
    """One row per profile: NEES / NIS summaries and the mean RMSEs over the seeds' episodes."""
    rows = []
    seeds = list(seeds)
    for name in tqdm(list(profiles), desc="profiles", unit="profile", disable=not progress):
        runs = record_traces(scenario, name, seeds, high, low, n_trajectories, noise=name)
        summary = _pooled([tr for tr, _, _ in runs])
        rmse = np.array([[r["rmse_position"], r["rmse_orientation"], r["rmse_landmarks"]] for _, _, r in runs], float)
        mean_rmse = np.nanmean(rmse, axis=0)
        rows.append({"profile": name, **summary, "duplicates": _duplicates([tr for tr, _, _ in runs]),
                     "rmse_position": float(mean_rmse[0]), "rmse_orientation": float(mean_rmse[1]),
                     "rmse_landmarks": float(mean_rmse[2])})
    return rows


# earlier choices of the calibrated profile, uncorrected odometry: a constant Q, then the
# turn-rate slip fitted to the uncorrected odometry (which absorbed its scale error as noise)
_CONSTANT_Q = {"Q": np.diag([0.0101, 0.004]), "slip": np.zeros((2, 2)), "odometry_scale": (1.0, 1.0)}
_UNCORRECTED_SLIP_Q = {"Q": np.diag([0.01, 0.00245]), "slip": np.array([[0.0, 0.0], [0.0, 0.00119]]),
                           "odometry_scale": (1.0, 1.0)}
# the calibrated profile: odometry corrected by the measured scale, the noise fitted after it
_CALIBRATED = {"Q": np.diag(MEASURED_THESIS_Q), "slip": np.asarray(MEASURED_THESIS_SLIP, float).reshape(2, 2),
                   "odometry_scale": MEASURED_ODOMETRY_SCALE}
# the scale correction with the noise fitted before it
_CORRECTED_UNCORRECTED_Q = {**_UNCORRECTED_SLIP_Q, "odometry_scale": MEASURED_ODOMETRY_SCALE}

#: the ablation of :func:`variant_consistency`: each a complete choice of motion model,
#: odometry calibration and noise, and linearization (``R`` and ``Cx`` come from the
#: recorded filter)
DEFAULT_VARIANTS: dict[str, dict] = {
    "euler, constant Q": dict(motion="euler", linearization="standard", **_CONSTANT_Q),
    "arc, constant Q": dict(motion="arc", linearization="standard", **_CONSTANT_Q),
    "euler, uncorrected, slip Q": dict(motion="euler", linearization="standard", **_UNCORRECTED_SLIP_Q),
    "arc, uncorrected, slip Q": dict(motion="arc", linearization="standard", **_UNCORRECTED_SLIP_Q),
    "euler, corrected, old slip Q": dict(motion="euler", linearization="standard", **_CORRECTED_UNCORRECTED_Q),
    "euler, corrected, refit Q (default)": dict(motion="euler", linearization="standard", **_CALIBRATED),
    "midpoint, corrected, refit Q": dict(motion="midpoint", linearization="standard", **_CALIBRATED),
    "arc, corrected, refit Q": dict(motion="arc", linearization="standard", **_CALIBRATED),
    "euler, uncorrected, slip Q, FEJ": dict(motion="euler", linearization="fej", **_UNCORRECTED_SLIP_Q),
    "euler, corrected, refit Q, FEJ": dict(motion="euler", linearization="fej", **_CALIBRATED),
    "arc, corrected, refit Q, FEJ": dict(motion="arc", linearization="fej", **_CALIBRATED),
    "euler, corrected, refit Q, invariant": dict(motion="euler", linearization="invariant", **_CALIBRATED),
}


def variant_consistency(runs: Sequence[tuple[dict[str, np.ndarray], np.ndarray, Any]],
                        variants: Mapping[str, dict] | None = None, known_correspondence: bool = False,
                        progress: bool = False) -> list[dict]:
    """Re-filter recorded runs (from :func:`record_traces`) with each variant's
    :class:`~trajslam_bench.estimation.EKFSLAM` options; one row per variant with the pooled
    NEES / NIS, duplicates and the RMSEs of the re-filtered traces."""
    rows = []
    for name, options in tqdm(list((variants or DEFAULT_VARIANTS).items()), desc="variants", unit="variant",
                              disable=not progress):
        traces = [rerun(tr, lm, known_correspondence=known_correspondence, **options).to_arrays()
                  for tr, lm, _ in runs]
        metrics = [trace_metrics(tr, trajectory_length=N_GOALS) for tr in traces]
        rmse = np.nanmean([[m["rmse_position"], m["rmse_orientation"], m["rmse_landmarks"]] for m in metrics], axis=0)
        rows.append({"profile": name, **_pooled(traces), "duplicates": _duplicates(traces),
                     "rmse_position": float(rmse[0]), "rmse_orientation": float(rmse[1]),
                     "rmse_landmarks": float(rmse[2])})
    return rows


def calibrate_odometry_noise(scenario: str = "landmarks-30", seeds: Iterable[int] = CALIBRATION_SEEDS,
                             lows: Iterable[str] = ("shortest-path", "random"), motion: str = "arc",
                             noise: str = DEFAULT_NOISE, significance: float = 3.0, progress: bool = False) -> dict:
    """Measure the odometry calibration and noise of the simulated base: closed-loop
    episodes (frontier sensing locations, each low-level agent of ``lows``), then
    :func:`fit_odometry_scale` and :func:`fit_odometry_noise` of their true poses against
    their odometry. How ``MEASURED_ODOMETRY_SCALE``, ``MEASURED_THESIS_Q`` and
    ``MEASURED_THESIS_SLIP`` were obtained.

    Returns:
        ``{"scale_fit": ..., "odometry_scale": (s_v, s_w), "noise": ...}``: the scale fit,
        the calibration used (an axis whose scale is within ``significance`` standard errors
        of 1 is left at 1), and the noise fit of the odometry corrected by it.
    """
    poses, odometry = [], []
    for low in lows:
        for tr, _, _ in record_traces(scenario, CALIBRATED, seeds, low=low, noise=noise, progress=progress):
            poses.append(tr["x_true"])
            odometry.append(tr["odometry"])
    scale_fit = fit_odometry_scale(poses, odometry, 0.1, motion)
    scale = tuple(s if abs(s - 1.0) > significance * se else 1.0
                  for s, se in zip(scale_fit["scale"], scale_fit["stderr"], strict=False))
    return {"scale_fit": scale_fit, "odometry_scale": scale,
            "noise": fit_odometry_noise(poses, odometry, 0.1, motion, odometry_scale=scale)}


def _interval(summary: dict) -> str:
    low, high = summary.get("interval", (float("nan"), float("nan")))
    return "-" if not np.isfinite([low, high]).all() else f"[{low:.2f}, {high:.2f}]"


def format_consistency(rows: list[dict]) -> str:
    """A plain-text table of :func:`profile_consistency` (or :func:`variant_consistency`) rows."""
    width = max([12] + [len(r["profile"]) for r in rows])
    head = (f"{'profile':<{width}} {'NEES mean':>10} {'interval':>16} {'in 95%':>7} {'NIS mean':>9} "
            f"{'interval':>16} {'in 95%':>7} {'gated':>6} {'dups':>5} {'pos m':>8} {'orient':>8} {'lmk m':>8}")
    gate_expected = rows[0]["nis_gated"]["expected_mean"] if rows else float("nan")
    lines = [head, "-" * len(head),
             f"{'(expected)':<{width}} {3.0:>10.2f} {'':>16} {0.95:>7.2f} {2.0:>9.2f} {'':>16} {0.95:>7.2f} "
             f"{gate_expected:>6.2f}"]
    for r in rows:
        ne, ni, ng = r["nees"], r["nis"], r["nis_gated"]
        lines.append(f"{r['profile']:<{width}} {ne['mean']:>10.2f} {_interval(ne):>16} "
                     f"{ne.get('fraction_within', float('nan')):>7.2f} {ni['mean']:>9.2f} {_interval(ni):>16} "
                     f"{ni.get('fraction_within', float('nan')):>7.2f} {ng['mean']:>6.2f} "
                     f"{r['duplicates']:>5d} {r['rmse_position']:>8.4f} {r['rmse_orientation']:>8.4f} "
                     f"{r['rmse_landmarks']:>8.4f}")
    episodes = rows[0]["nees"].get("episodes", 0) if rows else 0
    lines.append(f"interval: 95 % bootstrap interval of the mean over the {episodes} episodes (resampled whole); "
                 "in 95%: the share of samples inside chi2's 95 % interval")
    lines.append("NIS: every re-observation of a mapped landmark against its true landmark; gated: the applied "
                 "updates only (truncated by the association gate); dups: landmarks mapped twice")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the ablation table: the default filter's closed-loop runs, re-filtered by each variant."""
    parser = argparse.ArgumentParser(prog="python -m trajslam_bench.bench.consistency",
                                     description=main.__doc__)
    parser.add_argument("scenario", nargs="?", default="landmarks-15", help="scenario (default landmarks-15)")
    parser.add_argument("--seeds", default=",".join(map(str, CONSISTENCY_SEEDS)),
                        help=f"comma-separated seeds (default: the {len(CONSISTENCY_SEEDS)} consistency seeds, "
                             f"{CONSISTENCY_SEEDS[0]}..{CONSISTENCY_SEEDS[-1]})")
    parser.add_argument("--profile", default=CALIBRATED, help="filter profile of the recorded runs")
    parser.add_argument("--known-correspondence", action="store_true",
                        help="re-filter with the true landmark ids instead of Mahalanobis association")
    parser.add_argument("--calibrate", action="store_true",
                        help="instead, measure the odometry calibration and noise (landmarks-30, the calibration "
                             f"seeds {CALIBRATION_SEEDS[0]}..{CALIBRATION_SEEDS[-1]})")
    args = parser.parse_args(argv)
    if args.calibrate:
        print(calibrate_odometry_noise(progress=True))
        return 0
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    runs = record_traces(args.scenario, args.profile, seeds, progress=True)
    print(format_consistency(variant_consistency(runs, known_correspondence=args.known_correspondence,
                                                 progress=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
