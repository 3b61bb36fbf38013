"""Consistency diagnostics of a filter run: NEES of the pose, NIS of the innovations.

A consistent filter has NEES ~ chi2(3) per step and NIS ~ chi2(2) per update. The bounds on
the *mean* of N values assume independent samples; consecutive ticks of one run are
correlated, so read the mean's bounds as a screening test. :func:`episode_interval` gives
the interval of the pooled mean that respects that: a bootstrap over whole episodes (each
episode's samples stay together), the uncertainty of the estimate itself.

The NIS of the updates a gated filter applied is a truncated sample: an observation
associated only when its squared distance is below the gate ``g`` has, for a consistent
filter, the mean ``2 - g exp(-g/2) / (1 - exp(-g/2))`` (1.68 at the 95 % gate), not 2
(:func:`gated_nis_mean`). :func:`true_nis` gives the untruncated figure: every re-observation
of a mapped landmark against the landmark it truly is, gated or not.
"""

from __future__ import annotations

import numpy as np

from ..geometry import wrap_angle
from .models import MOTION_MODELS

__all__ = ["nees", "chi2_interval", "episode_interval", "consistency_summary", "estimate_control_noise",
           "odometry_residuals", "fit_odometry_noise", "fit_odometry_scale", "gated_nis_mean", "true_nis",
           "trace_consistency"]


