"""Leaderboard statistics with rliable (Agarwal et al. 2021), the field's reporting practice.

A track's scores form an ``(episodes, seeds)`` matrix per agent: the seeds are rliable's
*tasks* (strata) and the episodes its *runs*. Reported per agent:

* the mean over seeds of the per-seed means, with a 95 % **stratified bootstrap**
  confidence interval (episodes resampled within each seed);
* the **interquartile mean** (IQM) over all episodes, with its interval;
* the **probability of improvement** over a reference agent (``random``): the chance that
  an episode of the agent beats one of the reference on the same seed, averaged over seeds
  (for metrics where lower is better the comparison is flipped).

The bootstrap uses a fixed random state, so the same records give the same intervals.

**Failed episodes count, as the worst case.** An episode the agent did not finish (it
raised, exited, crashed its process, ran over the time limit, or returned a bad action)
scores the worst value of the track's metric (:data:`WORST`): coverage 0 %, explored share
0, an RMSE of :data:`RMSE_CAP_M` metres (orientation: pi rad, the largest wrapped error).
So does an episode whose metric is undefined (an RMSE of an episode with no completed
tick). Scores are never filled from the agent's own good episodes and no seed is dropped,
so failing on purpose when an episode goes badly can only lower an agent's score; the
leaderboard also shows each agent's failure rate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["score_matrix", "interval_estimates", "iqm", "mean_of_means", "probability_of_improvement",
           "per_seed_intervals", "WORST", "RMSE_CAP_M", "worst_score"]

RMSE_CAP_M = 10.0
"""The RMSE (m) a failed episode scores: larger than every arena of the suite is wide, so no
finished episode that stayed in its arena scores worse."""

WORST = {"coverage": 0.0, "explored_share": 0.0, "rmse_position": RMSE_CAP_M, "rmse_landmarks": RMSE_CAP_M,
         "rmse_orientation": float(np.pi)}
"""The score of a failed (or undefined) episode, per metric."""

BOOTSTRAP_REPS = 2000
_SEED = 0


def _rly():
    try:
        from rliable import metrics
    except ImportError as exc:  # pragma: no cover - rliable is a dependency
        raise ImportError("the leaderboard needs rliable: pip install rliable") from exc
    return metrics


def _quiet(fn):
    """Call rliable reproducibly and without arch's FutureWarning about its RandomState argument.

    rliable's stratified bootstrap draws its resampling indices from NumPy's *global*
    generator (``np.random.choice``), whatever ``random_state`` says, so the global state is
    seeded for the call and restored after it: the same records give the same intervals in
    any process, and the caller's own global random stream is left as it was.
    """
    import functools
    import warnings

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        state = np.random.get_state()
        np.random.seed(_SEED)
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", category=FutureWarning, module=r"arch\.")
                return fn(*args, **kwargs)
        finally:
            np.random.set_state(state)
    return wrapper


def worst_score(metric: str) -> float:
    """The score a failed or undefined episode gets for ``metric`` (:data:`WORST`).

    Raises:
        KeyError: a metric with no documented worst case.
    """
    try:
        return WORST[metric]
    except KeyError:
        raise KeyError(f"no worst-case score for metric {metric!r}; known: {', '.join(WORST)}") from None


def score_matrix(records, metric: str, seeds) -> tuple[np.ndarray, int]:
    """``(episodes, seeds)`` scores of ``metric`` from records of one agent on one track.

    Failed episodes, undefined values (an episode with no completed tick) and episodes a
    seed lacks (to keep the matrix rectangular) score :func:`worst_score` of the metric;
    the count of such cells is returned.
    """
    seeds = list(seeds)
    worst = worst_score(metric)
    columns = []
    for s in seeds:
        col = [float(getattr(r, metric)) if r.status == "ok" else float("nan") for r in records if r.seed == s]
        columns.append(np.array(col, float))
    n = max([c.size for c in columns] + [1])
    out = np.full((n, len(seeds)), worst)
    filled = 0
    for j, column in enumerate(columns):
        good = np.isfinite(column)
        out[: column.size, j] = np.where(good, column, worst)
        filled += n - int(good.sum())
    return out, filled


def mean_of_means(scores: np.ndarray) -> float:
    """The mean over seeds (columns) of the per-seed means: rliable's ``aggregate_mean``, bit for bit."""
    return float(_means_of_means(np.asarray(scores, dtype=float)[None])[0])


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean (25 % trimmed mean) over all entries: rliable's ``aggregate_iqm``, bit for bit."""
    a = np.asarray(scores, dtype=float)
    return float(_iqms(a[None])[0]) if a.size else float("nan")


