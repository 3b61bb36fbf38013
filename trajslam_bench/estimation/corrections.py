"""The filter's fast arithmetic, behind one interface with the textbook reference.

A :class:`Correction` is one version of the per-tick steps of :class:`~.EKFSLAM` that
depend on how they are computed: the prediction's covariance propagation, the Mahalanobis
distances of an observation to every landmark, the correction by one observation, and the
initialisation of a new landmark. The front end does everything else (inputs, noise, the
association decision, bookkeeping) the same way for every version. Three exist, chosen by
name (:func:`make_correction`):

* ``"numba"``: the sparse update and the distances as compiled scalar kernels
  (:mod:`.kernels`), the default when numba is importable;
* ``"numpy"``: the same sparse equations in numpy, with the first-estimates Jacobians as an
  option (``linearization="fej"``);
* ``"filterpy"``: the textbook dense EKF on filterpy (:mod:`.textbook`), the cross-check.

They agree to round-off, not bit for bit. The sparse equations (the textbook ones restricted
to the entries that are not zero; :mod:`.textbook` derives them)::

    predict   P_rr' = G P_rr G^T + N        P_rm' = G P_rm        (N: noise in pose space)
    correct   PHt = P[:, idx] Hs^T          S = Hs PHt[idx] + R    K = PHt S^-1
              x += K y                      P -= W W^T,  W = PHt L^-T,  S = L L^T
    new       P_ll = J_r P_rr J_r^T + J_z R J_z^T                  P_l* = J_r P_r*

with ``idx`` the robot's three and the landmark's two columns: O(n) for a predict, O(n^2)
for an update instead of the O(n^3) of dense products. Writing the downdate as ``W W^T``
keeps ``P`` bit-for-bit symmetric (each entry is the same two products in the same order as
its mirror), so no symmetrisation pass is needed.

First estimates (``linearization="fej"``, Huang, Mourikis and Roumeliotis 2008): every
Jacobian (motion, observation, initialisation) is evaluated at each landmark's first
estimate and at the robot's predicted (not corrected) positions, which keeps the filter from
gaining information along the unobservable directions (global translation and rotation);
the innovations still use the current estimate.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Protocol

import numpy as np

from .association import mahalanobis_linearized, mahalanobis_to_landmarks
from .errors import EstimationError, coincident, not_positive_definite
from .invariant import reframe
from .models import (inverse_observation, inverse_observation_jacobians, motion_step, observation_jacobians,
                     observation_model, observation_residual)
from .state import SlamState

__all__ = ["Correction", "NumpyCorrection", "NumbaCorrection", "InvariantNumpyCorrection",
           "InvariantNumbaCorrection", "make_correction", "innovation", "load_kernels",
           "CORRECTIONS"]

#: the names :func:`make_correction` takes
CORRECTIONS = ("numba", "numpy", "filterpy")
_TWO_PI = 2.0 * math.pi
_kernels = None


def load_kernels() -> ModuleType:
    """:mod:`.kernels`, imported on first use: importing numba and loading the compiled
    kernels takes about 0.4 s (a few seconds the first time, when they are compiled), which
    a program that never builds a filter should not pay."""
    global _kernels
    if _kernels is None:
        from . import kernels
        _kernels = kernels
    return _kernels


class Correction(Protocol):
    """One version of the filter's arithmetic (see the module docstring).

    Attributes:
        name: ``"numba"``, ``"numpy"`` or ``"filterpy"``.
        linearization: ``"standard"`` or ``"fej"``.
        K, S, SI, y: gain, innovation covariance, its inverse and the innovation of the
            last update.
    """

    name: str
    linearization: str
    K: np.ndarray
    S: np.ndarray
    SI: np.ndarray
    y: np.ndarray

    def rebase(self, state: SlamState) -> None:
        """The estimate was replaced: it becomes the linearisation point of everything."""

    def predict(self, state: SlamState, u: np.ndarray, dt: float, q: np.ndarray, cx: np.ndarray,
                motion: str) -> None:
        """Predict over ``dt`` with the corrected odometry ``u``, the interval's odometry noise
        ``q`` (2x2) and pose noise ``cx`` (3x3), by the unicycle ``motion``."""

    def distances(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> np.ndarray:
        """Squared Mahalanobis distances of ``z`` to every landmark (``inf`` where ``S`` is
        not positive definite)."""

    def update(self, state: SlamState, R: np.ndarray, slot: int, z: tuple[float, float]) -> tuple[float, float]:
        """Correct the estimate in place by ``z`` of landmark ``slot``: ``(trace K, NIS)``.

        Raises:
            EstimationError: the landmark estimate coincides with the robot position.
            NotPositiveDefiniteError: ``S`` is not positive definite (nothing was changed).
        """

    def add_landmark(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> None:
        """Append the landmark seen at ``z`` from the current pose, with its covariance."""

    def jacobians(self, state: SlamState, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """``H_r`` (2x3) and ``H_l`` (2x2) of landmark ``slot`` where this version linearises."""


class NumpyCorrection:
    """The sparse equations in numpy; ``linearization="fej"``: the first-estimates Jacobians.

    Attributes:
        fej_position: the robot position predicted for the current time (FEJ).
        fej_landmarks: each landmark's position when it was added (FEJ).
    """

    name = "numpy"

    def __init__(self, linearization: str = "standard") -> None:
        self.linearization = linearization
        self.K = np.zeros((3, 2))
        self.S = self.SI = np.zeros((2, 2))
        self.y = np.zeros(2)
        self.fej_position = np.zeros(2)
        self.fej_landmarks: list[tuple[float, float]] = []
        self._idx = np.array([0, 1, 2, 3, 4])
        self._downdate = np.empty(0)

    def rebase(self, state: SlamState) -> None:
        x = state.xv
        self.fej_position = x[:2].copy()
        self.fej_landmarks = [(lx, ly) for lx, ly in x[3:].reshape(-1, 2).tolist()]

    def predict(self, state: SlamState, u: np.ndarray, dt: float, q: np.ndarray, cx: np.ndarray,
                motion: str) -> None:
        new_pose, G, V = motion_step(state.xv[:3], u, dt, motion)
        if self.linearization == "fej":
            # d pose' / d theta from the predicted positions of both ends (Huang et al. 2008)
            G = G.copy()
            G[0, 2] = -(new_pose[1] - self.fej_position[1])
            G[1, 2] = new_pose[0] - self.fej_position[0]
            self.fej_position = new_pose[:2].copy()
        # the map block does not change (landmarks are static): O(n)
        P = state.P
        Prr = G @ P[:3, :3] @ G.T
        Prr += V @ q @ V.T + cx
        P[:3, :3] = 0.5 * (Prr + Prr.T)
        if state.dim > 3:
            P[:3, 3:] = G @ P[:3, 3:]
            P[3:, :3] = P[:3, 3:].T
        state.xv[:3] = new_pose

    def distances(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> np.ndarray:
        x = state.xv
        if self.linearization == "fej":
            return mahalanobis_linearized(x[:3], x[3:].reshape(-1, 2), state.P, R, z, self.fej_position,
                                          np.array(self.fej_landmarks).reshape(-1, 2))
        return mahalanobis_to_landmarks(x[:3], x[3:].reshape(-1, 2), state.P, R, z)

    def add_landmark(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> None:
        Jr = None
        if self.linearization == "fej":
            # d landmark / d theta at the same points as the landmark's later measurement
            # Jacobians: the robot's predicted position and this first estimate
            landmark = inverse_observation(state.xv[:3], z)
            Jr = inverse_observation_jacobians(state.xv[:3], z)[0].copy()
            Jr[0, 2] = -(landmark[1] - self.fej_position[1])
            Jr[1, 2] = landmark[0] - self.fej_position[0]
        sparse_add_landmark(state, R, z, Jr)
        n = state.dim
        self.fej_landmarks.append((float(state.xbuf[n - 2, 0]), float(state.xbuf[n - 1, 0])))

    def jacobians(self, state: SlamState, slot: int) -> tuple[np.ndarray, np.ndarray]:
        i = 3 + 2 * slot
        pose: np.ndarray | tuple[float, float, float]
        lm: np.ndarray | tuple[float, float]
        if self.linearization == "fej":
            pose = (self.fej_position[0], self.fej_position[1], 0.0)
            lm = self.fej_landmarks[slot]
        else:
            pose, lm = state.xv[:3], state.xv[i:i + 2]
        if (lm[0] - pose[0]) ** 2 + (lm[1] - pose[1]) ** 2 <= 1e-18:
            raise coincident(slot, "linearization point")
        return observation_jacobians(pose, lm)

    def update(self, state: SlamState, R: np.ndarray, slot: int, z: tuple[float, float]) -> tuple[float, float]:
        xv, P = state.xv, state.P
        i = 3 + 2 * slot
        # scalar maths: at these sizes numpy's per-call overhead would dominate the update
        x, y, th = xv[:3].tolist()
        lx, ly = xv[i:i + 2].tolist()
        dx, dy = lx - x, ly - y
        q = dx * dx + dy * dy
        if q <= 1e-18:
            raise coincident(slot)
        r = math.sqrt(q)
        if self.linearization == "fej":
            (hx, hy), (hlx, hly) = self.fej_position.tolist(), self.fej_landmarks[slot]
            hdx, hdy = hlx - hx, hly - hy
            hq = hdx * hdx + hdy * hdy
            if hq <= 1e-18:
                raise coincident(slot, "linearization point")
            hr = math.sqrt(hq)
        else:
            hdx, hdy, hq, hr = dx, dy, q, r
        Hs = np.array([[-hdx / hr, -hdy / hr, 0.0, hdx / hr, hdy / hr],
                       [hdy / hq, -hdx / hq, -1.0, -hdy / hq, hdx / hq]])
        idx = self._idx
        idx[3] = i
        idx[4] = i + 1
        PHt = P[:, idx] @ Hs.T
        (s00, s01), (s10, s11) = (Hs @ PHt[idx]).tolist()
        (r00, r01), (r10, r11) = R.tolist()
        s00 += r00
        s01 += r01
        s10 += r10
        s11 += r11
        a, b, d = s00, 0.5 * (s01 + s10), s11
        det = a * d - b * b
        if not (a > 0.0 and det > 0.0 and math.isfinite(det)):
            raise not_positive_definite(slot, [[s00, s01], [s10, s11]])
        # S = L L^T with L lower triangular; W = PHt L^-T so that W W^T = PHt S^-1 PHt^T.
        # K = PHt S^-1 and W come from one product (one BLAS call instead of two).
        l11 = math.sqrt(a)
        l21 = b / l11
        l22 = math.sqrt(det / a)
        si00, si01, si11 = d / det, -b / det, a / det
        KW = PHt @ np.array([[si00, si01, 1.0 / l11, -l21 / (l11 * l22)], [si01, si11, 0.0, 1.0 / l22]])
        K, W = KW[:, :2], KW[:, 2:]
        y0 = z[0] - r
        y1 = (z[1] - (math.atan2(dy, dx) - th) + math.pi) % _TWO_PI - math.pi
        innov = np.array([y0, y1])
        xv += K @ innov
        xv[2] = (float(xv[2]) + math.pi) % _TWO_PI - math.pi
        # W @ W.T would make numpy call syrk (several times slower than gemm for a rank-2
        # product here); a copy keeps it on gemm, whose k=2 dot products are mirror-exact.
        # The product goes to a kept buffer: a fresh n x n temporary of a large map is a new
        # mapping whose page faults cost more than the product.
        n = state.dim
        if self._downdate.size < n * n:
            self._downdate = np.empty(max(n * n, 2 * self._downdate.size))
        WWt = self._downdate[:n * n].reshape(n, n)
        np.matmul(W, W.copy().T, out=WWt)
        P -= WWt
        self.K, self.S, self.y = K, np.array([[a, b], [b, d]]), innov
        self.SI = np.array([[si00, si01], [si01, si11]])
        return float(K[0, 0] + K[1, 1]), (d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det


class NumbaCorrection(NumpyCorrection):
    """The sparse update and the distances as compiled kernels (:mod:`.kernels`); the
    standard linearisation only. The rest is :class:`NumpyCorrection`'s."""

    name = "numba"

    def __init__(self) -> None:
        super().__init__("standard")
        self._kernels = load_kernels()
        self._info = np.empty(self._kernels.UPDATE_INFO_SIZE)

    def __reduce__(self):
        # the kernels module does not pickle; a process without numba continues on numpy
        return _restore_numba, (self.K, self.S, self.SI, self.y)

    def distances(self, state: SlamState, R: np.ndarray, z: tuple[float, float]) -> np.ndarray:
        return self._kernels.mahalanobis_state(state.xv, state.P, R, z[0], z[1])

    def update(self, state: SlamState, R: np.ndarray, slot: int, z: tuple[float, float]) -> tuple[float, float]:
        kernels, info = self._kernels, self._info
        out = kernels.sparse_update(state.xv, state.P, R, slot, z[0], z[1], info)
        status, s00, s01, s10, s11, trace_k, nis = info.tolist()
        if status == kernels.UPDATE_COINCIDENT:
            raise coincident(slot)
        if status == kernels.UPDATE_NOT_PD:
            raise not_positive_definite(slot, [[s00, s01], [s10, s11]])
        n = state.dim
        self.K, self.S, self.SI, self.y = out[:n], out[n:n + 2], out[n + 2:n + 4], out[n + 4]
        return trace_k, nis


