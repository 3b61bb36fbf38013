"""Exploration efficiency on the leaderboard: coverage against distance and time, and what it took to get there.

Two agents that both reach 60 % coverage are not equal if one needs half the distance.
From each episode's record (:mod:`trajslam_bench.bench.records`: ``discoveries``,
``ticks_to_50``) a high-level track reports:

* ``coverage_auc`` (%): the area under the coverage-distance curve, normalised: the mean
  coverage over the distance ``0 .. D_max`` travelled, with ``D_max`` fixed per track
  (:func:`distance_budget`: the track's trajectories times the farthest sensing location a
  decision can choose, 10 x 0.5 m = 5 m on the built-in tracks). The curve is the exact step
  function of the episode's discoveries; after the episode ends it stays at its final
  coverage (the robot stopped, having used less distance). In ``[0, 100]``: 100 only when
  every landmark was observed at the start.
* ``ticks_to_50``: the first tick with at least 50 % of the landmarks observed. An episode
  that never got there scores the tick budget ``T_max`` (:func:`tick_budget`: twice the
  track's nominal ticks, trajectories times goals, 500 on the built-in tracks), and so does
  one that got there later; lower is better.

Both are aggregated like the ranking metric (:mod:`trajslam_bench.bench.stats`): an
``(episodes, seeds)`` matrix per agent, the mean of the per-seed means with a 95 %
stratified-bootstrap interval. A failed episode scores the worst case: AUC 0, ticks to
50 % ``T_max``. Records written before the efficiency fields existed have no value:
the agent's cell shows "—" rather than a number made up for them.

Plots (:func:`plot_coverage_curves`, :func:`plot_rmse_along`): the coverage curves of each
agent against distance and against ticks, the mean over seeds of the per-seed mean curves
with a 95 % bootstrap band over seeds (failed episodes count as 0 % throughout), and for
low-level tracks the landmark RMSE of each trajectory along the episode (finished episodes
only, as the 10 m worst case would flatten every curve; a trajectory index is averaged over
the seeds whose episodes got to it: one that ended on a collision stops there).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from trajslam_bench.bench import stats
from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.bench.tracks import Track

__all__ = ["EFFICIENCY_METRICS", "distance_budget", "tick_budget", "coverage_auc", "efficiency_score",
           "efficiency_matrix", "efficiency_estimates", "coverage_at", "mean_curve_band", "plot_coverage_curves",
           "plot_rmse_along", "BAND_REPS", "EFFICIENCY_HEADER", "MISSING", "format_estimate", "table_note"]

EFFICIENCY_METRICS = {"coverage_auc": True, "ticks_to_50": False}
"""The efficiency metrics of a high-level track and whether higher is better."""
BAND_REPS = 2000
"""Bootstrap resamples of the seeds behind a curve's band."""
_SEED = 0


def distance_budget(track: Track) -> float:
    """``D_max`` (m) of ``track``: trajectories per episode times the farthest sensing location (``sensing.d_max``)."""
    cfg = track.episode_config()
    return float(cfg.n_trajectories * cfg.sensing.d_max)


def tick_budget(track: Track) -> int:
    """``T_max`` of ``track``: twice its nominal ticks (trajectories x goals); ticks to 50 % never scores above it."""
    cfg = track.episode_config()
    return int(2 * cfg.n_trajectories * cfg.n_goals)