def _stratified_interval(scores: np.ndarray, statistic) -> tuple[np.ndarray, np.ndarray]:
    """The 95 % percentile interval of ``statistic`` by rliable's stratified bootstrap.

    rliable (``library.get_interval_estimates``, on arch's ``IIDBootstrap.conf_int``) draws
    one ``np.random.choice(n, (n, m))`` of episode indices per replicate from NumPy's global
    generator, evaluates the statistic on each resampled matrix in a Python loop and takes
    ``np.percentile`` of the replicates. Here the same draws come in one call (the global
    stream gives the same numbers in one draw as in ``BOOTSTRAP_REPS`` draws), and
    ``statistic`` evaluates all replicates at once, ``(reps, n, m) -> (reps, k)``, with the
    reductions of the per-replicate functions: the same intervals bit for bit, without the
    loop, which took most of writing a leaderboard's pages. ``tests/test_bench.py`` checks
    them against rliable.
    """
    n, m = scores.shape
    draws = np.random.choice(n, (BOOTSTRAP_REPS, n, m), replace=True)
    results = np.asarray(statistic(scores[draws, np.arange(m)]), dtype=float)
    alpha = (1.0 - 0.95) / 2  # arch's two-sided tail, written as it computes it
    percentiles = [100 * alpha, 100 * (1.0 - alpha)]
    lower, upper = np.zeros(results.shape[1]), np.zeros(results.shape[1])
    for i in range(results.shape[1]):
        lower[i], upper[i] = np.percentile(results[:, i], percentiles)
    return lower, upper


def _means_of_means(resampled: np.ndarray) -> np.ndarray:
    """:func:`mean_of_means` of each matrix of a ``(reps, n, m)`` stack.

    The reductions ``numpy.mean`` makes (rliable's ``aggregate_mean``), without its per-call
    argument handling; over a stack they give each matrix's numbers bit for bit.
    """
    reps, n, m = resampled.shape
    return np.add.reduce(np.add.reduce(resampled, axis=1) / n, axis=1) / m


def _iqms(resampled: np.ndarray) -> np.ndarray:
    """:func:`iqm` of each matrix of a ``(reps, n, m)`` stack.

    The NumPy operations of ``scipy.stats.trim_mean(x, 0.25, axis=None)``, which rliable's
    ``aggregate_iqm`` calls (a partition at the two cuts, the mean between them), without
    SciPy's per-call argument handling.
    """
    flat = resampled.reshape(len(resampled), -1)
    low = int(0.25 * flat.shape[1])
    high = flat.shape[1] - low
    return np.mean(np.partition(flat, (low, high - 1), axis=1)[:, low:high], axis=1)


@_quiet
def interval_estimates(scores: dict[str, np.ndarray]) -> dict[str, dict]:
    """Per agent: ``mean``, ``mean_ci`` (95 %), ``iqm``, ``iqm_ci``, by rliable's stratified bootstrap."""
    out = {}
    for k, v in scores.items():
        if v.size and np.all(np.isfinite(v)):
            lower, upper = _stratified_interval(v, lambda r: np.stack([_means_of_means(r), _iqms(r)], axis=1))
            out[k] = {"mean": mean_of_means(v), "mean_ci": [float(lower[0]), float(upper[0])],
                      "iqm": iqm(v), "iqm_ci": [float(lower[1]), float(upper[1])]}
    for k in scores:
        if k not in out:
            v = scores[k]
            out[k] = {"mean": float(np.nanmean(np.nanmean(v, axis=0))) if np.isfinite(v).any() else float("nan"),
                      "mean_ci": [float("nan")] * 2, "iqm": float("nan"), "iqm_ci": [float("nan")] * 2}
    return out


def probability_of_improvement(x: np.ndarray, y: np.ndarray, higher_is_better: bool) -> float:
    """P(an episode of ``x`` beats one of ``y`` on the same seed), averaged over seeds."""
    metrics = _rly()
    if x.shape[1] != y.shape[1] or not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return float("nan")
    sign = 1.0 if higher_is_better else -1.0
    return float(metrics.probability_of_improvement(sign * x, sign * y))


@_quiet
def per_seed_intervals(scores: np.ndarray) -> np.ndarray:
    """``(seeds, 3)``: per seed the mean and its 95 % bootstrap interval (rliable's, one task each)."""
    out = np.full((scores.shape[1], 3), np.nan)
    for j in range(scores.shape[1]):
        col = scores[:, j:j + 1]
        if not np.all(np.isfinite(col)):
            continue
        lower, upper = _stratified_interval(col, lambda r: _means_of_means(r)[:, None])
        out[j] = [mean_of_means(col), lower[0], upper[0]]
    return out