class _Reframed:
    """The invariant EKF's error coordinates on top of a version: its standard correction,
    then the covariance re-framed at the new estimate (:func:`.invariant.reframe`, compiled
    where the version has the kernels)."""

    def update(self, state: SlamState, R: np.ndarray, slot: int, z: tuple[float, float]) -> tuple[float, float]:
        before = state.xv.copy()
        result = super().update(state, R, slot, z)  # type: ignore[misc]
        reframe(state, before, getattr(self, "_kernels", None))
        return result


class InvariantNumpyCorrection(_Reframed, NumpyCorrection):
    """:class:`NumpyCorrection` in the invariant EKF's error coordinates."""

    def __init__(self) -> None:
        super().__init__("invariant")  # the standard Jacobians everywhere: only "fej" differs


class InvariantNumbaCorrection(_Reframed, NumbaCorrection):
    """:class:`NumbaCorrection` in the invariant EKF's error coordinates."""

    def __init__(self) -> None:
        super().__init__()
        self.linearization = "invariant"

    def __reduce__(self):
        return _restore_numba, (self.K, self.S, self.SI, self.y, True)


def _restore_numba(K, S, SI, y, invariant: bool = False) -> NumpyCorrection:
    kernels = load_kernels()
    if invariant:
        restored: NumpyCorrection = InvariantNumbaCorrection() if kernels.HAVE_NUMBA else InvariantNumpyCorrection()
    else:
        restored = NumbaCorrection() if kernels.HAVE_NUMBA else NumpyCorrection()
    restored.K, restored.S, restored.SI, restored.y = K, S, SI, y
    return restored