def nees(pose_true: np.ndarray, pose_est: np.ndarray, pose_cov: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e`` per step (heading error wrapped;
    NaN where the covariance is singular).

    Args:
        pose_true: ``(T, 3)``; pose_est: ``(T, 3)``; pose_cov: ``(T, 3, 3)``.
    """
    e = np.asarray(pose_true, float)[:, :3] - np.asarray(pose_est, float)[:, :3]
    e[:, 2] = wrap_angle(e[:, 2])
    cov = np.asarray(pose_cov, float)
    try:
        sol = np.linalg.solve(cov, e[..., None])[..., 0]
    except np.linalg.LinAlgError:
        # a singular covariance (the start pose, with no prior noise) has no NEES: NaN there
        sol = np.full_like(e, np.nan)
        for t in range(e.shape[0]):
            try:
                sol[t] = np.linalg.solve(cov[t], e[t])
            except np.linalg.LinAlgError:
                pass
    return np.einsum("ti,ti->t", e, sol)


def chi2_interval(dof: int, n: int = 1, alpha: float = 0.05) -> tuple[float, float]:
    """Two-sided ``1 - alpha`` interval of the mean of ``n`` independent chi2(dof) values."""
    from scipy.stats import chi2  # here: scipy.stats is slow to import and most processes never call this

    return (float(chi2.ppf(alpha / 2, n * dof) / n), float(chi2.ppf(1 - alpha / 2, n * dof) / n))


def episode_interval(per_episode, confidence: float = 0.95, n_resamples: int = 9999,
                     seed: int = 0) -> tuple[float, float]:
    """Interval of the pooled mean of per-episode samples, by a bootstrap over episodes.

    Samples of one episode are correlated (consecutive ticks share the estimate's error), so
    the chi-square bounds of :func:`chi2_interval`, which assume independent samples, are far
    too narrow for the estimate of the mean. Resampling whole episodes (a cluster bootstrap,
    ``scipy.stats.bootstrap`` percentile method) keeps each episode's correlation and
    answers how well the episodes measured pin the filter's mean NEES (or NIS) down.

    Args:
        per_episode: one array of samples per episode (non-finite values are dropped).
        confidence: the interval's level.
        n_resamples, seed: the bootstrap's size and random state (fixed: the same
            episodes give the same interval).

    Returns:
        ``(low, high)``; ``(nan, nan)`` with fewer than two episodes with samples.
    """
    from scipy.stats import bootstrap

    sums, counts = [], []
    for values in per_episode:
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        if v.size:
            sums.append(float(v.sum()))
            counts.append(float(v.size))
    if len(sums) < 2:
        return float("nan"), float("nan")

    def pooled_mean(s, c, axis=-1):
        return np.sum(s, axis=axis) / np.sum(c, axis=axis)

    res = bootstrap((np.array(sums), np.array(counts)), pooled_mean, paired=True, vectorized=True,
                    confidence_level=confidence, n_resamples=n_resamples, method="percentile",
                    random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _summary(values, dof: int, alpha: float) -> dict:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "mean": float("nan"), "dof": dof}
    lo1, hi1 = chi2_interval(dof, 1, alpha)
    lo, hi = chi2_interval(dof, v.size, alpha)
    mean = float(v.mean())
    return {"n": int(v.size), "dof": dof, "mean": mean, "mean_lower": lo, "mean_upper": hi,
            "mean_within": bool(lo <= mean <= hi), "fraction_within": float(np.mean((v >= lo1) & (v <= hi1))),
            "expected_fraction": 1.0 - alpha}


def consistency_summary(nees_values=None, nis_values=None, alpha: float = 0.05) -> dict:
    """Small JSON-ready summary: means, their chi-square bounds, fraction of samples inside.

    Args:
        nees_values: pose NEES per step (3 dof).
        nis_values: NIS per update (2 dof).
    """
    out = {}
    if nees_values is not None:
        out["nees"] = _summary(nees_values, 3, alpha)
    if nis_values is not None:
        out["nis"] = _summary(nis_values, 2, alpha)
    return out


def gated_nis_mean(gate: float) -> float:
    """Mean NIS of a consistent filter's updates when only ``d^2 < gate`` is applied (2 dof)."""
    e = np.exp(-0.5 * gate)
    return float(2.0 - gate * e / (1.0 - e))


def odometry_residuals(pose_true: np.ndarray, odometry: np.ndarray, dt, motion: str = "arc") -> np.ndarray:
    """``odometry - (v, w)`` per interval, with ``(v, w)`` the constant velocity that moves
    ``pose_true[t - 1]`` to ``pose_true[t]`` under the motion model ``motion``.

    ``w = wrap(delta theta) / dt``; ``v`` is the displacement along the model's heading (the
    start heading for ``"euler"``, the midpoint heading otherwise) over ``dt``, divided by
    the arc's chord factor for ``"arc"``. ``odometry[t]`` is the motion from
    ``pose_true[t - 1]`` to ``pose_true[t]``; ``dt`` a scalar or one interval per row.

    Returns:
        ``(T - 1, 4)``: the residuals ``(e_v, e_w)`` and the true ``(v, w)``.
    """
    if motion not in MOTION_MODELS:
        raise ValueError(f"motion must be one of {MOTION_MODELS}, got {motion!r}")
    p = np.asarray(pose_true, float)
    u = np.asarray(odometry, float)
    if p.shape[0] != u.shape[0] or p.shape[0] < 3:
        raise ValueError("pose_true and odometry need the same length (>= 3)")
    dt = np.broadcast_to(np.asarray(dt, float), (p.shape[0],))[1:]
    d = np.diff(p, axis=0)
    dth = wrap_angle(d[:, 2])
    heading = p[:-1, 2] + (0.0 if motion == "euler" else 0.5 * dth)
    along = d[:, 0] * np.cos(heading) + d[:, 1] * np.sin(heading)
    if motion == "arc":
        along = along / np.sinc(0.5 * dth / np.pi)
    v, w = along / dt, dth / dt
    return np.stack([u[1:, 0] - v, u[1:, 1] - w, v, w], axis=-1)


def estimate_control_noise(pose_true: np.ndarray, odometry: np.ndarray, dt: float, motion: str = "euler") -> np.ndarray:
    """Estimate the odometry noise covariance ``Q`` from true motion against odometry.

    Inverts the filter's motion model per tick (:func:`odometry_residuals`) and returns
    ``E[e e^T]`` of ``e = odometry - (v, w)`` (a bias counts as noise, as it does for the
    filter). ``odometry[t]`` is the motion from ``pose_true[t - 1]`` to ``pose_true[t]``.
    """
    e = odometry_residuals(pose_true, odometry, dt, motion)[:, :2]
    return e.T @ e / e.shape[0]


def _pooled_residuals(pose_true, odometry, dt, motion: str, odometry_scale=(1.0, 1.0)) -> np.ndarray:
    """:func:`odometry_residuals` of one run or of lists of runs (taken within each run), of
    the odometry times ``odometry_scale``."""
    scale = np.asarray(odometry_scale, float).reshape(2)
    if isinstance(pose_true, (list, tuple)):
        return np.concatenate([odometry_residuals(p, np.asarray(u, float) * scale, dt, motion)
                               for p, u in zip(pose_true, odometry, strict=False)])
    return odometry_residuals(pose_true, np.asarray(odometry, float) * scale, dt, motion)


def fit_odometry_scale(pose_true, odometry, dt, motion: str = "arc") -> dict:
    """Measure the odometry's scale error: the ``odometry_scale`` ``(s_v, s_w)`` of
    :class:`~trajslam_bench.estimation.EKFSLAM` that turns the reported velocities into the
    true ones.

    Per axis, the least-squares slope ``k`` of the reported on the true velocity through the
    origin (the noise is on the reported side, so the slope is unbiased), and ``s = 1 / k``.
    The true ``(v, w)`` come from inverting ``motion`` between consecutive true poses
    (:func:`odometry_residuals`; ``w`` does not depend on the model). ``pose_true`` and
    ``odometry`` as for :func:`fit_odometry_noise`.

    Returns:
        ``{"scale": (s_v, s_w), "stderr": (se_v, se_w), "n": ticks}``; ``stderr`` is the
        standard error of each ``s`` (independent ticks assumed).
    """
    ev, ew, v, w = _pooled_residuals(pose_true, odometry, dt, motion).T
    scale, stderr = [], []
    for e, t in ((ev, v), (ew, w)):
        tt = float(t @ t)
        if not tt > 0:
            raise ValueError("fit_odometry_scale needs motion on both axes (the true v and w are all zero on one)")
        k = float((e + t) @ t) / tt
        res = e + t - k * t
        scale.append(1.0 / k)
        stderr.append(float(np.sqrt(res @ res / max(len(t) - 1, 1) / tt)) / k ** 2)
    return {"scale": (scale[0], scale[1]), "stderr": (stderr[0], stderr[1]), "n": int(v.size)}


def fit_odometry_noise(pose_true, odometry, dt: float, motion: str = "arc", odometry_scale=(1.0, 1.0)) -> dict:
    """Fit ``Q`` and the slip coefficients of :class:`~trajslam_bench.estimation.EKFSLAM` to
    runs: least squares of ``e_v^2`` and ``e_w^2`` on ``(1, |v|, |w|)`` (true velocities),
    negative coefficients dropped and the fit repeated without them.

    ``pose_true`` and ``odometry`` are one run's ``(T, 3)`` and ``(T, 2)`` arrays or lists of
    several runs' (residuals are taken within each run). The residuals are those of the
    odometry times ``odometry_scale``: the noise a filter with that calibration sees (see
    :func:`fit_odometry_scale`).

    Returns:
        ``{"q": (var_v, var_w), "q_cov": cov_vw, "slip": (a_vv, a_vw, a_wv, a_ww),
        "bias": (b_v, b_w)}`` per step of ``dt``; ``bias`` holds the slopes of ``e_v`` on
        ``v`` and ``e_w`` on ``w`` (a scale error of the odometry left uncorrected, part of
        the fitted noise).
    """
    ev, ew, v, w = _pooled_residuals(pose_true, odometry, dt, motion, odometry_scale).T
    X = np.stack([np.ones_like(v), np.abs(v), np.abs(w)], axis=-1)
    coef = []
    for e in (ev, ew):
        keep = [0, 1, 2]
        while True:
            c = np.linalg.lstsq(X[:, keep], e * e, rcond=None)[0]
            if np.all(c[1:] >= 0) or len(keep) == 1:
                break
            keep = [k for k, ck in zip(keep, c, strict=False) if k == 0 or ck >= 0]
        full = np.zeros(3)
        full[keep] = c
        full[0] = max(full[0], 0.0)
        coef.append(full)
    (qv, avv, avw), (qw, awv, aww) = coef
    cov = float(np.mean(ev * ew))
    cov = float(np.clip(cov, -0.99 * np.sqrt(qv * qw), 0.99 * np.sqrt(qv * qw)))
    return {"q": (float(qv), float(qw)), "q_cov": cov, "slip": (float(avv), float(avw), float(awv), float(aww)),
            "bias": (float(np.polyfit(v, ev, 1)[0]), float(np.polyfit(w, ew, 1)[0])), "n": int(ev.size)}


def true_nis(trace: dict) -> np.ndarray:
    """NIS of every re-observation of a mapped landmark against the landmark it truly is.

    Replays the trace (its associations, exactly) and, before each observation with a known
    id (``obs_id >= 0``) whose landmark is already in the state, computes ``y^T S^-1 y`` of
    the observation against that landmark's slot, whether the filter applied it there,
    rejected it, or made a duplicate of it: untruncated by the gate, chi2(2) for a consistent
    filter. The slot of a landmark is the one the filter applied it to last (its first slot
    until a duplicate takes over); an observation applied to a slot of its own id is scored
    there.
    """
    return _replayed_nis(trace)[0]


def _replayed_nis(trace: dict) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`true_nis`, NIS of the updates the filter applied), from one replay."""
    from .trace import replay  # the trace module builds on this one

    slot_ids = np.asarray(trace["slot_ids"]).tolist()
    ids = np.asarray(trace["obs_id"]).tolist()
    applied_slots = np.asarray(trace["obs_landmark"]).tolist()
    tracked: dict[int, int] = {}
    true_values: list[float] = []
    applied: list[float] = []

    def nis_against(ekf, k: int, slot: int) -> float:
        y, S = ekf.innovation((trace["obs_range"][k], trace["obs_bearing"][k]), slot)
        return float(y @ np.linalg.solve(S, y))

    def on_observation(ekf, k: int) -> None:
        n = ekf.n_landmarks
        lid, slot = int(ids[k]), int(applied_slots[k])
        if 0 <= slot < n:
            applied.append(nis_against(ekf, k, slot))
        if lid >= 0:
            own = 0 <= slot < len(slot_ids) and slot_ids[slot] == lid
            target = slot if own and slot < n else tracked.get(lid, -1)
            if 0 <= target < n:
                true_values.append(applied[-1] if target == slot else nis_against(ekf, k, target))
            if own:
                tracked[lid] = slot

    replay(trace, on_observation=on_observation)
    return np.asarray(true_values, float), np.asarray(applied, float)


def trace_consistency(trace: dict, alpha: float = 0.05) -> dict:
    """:func:`consistency_summary` of a trace: pose NEES from ``P_pose``, the untruncated
    :func:`true_nis` as ``nis`` and the applied updates' NIS as ``nis_gated`` (with the
    mean a consistent filter has under the trace's gate as ``expected_mean``)."""
    e = nees(trace["x_true"], trace["x_est"][:, :3], trace["P_pose"])
    true_values, applied = _replayed_nis(trace)
    out = consistency_summary(e, true_values, alpha)
    out["nis_gated"] = {**consistency_summary(nis_values=applied, alpha=alpha)["nis"],
                        "expected_mean": gated_nis_mean(float(trace["association_threshold"]))}
    return out
