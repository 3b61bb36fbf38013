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

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry import wrap_angle


__all__ = ["CHI2_2DOF_95", "CHI2_2DOF_99", "CHI2_2DOF_9999", "Association", "mahalanobis_to_landmarks",
           "mahalanobis_linearized", "nearest_within_gate"]

#: chi-square quantiles for 2 degrees of freedom
CHI2_2DOF_95 = 5.991464547107979
CHI2_2DOF_99 = 9.21034037197618
CHI2_2DOF_9999 = 18.420680743952367

_TINY = np.finfo(float).tiny
_PI = np.array(np.pi)
_TWO_PI = np.array(2.0 * np.pi)
# rows: P_r,l entries (x, y, theta) x (l_x, l_y), then P_ll; columns: delta, -beta, C_xt, -C_yt,
# tau (twice: S00 and S11 each add their own constants)
_C_MAP = np.zeros((10, 6))
_C_MAP[[0, 3], 0] = -1.0, 1.0
_C_MAP[[6, 9], 0] = 0.5, -0.5
_C_MAP[[1, 2], 1] = 1.0, 1.0
_C_MAP[[7, 8], 1] = -0.5, -0.5
_C_MAP[4, 2] = -1.0
_C_MAP[5, 3] = 1.0
_C_MAP[[0, 3], 4:] = -1.0
_C_MAP[[6, 9], 4:] = 0.5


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
        landmark_id: the caller's id of the observed landmark (-1: none given).
    """

    slot: int
    kind: str
    d2: float
    trace_K: float = 0.0
    nis: float = float("nan")
    landmark_id: int = -1


def mahalanobis_to_landmarks(pose: np.ndarray, landmarks: np.ndarray, P: np.ndarray, R: np.ndarray,
                             z: np.ndarray | Sequence[float]) -> np.ndarray:
    """Squared Mahalanobis distances of an observation to every landmark in the state.

    Vectorised over the ``m`` landmarks (O(m) work): for each landmark ``j`` the innovation
    covariance ``S_j = H_j P H_j^T + R`` is formed from the robot block, the robot-landmark
    cross block and the landmark block of ``P`` only, because ``H_j`` has non-zero columns only
    there. The robot and landmark blocks enter through their symmetric parts; the cross block
    is read from the robot rows ``P[:3]``.

    Args:
        pose: robot pose ``(3,)``.
        landmarks: ``(m, 2)`` landmark estimates.
        P: full covariance, at least ``(3 + 2m) x (3 + 2m)``.
        R: ``(2, 2)`` observation noise.
        z: ``(2,)`` observation ``(range, bearing)`` (any sequence of two numbers).

    Returns:
        ``(m,)`` array of ``d^2``; ``inf`` where ``S_j`` is not positive definite.
    """
    m = landmarks.shape[0]
    if m == 0:
        return np.empty(0)
    # At these sizes numpy's per-call overhead, not arithmetic, is the cost, so the closed form
    # below is arranged to need few (and mostly array-array) ufunc calls. With the landmark
    # offset d = l - p = r n (n the unit vector), u = p_xy - l and the covariance C of
    # (u, theta), H_j = [[-n^T, 0, n^T], [t^T / r, -1, -t^T / r]] (thesis eq. 2.27, t = (s, -c))
    # gives S00 = n'Cn, S01 = n'Ct / r + n.C_ut, S11 = t'Ct / q + 2 t.C_ut / r + P_tt (plus R).
    # With C_uu = [[tau + delta, beta], [beta, tau - delta]], n'Cn = tau + Re((delta - i beta) n^2)
    # and t'Ct = tau - Re(...), so one complex product by n^2 and one by n give all the rotated
    # terms.
    lm = np.ascontiguousarray(landmarks, dtype=float)
    d = lm.view(np.complex128)[:, 0] - complex(pose[0], pose[1])
    dx, dy = d.real, d.imag
    q = dx * dx
    q += dy * dy
    if not q.min() >= _TINY:
        # a landmark (numerically) at the robot: n is undefined there
        return _mahalanobis_batched(pose, landmarks, P, R, z)
    r = np.sqrt(q)
    unit = d / r
    # per landmark [P_r,l (3x2) | P_ll (2x2)] in one gather, mapped linearly onto the terms of C
    rows, cols = _gather_index(m)
    V = P[rows, cols] @ _C_MAP
    (pxx, pxy, pxt), (pyx, pyy, pyt), (ptx, pty, ptt) = P[:3, :3].tolist()
    (r00, r01), (r10, r11) = np.asarray(R, dtype=float).tolist()
    tau = 0.5 * (pxx + pyy)
    V += np.array([0.5 * (pxx - pyy), -0.5 * (pxy + pyx), 0.5 * (pxt + ptx), -0.5 * (pyt + pty),
                   tau + r00, tau])
    Vc = V[:, :4].view(np.complex128)
    w = Vc[:, 0] * (unit * unit)  # E - iF
    h = Vc[:, 1] * unit  # n.C_ut - i t.C_ut
    E = w.real
    S00 = V[:, 4] + E
    S11 = V[:, 5] - E
    S11 /= q
    g = h.imag / r
    S11 -= g
    S11 -= g
    S11 += ptt + r11
    S01 = w.imag / r
    np.subtract(h.real, S01, out=S01)
    S01 += 0.5 * (r01 + r10)
    y0 = float(z[0]) - r
    y1 = np.arctan2(dy, dx)
    y1 -= float(pose[2])
    np.subtract(float(z[1]), y1, out=y1)
    y1 += _PI
    y1 %= _TWO_PI
    y1 -= _PI
    det = S00 * S11
    det -= S01 * S01
    # d^2 = y^T adj(S) y / det
    w = S01 * y1
    num = S11 * y0
    num -= w
    num -= w
    num *= y0
    w = S00 * y1
    w *= y1
    num += w
    if det.min() > 0.0 and S00.min() > 0.0:
        num /= det
        return num
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = num / det
    return np.where((det > 0.0) & (S00 > 0.0), d2, np.inf)


_GATHER_ROWS = np.empty((0, 10), dtype=np.intp)
_GATHER_COLS = np.empty((0, 10), dtype=np.intp)


def _gather_index(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of ``[P_r,l_j | P_l_j,l_j]`` (10 entries) for landmarks ``j < m``;
    those of fewer landmarks are the leading rows, so one table serves every map size."""
    global _GATHER_ROWS, _GATHER_COLS
    if _GATHER_ROWS.shape[0] < m:
        cap = max(m, 2 * _GATHER_ROWS.shape[0], 64)
        i = 3 + 2 * np.arange(cap)[:, None]
        _GATHER_ROWS = np.concatenate([np.broadcast_to([[0, 0, 1, 1, 2, 2]], (cap, 6)), i + [[0, 0, 1, 1]]], axis=1)
        _GATHER_COLS = np.concatenate([i + [[0, 1, 0, 1, 0, 1]], i + [[0, 1, 0, 1]]], axis=1)
    return _GATHER_ROWS[:m], _GATHER_COLS[:m]