def sparse_add_landmark(state: SlamState, R: np.ndarray, z: tuple[float, float], Jr: np.ndarray | None = None) -> None:
    """Append the landmark seen at ``z``: ``g(pose, z)`` with ``P_ll = J_r P_rr J_r^T + J_z R
    J_z^T`` and ``P_l* = J_r P_r*`` (``Jr``: another ``d g / d pose`` to use)."""
    n = state.dim
    pose = state.xv[:3]
    Jr0, Jz = inverse_observation_jacobians(pose, z)
    Jr = Jr0 if Jr is None else Jr
    landmark = inverse_observation(pose, z)
    cross = Jr @ state.P[:3, :n]
    Pll = Jr @ state.P[:3, :3] @ Jr.T + Jz @ R @ Jz.T
    state.append_landmark(landmark, cross, Pll)


def innovation(correction: Correction, state: SlamState, R: np.ndarray, z: tuple[float, float],
               slot: int) -> tuple[np.ndarray, np.ndarray]:
    """Innovation ``y = z - h(x)`` (bearing wrapped) and its covariance ``S`` of ``z`` against
    landmark ``slot``, with the Jacobians where ``correction`` linearises; nothing changes."""
    i, xv = 3 + 2 * slot, state.xv
    if (xv[i] - xv[0]) ** 2 + (xv[i + 1] - xv[1]) ** 2 <= 1e-18:
        raise coincident(slot)
    z_hat = observation_model(xv[:3], xv[i:i + 2])
    H = np.hstack(correction.jacobians(state, slot))
    idx = np.array([0, 1, 2, i, i + 1])
    S = H @ state.P[np.ix_(idx, idx)] @ H.T + R
    return observation_residual(np.asarray(z, float), z_hat), 0.5 * (S + S.T)


