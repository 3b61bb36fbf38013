"""The estimate of EKF-SLAM: state ``X = [x, y, theta, l1x, l1y, ...]`` and covariance ``P``.

Both live in pre-allocated buffers whose capacity doubles when the map fills them, so adding
a landmark does not copy the whole covariance each time; ``x`` (a column), ``xv`` (flat) and
``P`` are views of their first ``3 + 2n`` entries, and entries beyond are never read.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import EstimationError
from .models import observation_residual

__all__ = ["SlamState", "checked_covariance"]


def checked_covariance(value, shape: tuple[int, int], name: str) -> np.ndarray:
    """``value`` as a finite, symmetric, positive semi-definite float matrix (symmetrised);
    a vector of ``shape[0]`` entries is its diagonal.

    Raises:
        EstimationError: anything else.
    """
    m = np.array(value, dtype=float)
    if m.ndim == 1 and m.shape[0] == shape[0] and shape[0] == shape[1]:
        m = np.diag(m)
    if m.shape != shape:
        raise EstimationError(f"{name} must have shape {shape} (or be its diagonal), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise EstimationError(f"{name} must be finite, got {m}")
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-12):
        raise EstimationError(f"{name} must be symmetric")
    if np.linalg.eigvalsh(0.5 * (m + m.T)).min() < -1e-12:
        raise EstimationError(f"{name} must be positive semi-definite")
    return 0.5 * (m + m.T)


class SlamState:
    """State and covariance of a growing map, in buffers that double when full.

    Attributes:
        x: ``(3 + 2n, 1)`` view of the state (a column, filterpy's convention).
        xv: ``(3 + 2n,)`` view of the same entries.
        P: ``(3 + 2n, 3 + 2n)`` view of the covariance.
        dim: ``3 + 2n``.
        n_landmarks: ``n``.
    """

    def __init__(self, pose: np.ndarray, P0: np.ndarray, capacity: int) -> None:
        self.capacity = max(int(capacity), 1)
        n = 3 + 2 * self.capacity
        self.xbuf = np.zeros((n, 1))
        self.Pbuf = np.zeros((n, n))
        self.dim = 3
        self.xbuf[:3, 0] = pose
        self.Pbuf[:3, :3] = P0
        self.bind()

    def bind(self) -> None:
        """Point the views at the buffers' first :attr:`dim` entries."""
        n = self.dim
        self.n_landmarks = (n - 3) // 2
        self.xv = self.xbuf[:n, 0]
        self.x = self.xbuf[:n]
        self.P = self.Pbuf[:n, :n]

    def __getstate__(self) -> dict:
        # pickle and deepcopy would turn the views into independent arrays: re-bound instead
        state = self.__dict__.copy()
        for view in ("x", "P", "xv"):
            state.pop(view, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.bind()

    def ensure_capacity(self, n_landmarks: int) -> None:
        """Room for ``n_landmarks`` (the estimate is kept)."""
        if n_landmarks <= self.capacity:
            return
        cap = max(2 * self.capacity, n_landmarks)
        n_old, n_new = 3 + 2 * self.capacity, 3 + 2 * cap
        xbuf = np.zeros((n_new, 1))
        Pbuf = np.zeros((n_new, n_new))
        xbuf[:n_old] = self.xbuf
        Pbuf[:n_old, :n_old] = self.Pbuf
        self.xbuf, self.Pbuf, self.capacity = xbuf, Pbuf, cap
        self.bind()

    @classmethod
    def at_pose(cls, x0, P0, capacity: int) -> SlamState:
        """The estimate of an empty map at pose ``x0`` (its heading wrapped) with pose
        covariance ``P0`` (``None``: zeros), validated."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (3,) or not np.all(np.isfinite(x0)):
            raise EstimationError(f"x0 must be a finite (3,) pose, got {x0}")
        P0 = np.zeros((3, 3)) if P0 is None else checked_covariance(P0, (3, 3), "P0")
        pose = x0.copy()
        pose[2] = float(observation_residual((0.0, x0[2]), (0.0, 0.0))[1])
        return cls(pose, P0, capacity)

    def replace(self, x, P) -> None:
        """Replace the estimate by ``x`` ``(3 + 2n,)`` and ``P``; validates shape, symmetry,
        PSD. The buffers beyond are cleared."""
        x = np.asarray(x, dtype=float).reshape(-1)
        n = x.shape[0]
        if n < 3 or (n - 3) % 2:
            raise EstimationError(f"state length must be 3 + 2n, got {n}")
        if not np.all(np.isfinite(x)):
            raise EstimationError("state must be finite")
        P = checked_covariance(P, (n, n), "P")
        self.ensure_capacity((n - 3) // 2)
        self.xbuf[:n, 0] = x
        self.xbuf[n:, 0] = 0.0
        self.Pbuf[:n, :n] = P
        self.Pbuf[n:, :] = 0.0
        self.Pbuf[:, n:] = 0.0
        self.dim = n
        self.bind()

    def store(self, x, P) -> None:
        """Copy a new estimate of the same size (``x`` flat or a column) into the buffers."""
        n = self.dim
        self.xbuf[:n, 0] = np.array(x, dtype=float).reshape(-1)
        self.Pbuf[:n, :n] = np.array(P, dtype=float)
        self.bind()

    def check(self, pd_check: str) -> tuple[float, str | None]:
        """``trace(P)`` and what is wrong with the estimate (``None``: nothing) by the check
        ``pd_check``: ``"diagonal"`` (every variance finite and >= 0, O(n)), ``"cholesky"``
        (``P`` factorises, O(n^3)) or ``"none"``."""
        P, xv = self.P, self.xv
        diag = P.diagonal()
        trace_p = float(diag.sum())
        if pd_check == "none":
            return trace_p, None
        # a finite sum proves every term finite; an overflowing one is decided exactly
        if not (math.isfinite(trace_p) and math.isfinite(float(xv.sum()))) and not (
                np.all(np.isfinite(xv)) and np.all(np.isfinite(diag))):
            return trace_p, "state or covariance is not finite"
        if diag.min() < 0.0:
            return trace_p, f"covariance has a negative variance at index {int(np.argmin(diag))}"
        if pd_check == "cholesky":
            try:
                np.linalg.cholesky(P)
            except np.linalg.LinAlgError:
                return trace_p, "covariance is not positive definite (Cholesky failed)"
        return trace_p, None

    def append_landmark(self, landmark: np.ndarray, cross: np.ndarray, Pll: np.ndarray) -> None:
        """Add a landmark with its ``2 x n`` cross-covariance ``cross`` and ``2 x 2`` covariance
        ``Pll`` (symmetrised here)."""
        n = self.dim
        self.ensure_capacity(self.n_landmarks + 1)
        self.xbuf[n:n + 2, 0] = landmark
        self.Pbuf[n:n + 2, :n] = cross
        self.Pbuf[:n, n:n + 2] = cross.T
        self.Pbuf[n:n + 2, n:n + 2] = 0.5 * (Pll + Pll.T)
        self.dim = n + 2
        self.bind()