def mahalanobis_linearized(pose: np.ndarray, landmarks: np.ndarray, P: np.ndarray, R: np.ndarray, z,
                           lin_position: np.ndarray, lin_landmarks: np.ndarray) -> np.ndarray:
    """:func:`mahalanobis_to_landmarks` with the Jacobians ``H_j`` evaluated at other points.

    The innovation ``z - h(pose, l_j)`` uses the estimates; ``S_j = H_j P H_j^T + R`` uses
    ``H_j`` at the robot position ``lin_position`` ``(2,)`` and the landmark positions
    ``lin_landmarks`` ``(m, 2)`` (the first-estimates Jacobian EKF: the predicted robot
    position and each landmark's first estimate).
    """
    if landmarks.shape[0] == 0:
        return np.empty(0)
    return _mahalanobis_batched(pose, landmarks, P, R, z, lin_position, lin_landmarks)


def _mahalanobis_batched(pose, landmarks, P, R, z, lin_position=None, lin_landmarks=None) -> np.ndarray:
    """:func:`mahalanobis_to_landmarks` as batched ``H P H^T`` products; also defined where a
    landmark coincides with the robot (there ``q`` is floored at the smallest normal float).
    With ``lin_*`` the Jacobians are taken there (:func:`mahalanobis_linearized`)."""
    m = landmarks.shape[0]
    dx = landmarks[:, 0] - pose[0]
    dy = landmarks[:, 1] - pose[1]
    y0, y1 = None, None
    if lin_position is not None:
        r_est = np.sqrt(dx * dx + dy * dy)
        y0 = z[0] - r_est
        y1 = wrap_angle(z[1] - (np.arctan2(dy, dx) - pose[2]))
        lin_landmarks = np.asarray(lin_landmarks, float).reshape(-1, 2)
        dx = lin_landmarks[:, 0] - lin_position[0]
        dy = lin_landmarks[:, 1] - lin_position[1]
    q = dx * dx + dy * dy
    q = np.where(q > 0.0, q, _TINY)
    r = np.sqrt(q)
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
    if y0 is None:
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
    j = int(d2.argmin())
    best = float(d2[j])
    if best < gate:
        return "update", j, best
    if best >= new_landmark:
        return "new", int(d2.size), best
    return "rejected", -1, best