def _steps(record: EpisodeRecord, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """A record's coverage step function: where it steps (``axis``: ``"distance_m"``, ``"tick"``) and to what (%)."""
    d = record.discoveries
    x = np.asarray(d[axis], float)
    y = 100.0 * np.asarray(d["landmarks"], float) / max(1, int(record.landmarks))
    return x, y


def coverage_at(record: EpisodeRecord, grid: np.ndarray, axis: str = "distance_m") -> np.ndarray:
    """The record's coverage (%) at each point of ``grid`` (distances in m or ticks); zeros for a failed episode.

    Raises:
        ValueError: a finished episode's record without the efficiency fields.
    """
    grid = np.asarray(grid, float)
    if record.status != "ok":
        return np.zeros_like(grid)
    if not record.has_efficiency:
        raise ValueError(f"record {record.key} has no discoveries (written before the efficiency fields existed)")
    x, y = _steps(record, axis)
    idx = np.searchsorted(x, grid, side="right") - 1
    return np.where(idx >= 0, y[np.clip(idx, 0, None)], 0.0)


def coverage_auc(record: EpisodeRecord, d_max: float) -> float:
    """Mean coverage (%) over the distance ``0 .. d_max``, exact for the step function; NaN without the data."""
    if record.status != "ok" or not record.has_efficiency or not d_max > 0:
        return float("nan")
    x, y = _steps(record, "distance_m")
    edges = np.clip(np.append(x, d_max), 0.0, d_max)
    return float(np.sum(y * np.diff(edges)) / d_max)


def efficiency_score(record: EpisodeRecord, metric: str, track: Track) -> float:
    """One episode's ``metric`` (``coverage_auc`` or ``ticks_to_50``) on ``track``, worst case for a failure.

    NaN for a finished episode whose record lacks the efficiency fields (an older record).
    """
    if metric not in EFFICIENCY_METRICS:
        raise KeyError(f"unknown efficiency metric {metric!r}; known: {', '.join(EFFICIENCY_METRICS)}")
    budget = tick_budget(track)
    if record.status != "ok":
        return 0.0 if metric == "coverage_auc" else float(budget)
    if not record.has_efficiency:
        return float("nan")
    if metric == "coverage_auc":
        return coverage_auc(record, distance_budget(track))
    return float(budget if record.ticks_to_50 is None else min(int(record.ticks_to_50), budget))


def efficiency_matrix(records: Sequence[EpisodeRecord], metric: str, track: Track) -> np.ndarray | None:
    """``(episodes, seeds)`` scores of ``metric`` of one agent's records; ``None`` if any lacks the fields.

    Cells a seed lacks (to keep the matrix rectangular) score the worst case, as in
    :func:`~trajslam_bench.bench.stats.score_matrix`.
    """
    worst = 0.0 if metric == "coverage_auc" else float(tick_budget(track))
    columns = []
    for s in track.seeds:
        col = np.array([efficiency_score(r, metric, track) for r in records if r.seed == s], float)
        if not np.all(np.isfinite(col)):
            return None
        columns.append(col)
    n = max([c.size for c in columns] + [1])
    out = np.full((n, len(columns)), worst)
    for j, col in enumerate(columns):
        out[: col.size, j] = col
    return out


def efficiency_estimates(track: Track, by_agent: dict[str, list[EpisodeRecord]]) -> dict[str, dict[str, dict]]:
    """Per efficiency metric, per agent: ``mean``, ``mean_ci``, ``iqm``, ``iqm_ci`` (NaN where records lack data)."""
    out: dict[str, dict[str, dict]] = {}
    nan = {"mean": float("nan"), "mean_ci": [float("nan")] * 2, "iqm": float("nan"), "iqm_ci": [float("nan")] * 2}
    for metric in EFFICIENCY_METRICS:
        matrices = {a: efficiency_matrix(recs, metric, track) for a, recs in by_agent.items()}
        usable = {a: m for a, m in matrices.items() if m is not None}
        est = stats.interval_estimates(usable) if usable else {}
        out[metric] = {a: est.get(a, dict(nan)) for a in by_agent}
    return out


def mean_curve_band(curves: dict[int, np.ndarray], reps: int = BAND_REPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds of the per-seed mean curves, with a 95 % percentile-bootstrap band over seeds.

    Args:
        curves: per seed, an ``(episodes, points)`` array of curves. NaN marks a point an
            episode did not reach; a point's mean is over the seeds with a value there.

    Returns:
        ``(mean, low, high)``, each ``(points,)`` (NaN where no seed has a value). One seed
        gives a band of zero width.
    """
    with warnings.catch_warnings():  # points no episode reached are NaN on purpose
        warnings.simplefilter("ignore", RuntimeWarning)
        per_seed = np.stack([np.nanmean(np.asarray(c, float), axis=0) for c in curves.values()])
        mean = np.nanmean(per_seed, axis=0)
        rng = np.random.RandomState(_SEED)
        picks = rng.randint(0, per_seed.shape[0], size=(reps, per_seed.shape[0]))
        boot = np.nanmean(per_seed[picks], axis=1)
        return mean, np.nanpercentile(boot, 2.5, axis=0), np.nanpercentile(boot, 97.5, axis=0)


def _by_seed(records: Sequence[EpisodeRecord]) -> dict[int, list[EpisodeRecord]]:
    out: dict[int, list[EpisodeRecord]] = {}
    for r in records:
        out.setdefault(int(r.seed), []).append(r)
    return out


def _usable(records: Sequence[EpisodeRecord]) -> bool:
    return bool(records) and all(r.status != "ok" or r.has_efficiency for r in records)


def plot_coverage_curves(track: Track, agents: dict[str, list[EpisodeRecord]], path: Path,
                         labels: dict[str, str] | None = None) -> bool:
    """Coverage against distance and against ticks per agent, with 95 % bands over seeds; ``False`` if nothing to plot.

    Agents whose records lack the efficiency fields are left out; nothing is drawn when no
    finished episode has them.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plotted = {a: recs for a, recs in agents.items() if _usable(recs)}
    if not any(r.has_efficiency for recs in plotted.values() for r in recs):  # old records, or only failures
        return False
    d_max, t_max = distance_budget(track), tick_budget(track)
    longest = max((float(r.distance_m) for recs in plotted.values() for r in recs if r.status == "ok"), default=d_max)
    axes_spec = [("distance_m", np.linspace(0.0, max(d_max, longest), 201), "distance travelled (m)"),
                 ("tick", np.arange(0, max(t_max // 2, max((r.ticks for recs in plotted.values() for r in recs),
                                                           default=0)) + 1), "ticks (0.1 s)")]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110, sharey=True)
    for ax, (axis, grid, xlabel) in zip(axes, axes_spec, strict=True):
        for name, recs in plotted.items():
            curves = {s: np.stack([coverage_at(r, grid, axis) for r in rs]) for s, rs in _by_seed(recs).items()}
            mean, lo, hi = mean_curve_band(curves)
            (line,) = ax.step(grid, mean, where="post", label=(labels or {}).get(name, name), lw=1.4)
            ax.fill_between(grid, lo, hi, step="post", alpha=0.2, color=line.get_color(), lw=0)
        if axis == "distance_m":
            ax.axvline(d_max, color="0.5", ls=":", lw=1)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage (%)")
    axes[0].set_ylim(0, 100)
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{track.name} v{track.version}: coverage, mean over seeds, 95 % bootstrap band "
                 f"(dotted: D_max = {d_max:g} m)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return True


