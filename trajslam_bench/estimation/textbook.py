"""EKF-SLAM as the textbook writes it: dense matrices, filterpy's predict and update.

This is the reference the fast versions (:mod:`.corrections`) are checked against, written
to be read from top to bottom. The state is ``X = [x, y, theta, l1x, l1y, ..., lnx, lny]``
with covariance ``P`` (thesis eq. 2.10, 2.11); the models and their Jacobians are in
:mod:`.models`. One tick is a prediction with the odometry, then for each observation either
a correction (a known landmark) or the initialisation of a new landmark.

**Predict** over an interval ``dt`` with the corrected odometry ``u = (v, w)`` (thesis eq.
2.15 to 2.19, in the textbook form; the thesis prints ``G^T P G``)::

    pose' = f(pose, u, dt)                        unicycle: Euler, midpoint or exact arc
    F     = [[G, 0], [0, I]]                      G = d f / d pose (3x3)
    N     = V Q V^T + Cx                          V = d f / d u (3x2), Q the odometry noise
    P'    = F P F^T + [[N, 0], [0, 0]]

``Q`` and ``Cx`` are those of the interval (:meth:`~trajslam_bench.noise.FilterNoise.step_noise`):
white noise, so the covariance grows by the same amount whether an interval is predicted in
one step or in several. Landmarks are static: the map block of ``P`` does not change.

**Correct** with an observation ``z = (range, bearing)`` of landmark ``j`` (eq. 2.22 to 2.31,
with ``S^-1``)::

    H = [H_r, 0, ..., H_l, ..., 0]                the Jacobian of h(pose, l_j), 2 x n
    S = H P H^T + R                               the innovation covariance
    K = P H^T S^-1                                the gain
    X' = X + K (z - h(X))                         bearing difference wrapped
    P' = (I - K H) P (I - K H)^T + K R K^T        Joseph form (filterpy's)

**Initialise** a landmark from an observation by the inverse observation model ``g``::

    l   = g(pose, z)                              J_r = d g / d pose, J_z = d g / d z
    X'  = [X, l]
    P'  = Gx P Gx^T + Gz R Gz^T                   Gx = [[I], [J_r, 0]], Gz = [[0], [J_z]]

that is ``P_ll = J_r P_rr J_r^T + J_z R J_z^T`` and ``P_l* = J_r P_r*``. Unlike Algorithm 2
of the thesis, the observation that creates a landmark is not applied again as an update:
the initialisation already is the posterior of that observation, and a second use would
count it twice.

**Associate**: the squared Mahalanobis distance ``d_j^2 = y_j^T S_j^-1 y_j`` of the
observation to every landmark ``j`` (see :mod:`.association` for the gate).

:class:`FilterpyCorrection` runs these steps as the ``method="filterpy"`` version of the
filter.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .errors import coincident, not_positive_definite
from .models import (inverse_observation, inverse_observation_jacobians, motion_model, motion_step,
                     observation_jacobians, observation_model, observation_residual)
from .state import SlamState

__all__ = ["UnicycleEKF", "predict", "observation", "correct", "add_landmark", "mahalanobis", "FilterpyCorrection"]


class UnicycleEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the unicycle as its state transition: :meth:`predict_x`, the
    method filterpy leaves to be overridden for a nonlinear motion, moves the pose entries.

    :meth:`hold` gives it an estimate (of any size); :func:`predict` and :func:`correct` run
    filterpy's equations on it, leaving the posterior in ``x`` (a column) and ``P``.
    """

    def __init__(self) -> None:
        super().__init__(dim_x=3, dim_z=2)
        self.size = 3
        self.dt = 0.0
        self.motion = "euler"

    def hold(self, x: np.ndarray, P: np.ndarray) -> None:
        """Take the estimate ``x`` (flat or a column) and ``P``; filterpy replaces both
        arrays instead of changing them, so they may be views of another estimate."""
        n = P.shape[0]
        self.x, self.P = x.reshape(n, 1), P
        if self.size != n:  # filterpy's identity of the Joseph form, of the state's size
            self._I = np.eye(n)
            self.dim_x = self.size = n

    def predict_x(self, u=0) -> None:
        """The pose after driving ``u`` for :attr:`dt`; the landmarks stay."""
        x = np.array(self.x, dtype=float)
        x[:3, 0] = motion_model(x[:3, 0], u, self.dt, self.motion)
        self.x = x


def predict(kf: UnicycleEKF, u, dt: float, Q: np.ndarray, Cx: np.ndarray, motion: str) -> None:
    """The prediction over ``dt`` with corrected odometry ``u``, the interval's odometry noise
    ``Q`` (2x2) and pose noise ``Cx`` (3x3)."""
    n = kf.x.shape[0]
    _, G, V = motion_step(kf.x[:3, 0], u, dt, motion)
    kf.dt, kf.motion = dt, motion
    kf.F = np.eye(n)
    kf.F[:3, :3] = G
    kf.Q = np.zeros((n, n))
    kf.Q[:3, :3] = V @ Q @ V.T + Cx
    kf.predict(u)