def make_correction(method: str, backend: str, linearization: str) -> Correction:
    """The version of ``method`` (``"fast"`` or ``"filterpy"``) and ``backend`` (``"auto"``,
    ``"numba"``, ``"numpy"``; the fast method's) for ``linearization``.

    Raises:
        EstimationError: an unknown name, a combination that does not exist, or
            ``backend="numba"`` where numba cannot be imported.
    """
    if method not in ("fast", "filterpy"):
        raise EstimationError(f"method must be 'fast' or 'filterpy', got {method!r}")
    if backend not in ("auto", "numba", "numpy"):
        raise EstimationError(f"backend must be one of ('auto', 'numba', 'numpy'), got {backend!r}")
    if method == "filterpy":
        if linearization != "standard":
            raise EstimationError("method='filterpy' implements the standard linearization only")
        # imported here: filterpy brings scipy.stats, slow to import, into every process otherwise
        from .textbook import FilterpyCorrection

        return FilterpyCorrection()
    if linearization == "invariant":
        if backend != "numpy" and load_kernels().HAVE_NUMBA:
            return InvariantNumbaCorrection()
        if backend == "numba":
            raise EstimationError("backend='numba' needs numba, which cannot be imported")
        return InvariantNumpyCorrection()
    if linearization == "fej":
        if backend == "numba":
            raise EstimationError("linearization='fej' runs on the numpy backend")
        return NumpyCorrection("fej")
    if backend != "numpy":
        if load_kernels().HAVE_NUMBA:
            return NumbaCorrection()
        if backend == "numba":
            raise EstimationError("backend='numba' needs numba, which cannot be imported")
    return NumpyCorrection("standard")
