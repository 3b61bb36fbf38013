"""Consistency diagnostics of a filter run: NEES of the pose, NIS of the innovations.

A consistent filter has NEES ~ chi2(3) per step and NIS ~ chi2(2) per update. The bounds on
the *mean* of N values assume independent samples; consecutive ticks of one run are
correlated, so read the mean's bounds as a screening test, the per-sample fraction inside
the 95 % interval as the more robust figure.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from ..geometry import wrap_angle

__all__ = ["nees", "chi2_interval", "consistency_summary", "estimate_control_noise"]


def nees(pose_true: np.ndarray, pose_est: np.ndarray, pose_cov: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e`` per step (heading error wrapped).

    Args:
        pose_true: ``(T, 3)``; pose_est: ``(T, 3)``; pose_cov: ``(T, 3, 3)``.
    """
    e = np.asarray(pose_true, float)[:, :3] - np.asarray(pose_est, float)[:, :3]
    e[:, 2] = wrap_angle(e[:, 2])
    sol = np.linalg.solve(np.asarray(pose_cov, float), e[..., None])[..., 0]
    return np.einsum("ti,ti->t", e, sol)


def chi2_interval(dof: int, n: int = 1, alpha: float = 0.05) -> tuple[float, float]:
    """Two-sided ``1 - alpha`` interval of the mean of ``n`` independent chi2(dof) values."""
    return (float(chi2.ppf(alpha / 2, n * dof) / n), float(chi2.ppf(1 - alpha / 2, n * dof) / n))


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


def estimate_control_noise(pose_true: np.ndarray, odometry: np.ndarray, dt: float) -> np.ndarray:
    """Estimate the odometry noise covariance ``Q`` from true motion against odometry.

    Inverts the filter's motion model per tick: ``v = (delta p . heading) / dt``,
    ``w = wrap(delta theta) / dt`` with the heading at the start of the tick, and returns
    ``E[e e^T]`` of ``e = odometry - (v, w)`` (a bias counts as noise, as it does for the
    filter). ``odometry[t]`` is the motion from ``pose_true[t - 1]`` to ``pose_true[t]``.
    """
    p = np.asarray(pose_true, float)
    u = np.asarray(odometry, float)
    if p.shape[0] != u.shape[0] or p.shape[0] < 3:
        raise ValueError("pose_true and odometry need the same length (>= 3)")
    d = np.diff(p, axis=0)
    th = p[:-1, 2]
    v = (d[:, 0] * np.cos(th) + d[:, 1] * np.sin(th)) / dt
    w = wrap_angle(d[:, 2]) / dt
    e = u[1:] - np.stack([v, w], axis=-1)
    return e.T @ e / e.shape[0]
