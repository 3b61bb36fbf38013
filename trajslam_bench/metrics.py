"""Scoring metrics of an exploration run (thesis 4.4.4, eq. 4.20 and 4.21).

Per step ``k`` of a trajectory:

* robot position error  ``sqrt(((x - x^)^2 + (y - y^)^2) / 2)``
* robot orientation error ``|wrap(theta - theta^)|``
* landmark RMSE ``sqrt(sum_j ||l_j - l^_j||^2 / n)`` over the ``n`` landmarks in the
  estimate at step ``k`` that are matched to a true landmark

each averaged over the ``N`` steps of the trajectory (eq. 4.21), then over the trajectories
of an episode and over episodes. A step with no matched landmark has no landmark RMSE; the
trajectory's landmark figure averages the steps that have one (NaN if none does). Plus the
coverage (percentage of the arena's landmarks discovered) and the number of collision-free
trajectories. Everything returns Python floats / ints / dicts of them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from .geometry import wrap_angle

__all__ = ["position_errors", "orientation_errors", "landmark_rmse_per_step", "trajectory_rmse",
           "average_metrics", "coverage", "collision_free_trajectories", "trace_metrics"]


def position_errors(pose_true, pose_est) -> np.ndarray:
    """Per-step robot position RMSE ``sqrt((dx^2 + dy^2) / 2)``; ``(T, >=2)`` inputs, ``(T,)`` out."""
    t = np.asarray(pose_true, float).reshape(-1, np.shape(pose_true)[-1])
    e = np.asarray(pose_est, float).reshape(-1, np.shape(pose_est)[-1])
    return np.sqrt(((t[:, 0] - e[:, 0]) ** 2 + (t[:, 1] - e[:, 1]) ** 2) / 2.0)


def orientation_errors(pose_true, pose_est) -> np.ndarray:
    """Per-step ``|wrap(theta - theta^)|``; poses ``(T, 3)``."""
    t = np.asarray(pose_true, float).reshape(-1, np.shape(pose_true)[-1])
    e = np.asarray(pose_est, float).reshape(-1, np.shape(pose_est)[-1])
    return np.abs(wrap_angle(t[:, 2] - e[:, 2]))


def landmark_rmse_per_step(landmarks_true, landmarks_est) -> np.ndarray:
    """Per-step landmark RMSE over the landmarks estimated and matched at that step.

    Args:
        landmarks_true: ``(m, 2)`` true position behind each estimate slot (NaN: unmatched),
            or ``(T, m, 2)`` when the matching changes over time.
        landmarks_est: ``(T, m, 2)`` estimates, NaN where the slot is not in the state yet.

    Returns:
        ``(T,)``; NaN at steps with no matched landmark.
    """
    est = np.asarray(landmarks_est, float)
    true = np.broadcast_to(np.asarray(landmarks_true, float), est.shape)
    sq = np.sum((true - est) ** 2, axis=-1)
    valid = np.isfinite(sq)
    n = valid.sum(axis=-1)
    total = np.where(valid, sq, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(total / np.maximum(n, 1)), np.nan)


def _mean_or_nan(values: np.ndarray | Sequence[float]) -> float:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def trajectory_rmse(pose_true, pose_est, landmarks_true=None, landmarks_est=None) -> dict[str, float]:
    """Eq. 4.21: the per-step errors averaged over the ``N`` steps of one trajectory.

    Returns:
        ``{"rmse_position", "rmse_orientation", "rmse_landmarks", "steps"}``
        (``rmse_landmarks`` only when landmarks are given).
    """
    out = {"rmse_position": float(np.mean(position_errors(pose_true, pose_est))),
           "rmse_orientation": float(np.mean(orientation_errors(pose_true, pose_est))),
           "steps": int(np.asarray(pose_true).reshape(-1, np.shape(pose_true)[-1]).shape[0])}
    if landmarks_est is not None:
        out["rmse_landmarks"] = _mean_or_nan(landmark_rmse_per_step(landmarks_true, landmarks_est))
    return out


def average_metrics(results: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Mean of each key over trajectories (or episodes); NaN entries are left out of a key's mean."""
    results = list(results)
    keys = sorted({k for r in results for k in r})
    return {k: _mean_or_nan([r[k] for r in results if k in r]) for k in keys}


def coverage(discovered, n_landmarks: int) -> float:
    """Percentage of the arena's ``n_landmarks`` discovered.

    Args:
        discovered: the ids (``0 .. n_landmarks - 1``) of the discovered landmarks (duplicates
            and out-of-range ids are ignored), or their count as an int.
    """
    if n_landmarks <= 0:
        raise ValueError("n_landmarks must be > 0")
    if isinstance(discovered, (int, np.integer)):
        count = int(discovered)
        if not 0 <= count <= n_landmarks:
            raise ValueError(f"discovered count {count} outside [0, {n_landmarks}]")
    else:
        ids = np.unique(np.asarray(list(discovered), dtype=np.int64))
        count = int(np.sum((ids >= 0) & (ids < n_landmarks)))
    return 100.0 * count / n_landmarks


def collision_free_trajectories(collided: Sequence) -> int:
    """Number of trajectories without a collision.

    Args:
        collided: one entry per trajectory: a bool, or the per-tick collision flags.
    """
    return int(sum(not bool(np.any(c)) for c in collided))


def trace_metrics(trace: Mapping[str, np.ndarray], trajectory_length: int | None = None) -> dict:
    """RMSE metrics of a recorded run (a trace dict, see ``trajslam_bench.estimation.trace``).

    Args:
        trace: needs ``x_true``, ``x_est`` and ``landmarks_true``.
        trajectory_length: ticks per trajectory; the run is cut into consecutive trajectories
            of that length (the last may be shorter). ``None``: one trajectory.

    Returns:
        ``{"trajectories": [per-trajectory dicts], **average over trajectories}``.
    """
    x_true = np.asarray(trace["x_true"], float)
    x_est = np.asarray(trace["x_est"], float)
    T = x_est.shape[0]
    lm_est = x_est[:, 3:].reshape(T, -1, 2)
    lm_true = np.asarray(trace["landmarks_true"], float).reshape(-1, 2)
    step = T if trajectory_length is None else int(trajectory_length)
    if step <= 0:
        raise ValueError("trajectory_length must be > 0")
    per = [trajectory_rmse(x_true[s:s + step], x_est[s:s + step, :3], lm_true, lm_est[s:s + step])
           for s in range(0, T, step)]
    out: dict = average_metrics(per)
    out["steps"] = T
    out["trajectories"] = per
    return out
