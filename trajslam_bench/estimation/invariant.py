"""The invariant EKF's error coordinates: the one step that differs from the standard EKF.

The standard EKF's error is ``delta = true - estimate``. The invariant EKF of SLAM (Barrau and
Bonnabel 2015) keeps its covariance for another error, the part of ``delta`` a rotation of
the whole frame about the origin does not explain::

    e_theta = delta_theta,   e_r = delta_r - delta_theta J r_hat,   e_l = delta_l - delta_theta J l_hat

for the robot position ``r`` and every landmark ``l`` (``J`` the 90 degree rotation). In these
coordinates the three unobservable directions (global translation, global rotation) are the
same vectors at every estimate, so no Jacobian, wherever it is evaluated, gains information
along them (``H_e N = 0``, ``F_e N = N``): the filter cannot become overconfident in heading
the way the standard EKF does, and it needs no first estimates. With ``delta = T(x_hat) e``:

* the **prediction** in ``e`` is the standard one in ``delta`` (for any motion of the form
  ``r' = r + R(theta) d(u)``, ``T(x') T(x)^-1`` is exactly the motion Jacobian);
* the **correction** too, at the estimate before it, with the same gain and state change;
* but the corrected covariance belongs to ``e``, so in ``delta`` it is re-expressed at the
  new estimate: ``P <- M P M^T`` with ``M = T(x_new) T(x_old)^-1 = I + u e_theta^T``, ``u``
  holding ``J (p_new - p_old)`` for every position. That is :func:`reframe`.

The state is corrected additively (a first-order retraction), so only the covariance's frame
differs from the standard EKF: ``linearization="invariant"`` of :class:`~.EKFSLAM`, whose
versions (:func:`.corrections.make_correction`) call :func:`reframe` after each correction.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from .state import SlamState

__all__ = ["reframe"]


def reframe(state: SlamState, before: np.ndarray, kernels: ModuleType | None = None) -> None:
    """Re-express ``state.P`` at the current estimate after a correction moved it from
    ``before`` (the state vector before the correction): ``P <- M P M^T``, ``M = I + u
    e_theta^T``, in O(n^2).

    ``M P M^T = P + u a^T + a u^T + c u u^T`` with ``a = P[:, theta]`` and ``c = P[theta,
    theta]``, written as ``P + u b^T + b u^T`` with ``b = a + c u / 2``. ``kernels``: the
    compiled kernels (:mod:`.kernels`), whose loop does the same.
    """
    if kernels is not None:
        kernels.reframe(state.xv, before, state.P)
        return
    x = state.xv
    n = state.dim
    moved = x[:n] - before[:n]
    u = np.zeros(n)
    u[0], u[1] = -moved[1], moved[0]  # J (dx, dy) = (-dy, dx) for the robot position ...
    u[3::2], u[4::2] = -moved[4::2], moved[3::2]  # ... and for every landmark
    P = state.P
    b = P[:, 2] + 0.5 * P[2, 2] * u
    # S + S^T keeps P bit-for-bit symmetric
    cross = np.outer(u, b)
    cross += cross.T
    P += cross