def plot_rmse_along(track: Track, agents: dict[str, list[EpisodeRecord]], path: Path,
                    labels: dict[str, str] | None = None) -> bool:
    """Landmark RMSE of each trajectory along the episode, per agent (finished episodes); ``False``: nothing drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_traj = track.episode_config().n_trajectories
    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=110)
    drawn = False
    x = np.arange(1, n_traj + 1)
    for name, recs in agents.items():
        curves: dict[int, np.ndarray] = {}
        for s, rs in _by_seed([r for r in recs if r.status == "ok" and r.has_efficiency]).items():
            rows = np.full((len(rs), n_traj), np.nan)  # NaN: a trajectory the episode did not get to
            for i, r in enumerate(rs):
                values = [np.nan if v is None else float(v) for v in r.progress.get("rmse_landmarks", [])[1:]]
                rows[i, : min(n_traj, len(values))] = values[:n_traj]
            curves[s] = rows
        if not curves:
            continue
        mean, lo, hi = mean_curve_band(curves)
        ok = np.isfinite(mean)
        if not ok.any():
            continue
        (line,) = ax.plot(x[ok], mean[ok], marker="o", ms=3, label=(labels or {}).get(name, name))
        ax.fill_between(x[ok], lo[ok], hi[ok], alpha=0.2, color=line.get_color(), lw=0)
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.set_xlabel("trajectory")
    ax.set_ylabel("landmark RMSE (m)")
    ax.set_xticks(x)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{track.name} v{track.version}: landmark RMSE per trajectory, mean over the seeds that got "
                 f"there, 95 % bootstrap band", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return True


EFFICIENCY_HEADER = ("coverage AUC (%) [95% CI]", "ticks to 50 % [95% CI]")
"""The table columns of a high-level track's efficiency metrics, in :data:`EFFICIENCY_METRICS` order."""
MISSING = "\u2014"
"""What a table shows for an efficiency value the records do not hold."""


def format_estimate(estimate: dict, metric: str) -> str:
    """``mean [low, high]`` of an efficiency metric's estimate, :data:`MISSING` where undefined."""
    def one(v: float) -> str:
        return f"{v:.1f}" if metric == "coverage_auc" else f"{v:.0f}"

    mean, (lo, hi) = estimate["mean"], estimate["mean_ci"]
    if not np.isfinite(mean):
        return MISSING
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return one(mean)
    return f"{one(mean)} [{one(lo)}, {one(hi)}]"


def table_note(track: Track) -> str:
    """The table's note on the efficiency columns of ``track``."""
    return (f"*coverage AUC*: mean coverage over the first {distance_budget(track):g} m travelled (D_max; after an "
            f"episode ends its coverage stays at its final value), higher is better; *ticks to 50 %*: the first "
            f"tick with half the landmarks observed, lower is better, {tick_budget(track)} (T_max) when never "
            f"reached. Both are means of per-seed means with 95 % stratified-bootstrap intervals; a failed episode "
            f"scores AUC 0 and T_max. {MISSING}: records written before these metrics existed.")
