"""Data association: which known landmark, if any, an observation belongs to.

The thesis (eq. 2.21, Algorithm 2) gates the Mahalanobis distance of the innovation. It
writes the distance with ``S`` where ``S^-1`` is meant; here the *squared* distance
``d^2 = y^T S^-1 y`` is compared with a chi-square quantile (2 degrees of freedom: 5.99 at
95 %), the scale on which such a threshold is meaningful.

With a single threshold (the thesis's rule) about 5 % of genuine re-observations fall
outside a 95 % gate and each of them becomes a duplicate landmark. The filter therefore
uses two: below the gate an observation updates its nearest landmark, at or above a second,
wider threshold (99.99 % by default) it creates a landmark, and in between it is rejected as
ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import wrap_angle

__all__ = ["CHI2_2DOF_95", "CHI2_2DOF_99", "CHI2_2DOF_9999", "Association", "mahalanobis_to_landmarks", "nearest_within_gate"]

#: chi-square quantiles for 2 degrees of freedom
CHI2_2DOF_95 = 5.991464547107979
CHI2_2DOF_99 = 9.21034037197618
CHI2_2DOF_9999 = 18.420680743952367


@dataclass(frozen=True)
class Association:
    """Outcome of one observation.

    Attributes:
        slot: landmark index in the state (0-based; the landmark's coordinates sit at
            ``x[3 + 2 slot : 5 + 2 slot]``), or -1 when the observation was rejected.
        kind: ``"update"`` (re-observed landmark, the filter was corrected), ``"new"`` (the
            landmark was added to the state) or ``"rejected"`` (ambiguous, not used).
        d2: squared Mahalanobis distance to the chosen landmark (``inf`` when none is known,
            ``nan`` in known-correspondence mode).
        trace_K: ``np.trace(K)`` of the update's gain (0 for "new" and "rejected").
        nis: normalised innovation squared of the update (``nan`` unless ``"update"``).
    """

    slot: int
    kind: str
    d2: float
    trace_K: float = 0.0
    nis: float = float("nan")


def mahalanobis_to_landmarks(pose: np.ndarray, landmarks: np.ndarray, P: np.ndarray, R: np.ndarray,
                             z: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances of an observation to every landmark in the state.

    Vectorised over the ``m`` landmarks (O(m) work): for each landmark ``j`` the innovation
    covariance ``S_j = H_j P H_j^T + R`` is formed from the robot block, the robot-landmark
    cross block and the landmark block of ``P`` only, because ``H_j`` has non-zero columns only
    there.

    Args:
        pose: robot pose ``(3,)``.
        landmarks: ``(m, 2)`` landmark estimates.
        P: full covariance, at least ``(3 + 2m) x (3 + 2m)``.
        R: ``(2, 2)`` observation noise.
        z: ``(2,)`` observation ``(range, bearing)``.

    Returns:
        ``(m,)`` array of ``d^2``; ``inf`` where ``S_j`` is not positive definite.
    """
    m = landmarks.shape[0]
    if m == 0:
        return np.empty(0)
    dx = landmarks[:, 0] - pose[0]
    dy = landmarks[:, 1] - pose[1]
    q = dx * dx + dy * dy
    q = np.where(q > 0.0, q, np.finfo(float).tiny)
    r = np.sqrt(q)
    # H_r (m,2,3) and H_l (m,2,2), thesis eq. 2.27
    Hr = np.zeros((m, 2, 3))
    Hr[:, 0, 0] = -dx / r
    Hr[:, 0, 1] = -dy / r
    Hr[:, 1, 0] = dy / q
    Hr[:, 1, 1] = -dx / q
    Hr[:, 1, 2] = -1.0
    Hl = np.empty((m, 2, 2))
    Hl[:, 0, 0] = dx / r
    Hl[:, 0, 1] = dy / r
    Hl[:, 1, 0] = -dy / q
    Hl[:, 1, 1] = dx / q
    i0 = 3 + 2 * np.arange(m)
    Prr = P[:3, :3]
    Prl = np.empty((m, 3, 2))
    Prl[:, :, 0] = P[:3, i0].T
    Prl[:, :, 1] = P[:3, i0 + 1].T
    Pll = np.empty((m, 2, 2))
    Pll[:, 0, 0] = P[i0, i0]
    Pll[:, 0, 1] = P[i0, i0 + 1]
    Pll[:, 1, 0] = P[i0 + 1, i0]
    Pll[:, 1, 1] = P[i0 + 1, i0 + 1]
    HrPrl_Hl = Hr @ Prl @ Hl.transpose(0, 2, 1)
    S = (Hr @ Prr @ Hr.transpose(0, 2, 1) + HrPrl_Hl + HrPrl_Hl.transpose(0, 2, 1)
         + Hl @ Pll @ Hl.transpose(0, 2, 1) + R)
    y0 = z[0] - r
    y1 = wrap_angle(z[1] - (np.arctan2(dy, dx) - pose[2]))
    a, b, d = S[:, 0, 0], 0.5 * (S[:, 0, 1] + S[:, 1, 0]), S[:, 1, 1]
    det = a * d - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = (d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det
    return np.where((det > 0.0) & (a > 0.0), d2, np.inf)


def nearest_within_gate(d2: np.ndarray, gate: float, new_landmark: float | None = None) -> tuple[str, int, float]:
    """Nearest-neighbour decision on squared Mahalanobis distances.

    Args:
        d2: distances to the known landmarks (may be empty).
        gate: an observation with ``min d2 < gate`` re-observes that landmark.
        new_landmark: an observation with ``min d2 >= new_landmark`` is a new landmark;
            ``gate <= min d2 < new_landmark`` is ambiguous and rejected. ``None``: same as
            ``gate`` (every observation is used, as in the thesis).

    Returns:
        ``(kind, slot, d2_min)`` with kind ``"update"``, ``"new"`` or ``"rejected"``.
    """
    new_landmark = gate if new_landmark is None else new_landmark
    if d2.size == 0:
        return "new", 0, float("inf")
    j = int(np.argmin(d2))
    best = float(d2[j])
    if best < gate:
        return "update", j, best
    if best >= new_landmark:
        return "new", int(d2.size), best
    return "rejected", -1, best