def observation(x: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """The expected observation ``h(X)`` of landmark ``j`` and its Jacobian ``H`` (2 x n).

    Raises:
        EstimationError: the landmark estimate is on the robot (no defined bearing).
    """
    i = 3 + 2 * j
    pose, landmark = x[:3], x[i:i + 2]
    if (landmark[0] - pose[0]) ** 2 + (landmark[1] - pose[1]) ** 2 <= 1e-18:
        raise coincident(j)
    Hr, Hl = observation_jacobians(pose, landmark)
    H = np.zeros((2, x.shape[0]))
    H[:, :3] = Hr
    H[:, i:i + 2] = Hl
    return observation_model(pose, landmark), H


def correct(kf: UnicycleEKF, z, j: int, R: np.ndarray) -> None:
    """The correction by ``z`` of landmark ``j``; filterpy leaves ``K``, ``S``, ``SI``, ``y``.

    Raises:
        EstimationError: the landmark estimate is on the robot.
        NotPositiveDefiniteError: ``S`` is not positive definite (checked before the update).
    """
    z_hat, H = observation(kf.x.reshape(-1), j)
    S = H @ kf.P @ H.T + R
    S = 0.5 * (S + S.T)
    if not (S[0, 0] > 0.0 and np.linalg.det(S) > 0.0):
        raise not_positive_definite(j, S.tolist())
    # both are evaluated at the prior, which is where filterpy evaluates them
    kf.update(np.array(z, dtype=float).reshape(2, 1), lambda _: H, lambda _: z_hat.reshape(2, 1), R=R,
              residual=observation_residual)
    kf.x[2, 0] = (kf.x[2, 0] + math.pi) % (2.0 * math.pi) - math.pi


def add_landmark(x: np.ndarray, P: np.ndarray, z, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The state and covariance with the landmark seen at ``z`` appended."""
    n = x.shape[0]
    Jr, Jz = inverse_observation_jacobians(x[:3], z)
    Gx = np.zeros((n + 2, n))
    Gx[:n] = np.eye(n)
    Gx[n:, :3] = Jr
    Gz = np.zeros((n + 2, 2))
    Gz[n:] = Jz
    return np.concatenate([x, inverse_observation(x[:3], z)]), Gx @ P @ Gx.T + Gz @ R @ Gz.T


def mahalanobis(x: np.ndarray, P: np.ndarray, z, R: np.ndarray) -> np.ndarray:
    """``d_j^2`` of ``z`` to every landmark ``j``; ``inf`` where ``S_j`` is not positive
    definite or the landmark is on the robot."""
    d2 = np.full((x.shape[0] - 3) // 2, np.inf)
    for j in range(d2.size):
        i = 3 + 2 * j
        if (x[i] - x[0]) ** 2 + (x[i + 1] - x[1]) ** 2 <= 1e-18:
            continue
        z_hat, H = observation(x, j)
        S = H @ P @ H.T + R
        S = 0.5 * (S + S.T)
        if S[0, 0] > 0.0 and np.linalg.det(S) > 0.0:
            y = observation_residual(np.asarray(z, dtype=float), z_hat)
            d2[j] = float(y @ np.linalg.solve(S, y))
    return d2


class FilterpyCorrection:
    """The textbook steps above as the filter's ``method="filterpy"`` version
    (:class:`~.corrections.Correction`): O(n^3) per step, the cross-check of the fast ones."""

    name = "filterpy"
    linearization = "standard"

    def __init__(self) -> None:
        self.kf = UnicycleEKF()
        self.K = np.zeros((3, 2))
        self.S = self.SI = np.zeros((2, 2))
        self.y = np.zeros(2)

    def rebase(self, state: SlamState) -> None:
        pass

    def predict(self, state: SlamState, u: np.ndarray, dt: float, q: np.ndarray, cx: np.ndarray,
                motion: str) -> None:
        self.kf.hold(state.xv, state.P)
        predict(self.kf, u, dt, q, cx, motion)
        state.store(self.kf.x, self.kf.P)

    def distances(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> np.ndarray:
        return mahalanobis(state.xv, state.P, z, R)

    def update(self, state: SlamState, R: np.ndarray, slot: int, z: tuple[float, float]) -> tuple[float, float]:
        kf = self.kf
        kf.hold(state.xv, state.P)
        correct(kf, z, slot, R)
        # the Joseph form is symmetric only to round-off
        state.store(kf.x, 0.5 * (kf.P + kf.P.T))
        self.K, self.S, self.SI, self.y = kf.K, kf.S, kf.SI, kf.y
        y = np.asarray(kf.y, dtype=float).reshape(-1)
        return float(kf.K[0, 0] + kf.K[1, 1]), float(y @ kf.SI @ y)

    def add_landmark(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> None:
        n = state.dim
        x, P = add_landmark(state.xv, state.P, z, R)
        state.append_landmark(x[n:], P[n:, :n], P[n:, n:])

    def jacobians(self, state: SlamState, slot: int) -> tuple[np.ndarray, np.ndarray]:
        H = observation(state.xv, slot)[1]
        i = 3 + 2 * slot
        return H[:, :3], H[:, i:i + 2]
