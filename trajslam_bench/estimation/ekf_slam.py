"""EKF-SLAM on filterpy: unicycle predict, range-bearing correct, Mahalanobis association.

State ``X = [x, y, theta, l1x, l1y, ..., lnx, lny]`` and covariance ``P`` (thesis eq. 2.10,
2.11). One control tick is :meth:`EKFSLAM.predict` with the tick's odometry, then
:meth:`EKFSLAM.observe` for each observation in order, then :meth:`EKFSLAM.end_tick`;
:meth:`EKFSLAM.step` does the three.

Predict (textbook form of thesis eq. 2.15 to 2.19; the thesis prints ``G^T P G``)::

    pose'  = f(pose, u)                                   unicycle, heading of the tick start
    P_rr'  = G P_rr G^T + V Q V^T + Cx                    G = df/dpose, V = df/du
    P_rm'  = G P_rm                                       robot-map cross covariance

``Q`` is the odometry noise on ``(v, w)``, mapped into pose space by the control Jacobian
``V``; ``Cx`` is the thesis's additive state noise, added every predict (eq. 2.16). Either can
be zero. The map block ``P_mm`` does not change (landmarks are static), so predict is O(n).

Correct (eq. 2.22 to 2.31, with ``S^-1``): the observation Jacobian is non-zero only in the
robot columns and the observed landmark's two columns, so with ``idx`` those five columns::

    PHt = P[:, idx] @ Hs^T          (n x 2)
    S   = Hs @ PHt[idx] + R         (2 x 2)
    K   = PHt S^-1
    x  += K y                       y = z - h(x), bearing wrapped
    P  -= W W^T                     W = PHt L^-T, S = L L^T  (= K PHt^T = K H P)

which is O(n^2) per observation instead of the O(n^3) of dense products. Writing the
downdate as ``W W^T`` keeps ``P`` bit-for-bit symmetric (each entry is the same two products
in the same order as its mirror), so no O(n^2) symmetrisation pass is needed. filterpy's
own ``predict``/``update`` (Joseph form) are available with ``method="filterpy"`` and give the
same posterior to round-off; that is the cross-check of the fast path.

The fast path has two backends for its per-observation work (the Mahalanobis distances of
the association and the update above): numba-compiled scalar kernels
(:mod:`.kernels`, the default when numba is importable) and the numpy code, which is the
fallback and the reference. They agree to round-off, not bit for bit.

A new landmark is initialised from the observation by the inverse observation model ``g``
with ``P_ll = J_r P_rr J_r^T + J_z R J_z^T`` and ``P_l* = J_r P_r*``. Unlike Algorithm 2 of
the thesis, the observation that creates a landmark is not applied again as an update: the
initialisation already is the posterior of that observation, and a second use would count
it twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from ..noise import NoiseProfile, get_profile
from .association import CHI2_2DOF_95, CHI2_2DOF_9999, Association, mahalanobis_to_landmarks, nearest_within_gate
from .models import (inverse_observation, inverse_observation_jacobians, motion_jacobians, motion_model,
                     observation_jacobians, observation_model, observation_residual)

__all__ = ["EKFSLAM", "EstimationError", "NotPositiveDefiniteError", "TickSummary"]

_TWO_PI = 2.0 * math.pi
_BACKENDS = ("auto", "numba", "numpy")
_kernels = None


def _load_kernels():
    """:mod:`.kernels`, imported on first use: importing numba and loading the compiled
    kernels takes about 0.4 s (a few seconds the first time, when they are compiled), which
    a program that never builds a filter should not pay."""
    global _kernels
    if _kernels is None:
        from . import kernels
        _kernels = kernels
    return _kernels


class EstimationError(ValueError):
    """Invalid input to the filter, or a filter that can no longer give a valid estimate."""


class NotPositiveDefiniteError(EstimationError):
    """The covariance (or an innovation covariance) stopped being positive definite."""


@dataclass(frozen=True)
class TickSummary:
    """What one control tick did to the filter.

    Attributes:
        associations: one :class:`Association` per observation, in application order.
        trace_K: sum of ``np.trace(K)`` over the tick's updates (``R_c1 = -sum trace_K``).
        trace_P: ``trace(P)`` after the tick (``R_c2 = -sum trace_P``).
        n_landmarks: landmarks in the state after the tick.
    """

    associations: tuple[Association, ...]
    trace_K: float
    trace_P: float
    n_landmarks: int

    @property
    def n_updates(self) -> int:
        return sum(a.kind == "update" for a in self.associations)

    @property
    def n_new(self) -> int:
        return sum(a.kind == "new" for a in self.associations)


def _as_matrix(value, shape: tuple[int, int], name: str) -> np.ndarray:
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


class EKFSLAM(ExtendedKalmanFilter):
    """EKF-SLAM with a growing landmark map, on top of filterpy's ``ExtendedKalmanFilter``.

    ``x`` (column, filterpy's convention) and ``P`` are views of the first ``3 + 2n`` entries
    of pre-allocated buffers whose capacity doubles when full; entries beyond the current size
    are never read. Use :attr:`state`, :attr:`covariance`, :attr:`pose` and :attr:`landmarks`
    for copies, :meth:`set_state` to replace the estimate.

    Args:
        x0: initial robot pose ``(x, y, theta)``.
        P0: initial ``3x3`` pose covariance (default zeros: the start pose defines the map frame).
        noise: a :class:`~trajslam_bench.noise.NoiseProfile` or its registry name providing
            ``Q``, ``R`` and ``Cx``; ``None`` requires all three explicitly.
        Q: odometry noise ``2x2`` on ``(v, w)`` (overrides the profile).
        R: observation noise ``2x2`` on ``(range, bearing)`` (overrides the profile).
        Cx: additive pose noise ``3x3`` per predict (overrides the profile).
        dt: control period in seconds.
        association_threshold: chi-square gate on the squared Mahalanobis distance.
        new_landmark_threshold: squared distance from which an unmatched observation becomes a
            new landmark; between the two thresholds it is rejected. ``None`` (or the gate's
            value): the thesis's single-threshold rule, every observation is used.
        known_correspondence: associate by the caller's landmark id instead of by distance.
        method: ``"fast"`` (sparse, default) or ``"filterpy"`` (filterpy's dense predict and
            Joseph-form update, for cross-checking).
        backend: the fast path's per-observation kernels: ``"numba"`` (compiled, raises
            :class:`EstimationError` if numba is not importable), ``"numpy"`` (the reference
            code) or ``"auto"`` (numba when importable). Ignored by ``method="filterpy"``; the
            one chosen is :attr:`backend`.
        capacity: landmarks pre-allocated.
        max_landmarks: hard limit; a new landmark beyond it raises :class:`EstimationError`.
        pd_check: after each tick, ``"diagonal"`` checks every variance is finite and >= 0
            (O(n)), ``"cholesky"`` factorises ``P`` (O(n^3)), ``"none"`` skips. Every update
            always checks its innovation covariance.
        max_bearing: bearings with ``|b|`` above this raise; smaller ones are wrapped.
    """

    def __init__(self, x0=(0.0, 0.0, 0.0), P0=None, *, noise: str | NoiseProfile | None = "thesis",
                 Q=None, R=None, Cx=None, dt: float = 0.1,
                 association_threshold: float = CHI2_2DOF_95,
                 new_landmark_threshold: float | None = CHI2_2DOF_9999,
                 known_correspondence: bool = False, method: str = "fast", backend: str = "auto",
                 capacity: int = 32, max_landmarks: int | None = None, pd_check: str = "diagonal",
                 max_bearing: float = _TWO_PI) -> None:
        super().__init__(dim_x=3, dim_z=2)
        profile = get_profile(noise) if noise is not None else None
        if profile is None and (Q is None or R is None or Cx is None):
            raise EstimationError("without a noise profile, Q, R and Cx must all be given")
        self.profile_name = profile.name if profile is not None else None
        self.control_noise = _as_matrix(profile.Q if Q is None else Q, (2, 2), "Q")
        self.R = _as_matrix(profile.R if R is None else R, (2, 2), "R")
        self.state_noise = _as_matrix(profile.Cx if Cx is None else Cx, (3, 3), "Cx")
        if not (math.isfinite(dt) and dt > 0):
            raise EstimationError(f"dt must be finite and > 0, got {dt}")
        self.dt = float(dt)
        if not association_threshold > 0:
            raise EstimationError("association_threshold must be > 0")
        self.association_threshold = float(association_threshold)
        self.new_landmark_threshold = (None if new_landmark_threshold is None else float(new_landmark_threshold))
        if self.new_landmark_threshold is not None and self.new_landmark_threshold < self.association_threshold:
            raise EstimationError("new_landmark_threshold must be >= association_threshold")
        self.known_correspondence = bool(known_correspondence)
        if method not in ("fast", "filterpy"):
            raise EstimationError(f"method must be 'fast' or 'filterpy', got {method!r}")
        self.method = method
        if backend not in _BACKENDS:
            raise EstimationError(f"backend must be one of {_BACKENDS}, got {backend!r}")
        self._kernels = None
        if backend != "numpy":
            kernels = _load_kernels()
            if kernels.HAVE_NUMBA:
                self._kernels = kernels
                self._update_info = np.empty(kernels.UPDATE_INFO_SIZE)
            elif backend == "numba":
                raise EstimationError("backend='numba' needs numba, which cannot be imported")
        self.backend = "numpy" if self._kernels is None else "numba"
        if pd_check not in ("diagonal", "cholesky", "none"):
            raise EstimationError(f"pd_check must be 'diagonal', 'cholesky' or 'none', got {pd_check!r}")
        self.pd_check = pd_check
        self.max_landmarks = max_landmarks
        self.max_bearing = float(max_bearing)
        self._capacity = max(int(capacity), 1)
        self.reset(x0, P0)

    # ------------------------------------------------------------------ state management
    def reset(self, x0=(0.0, 0.0, 0.0), P0=None) -> None:
        """Forget the map; start again from pose ``x0`` with pose covariance ``P0``."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (3,) or not np.all(np.isfinite(x0)):
            raise EstimationError(f"x0 must be a finite (3,) pose, got {x0}")
        P0 = np.zeros((3, 3)) if P0 is None else _as_matrix(P0, (3, 3), "P0")
        n = 3 + 2 * self._capacity
        self._xbuf = np.zeros((n, 1))
        self._Pbuf = np.zeros((n, n))
        self._dim = 3
        self._xbuf[:3, 0] = x0
        self._xbuf[2, 0] = float(observation_residual((0.0, x0[2]), (0.0, 0.0))[1])
        self._Pbuf[:3, :3] = P0
        self._bind()
        self.x0 = self._xbuf[:3, 0].copy()
        self.P0 = P0.copy()
        self._id_to_slot: dict[int, int] = {}
        self.slot_ids: list[int] = []
        self._failed: str | None = None
        self.tick_trace_K = 0.0
        self._tick_associations: list[Association] = []
        self.F = np.eye(3)
        self.Q = np.zeros((3, 3))
        self._I = np.eye(3)
        self.K = np.zeros((3, 2))
        self._idx = np.array([0, 1, 2, 3, 4])
        self._downdate = np.empty(0)

    def set_state(self, x, P) -> None:
        """Replace state and covariance (``3 + 2n`` entries); validates shape, symmetry, PSD."""
        x = np.asarray(x, dtype=float).reshape(-1)
        n = x.shape[0]
        if n < 3 or (n - 3) % 2:
            raise EstimationError(f"state length must be 3 + 2n, got {n}")
        if not np.all(np.isfinite(x)):
            raise EstimationError("state must be finite")
        P = _as_matrix(P, (n, n), "P")
        self._ensure_capacity((n - 3) // 2)
        self._xbuf[:n, 0] = x
        self._xbuf[n:, 0] = 0.0
        self._Pbuf[:n, :n] = P
        self._Pbuf[n:, :] = 0.0
        self._Pbuf[:, n:] = 0.0
        self._dim = n
        self._bind()
        self._failed = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict:
        # x, P and _xv are views of the buffers, which pickle and deepcopy would turn into
        # independent arrays; they are re-bound on unpickling, as is the kernels module
        state = self.__dict__.copy()
        for view in ("x", "P", "_xv"):
            state.pop(view, None)
        state["_kernels"] = state["_kernels"] is not None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        kernels = _load_kernels() if state["_kernels"] else None
        # a process without numba continues on the numpy path (same maths, to round-off)
        self._kernels = kernels if kernels is not None and kernels.HAVE_NUMBA else None
        self.backend = "numpy" if self._kernels is None else "numba"
        self._bind()

    def _bind(self) -> None:
        n = self._dim
        self._xv = self._xbuf[:n, 0]
        self.x = self._xbuf[:n]
        self.P = self._Pbuf[:n, :n]
        self.dim_x = n

    def _store(self, x, P) -> None:
        # filterpy's methods assign new arrays to self.x / self.P: copy them back into the buffers
        n = self._dim
        x = np.array(x, dtype=float).reshape(-1)
        P = np.array(P, dtype=float)
        self._xbuf[:n, 0] = x
        self._Pbuf[:n, :n] = P
        self._bind()

    def _ensure_capacity(self, n_landmarks: int) -> None:
        if n_landmarks <= self._capacity:
            return
        cap = max(2 * self._capacity, n_landmarks)
        n_old, n_new = 3 + 2 * self._capacity, 3 + 2 * cap
        xbuf = np.zeros((n_new, 1))
        Pbuf = np.zeros((n_new, n_new))
        xbuf[:n_old] = self._xbuf
        Pbuf[:n_old, :n_old] = self._Pbuf
        self._xbuf, self._Pbuf, self._capacity = xbuf, Pbuf, cap
        self._bind()

    # ------------------------------------------------------------------ noise
    @property
    def R(self) -> np.ndarray:
        """Observation noise ``2x2`` on ``(range, bearing)`` (filterpy's attribute)."""
        return self._R

    @R.setter
    def R(self, value) -> None:
        # stored as a C-contiguous float array, the only layout the compiled kernels take
        self._R = np.ascontiguousarray(value, dtype=float)

    # ------------------------------------------------------------------ read-only views
    @property
    def n_landmarks(self) -> int:
        """Landmarks currently in the state."""
        return (self._dim - 3) // 2

    @property
    def state(self) -> np.ndarray:
        """Copy of ``X`` as a flat ``(3 + 2n,)`` array."""
        return self._xv.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Copy of ``P``."""
        return self.P.copy()

    @property
    def pose(self) -> np.ndarray:
        """Copy of the robot pose estimate ``(x, y, theta)``."""
        return self._xv[:3].copy()

    @property
    def pose_covariance(self) -> np.ndarray:
        """Copy of the ``3x3`` robot block of ``P``."""
        return self.P[:3, :3].copy()

    @property
    def landmarks(self) -> np.ndarray:
        """Copy of the landmark estimates, ``(n, 2)``."""
        return self._xv[3:].reshape(-1, 2).copy()

    @property
    def trace_P(self) -> float:
        """``trace(P)`` of the current estimate."""
        return float(np.trace(self.P))

    def slot_of(self, landmark_id: int) -> int | None:
        """State slot of a caller's landmark id (known-correspondence mode), or ``None``."""
        return self._id_to_slot.get(int(landmark_id))

    # ------------------------------------------------------------------ validation
    def _ensure_ok(self) -> None:
        if self._failed is not None:
            raise EstimationError(f"the filter failed earlier ({self._failed}); call reset() or set_state()")

    def _fail(self, message: str) -> None:
        self._failed = message
        raise NotPositiveDefiniteError(message)

    def _check_control(self, u, dt):
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (2,):
            raise EstimationError(f"odometry must be (v, w), got shape {u.shape}")
        v, w = u.tolist()
        if not (math.isfinite(v) and math.isfinite(w)):
            raise EstimationError(f"odometry must be finite, got {u}")
        dt = self.dt if dt is None else float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise EstimationError(f"dt must be finite and > 0, got {dt}")
        return u, dt

    def _check_observation(self, z) -> tuple[float, float]:
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (2,):
            raise EstimationError(f"an observation is (range, bearing), got shape {z.shape}")
        r, b = float(z[0]), float(z[1])
        if not (math.isfinite(r) and math.isfinite(b)):
            raise EstimationError(f"observation must be finite, got {z}")
        if not r > 0.0:
            raise EstimationError(f"observed range must be > 0, got {r}")
        if abs(b) > self.max_bearing:
            raise EstimationError(f"bearing {b} is far outside [-pi, pi) (|b| > {self.max_bearing})")
        return r, (b + math.pi) % _TWO_PI - math.pi

    def _check_observations(self, zs: np.ndarray) -> list[tuple[float, float]]:
        """:meth:`_check_observation` for every row of a ``(k, 2)`` float array."""
        checked = []
        max_bearing = self.max_bearing
        for r, b in zs.tolist():
            if not (math.isfinite(r) and math.isfinite(b) and r > 0.0 and abs(b) <= max_bearing):
                self._check_observation((r, b))  # raises with the specific message
            checked.append((r, (b + math.pi) % _TWO_PI - math.pi))
        return checked

    # ------------------------------------------------------------------ predict
    def predict(self, u=(0.0, 0.0), dt: float | None = None) -> None:
        """Propagate the pose with odometry ``u = (v, w)`` over ``dt`` (default ``self.dt``).

        Starts a new tick: the per-tick gain accumulator :attr:`tick_trace_K` is reset.
        """
        self._ensure_ok()
        u, dt = self._check_control(u, dt)
        self._predict(u, dt)

    def _predict(self, u: np.ndarray, dt: float) -> None:
        self.tick_trace_K = 0.0
        self._tick_associations = []
        pose = self._xv[:3]
        G, V = motion_jacobians(pose, u, dt)
        noise = V @ self.control_noise @ V.T + self.state_noise
        if self.method == "filterpy":
            n = self._dim
            F = np.eye(n)
            F[:3, :3] = G
            Qf = np.zeros((n, n))
            Qf[:3, :3] = noise
            self.F, self.Q, self._u_dt = F, Qf, dt
            ExtendedKalmanFilter.predict(self, u)
            self._store(self.x, self.P)
            return
        P = self.P
        Prr = G @ P[:3, :3] @ G.T
        Prr += noise
        P[:3, :3] = 0.5 * (Prr + Prr.T)
        if self._dim > 3:
            P[:3, 3:] = G @ P[:3, 3:]
            P[3:, :3] = P[:3, 3:].T
        pose[:] = motion_model(pose, u, dt)

    def predict_x(self, u=0) -> None:
        """filterpy hook: the unicycle motion of the robot entries (landmarks are static)."""
        x = np.array(self.x, dtype=float)
        x[:3, 0] = motion_model(x[:3, 0], u, self._u_dt)
        self.x = x

    # ------------------------------------------------------------------ correct
    def observe(self, z, landmark_id: int | None = None, slot: int | None = None) -> Association:
        """Apply one ``(range, bearing)`` observation.

        Args:
            z: ``(range, bearing)``, bearing in the robot frame.
            landmark_id: caller's landmark id; required in known-correspondence mode. Otherwise it
                does not influence the estimate and is only kept in :attr:`slot_ids` (which
                true landmark created each slot, for scoring).
            slot: force the association (replaying a recorded run): a state slot to update,
                ``n_landmarks`` to add a landmark, ``-1`` to skip.

        Returns:
            The :class:`Association` (slot, kind, squared distance, ``np.trace(K)``, NIS).
        """
        self._ensure_ok()
        z = self._check_observation(z)
        if self.known_correspondence and slot is None and landmark_id is None:
            raise EstimationError("known-correspondence mode needs the landmark id of every observation")
        return self._observe(z, landmark_id, slot)

    def _observe(self, z: tuple[float, float], landmark_id, slot) -> Association:
        n = self.n_landmarks
        if slot is not None:
            slot = int(slot)
            if slot < -1 or slot > n:
                raise EstimationError(f"slot {slot} out of range for {n} landmarks")
            kind = "rejected" if slot == -1 else ("new" if slot == n else "update")
            d2 = float("nan")
        elif self.known_correspondence:
            known = self._id_to_slot.get(int(landmark_id))
            kind, slot, d2 = ("new", n, float("nan")) if known is None else ("update", known, float("nan"))
        else:
            if self._kernels is not None:
                d2s = self._kernels.mahalanobis_state(self._xv, self.P, self.R, z[0], z[1])
            else:
                d2s = mahalanobis_to_landmarks(self._xv[:3], self._xv[3:].reshape(-1, 2), self.P, self.R, z)
            kind, slot, d2 = nearest_within_gate(d2s, self.association_threshold, self.new_landmark_threshold)
        if kind == "new":
            self._augment(z)
            if landmark_id is not None:
                self._id_to_slot.setdefault(int(landmark_id), slot)
            self.slot_ids.append(-1 if landmark_id is None else int(landmark_id))
            result = Association(slot, "new", d2)
        elif kind == "update":
            trace_k, nis = self._update(slot, z)
            result = Association(slot, "update", nis if math.isnan(d2) else d2, trace_k, nis)
        else:
            result = Association(-1, "rejected", d2)
        self._tick_associations.append(result)
        return result

    def _augment(self, z: tuple[float, float]) -> None:
        n_lm = self.n_landmarks
        if self.max_landmarks is not None and n_lm >= self.max_landmarks:
            raise EstimationError(f"the map is full ({self.max_landmarks} landmarks)")
        self._ensure_capacity(n_lm + 1)
        n = self._dim
        pose = self._xv[:3]
        Jr, Jz = inverse_observation_jacobians(pose, z)
        cross = Jr @ self.P[:3, :n]
        Pll = Jr @ self.P[:3, :3] @ Jr.T + Jz @ self.R @ Jz.T
        self._xbuf[n:n + 2, 0] = inverse_observation(pose, z)
        self._Pbuf[n:n + 2, :n] = cross
        self._Pbuf[:n, n:n + 2] = cross.T
        self._Pbuf[n:n + 2, n:n + 2] = 0.5 * (Pll + Pll.T)
        self._dim = n + 2
        self._bind()

    def _jacobian_parts(self, slot: int, x: np.ndarray):
        i = 3 + 2 * slot
        pose, lm = x[:3], x[i:i + 2]
        if (lm[0] - pose[0]) ** 2 + (lm[1] - pose[1]) ** 2 <= 1e-18:
            raise EstimationError(f"landmark {slot} estimate coincides with the robot position")
        Hr, Hl = observation_jacobians(pose, lm)
        return i, observation_model(pose, lm), Hr, Hl

    def _update(self, slot: int, z: np.ndarray) -> tuple[float, float]:
        if self.method == "filterpy":
            return self._update_filterpy(slot, z)
        kernels = self._kernels
        if kernels is not None:
            info = self._update_info
            out = kernels.sparse_update(self._xv, self.P, self.R, slot, z[0], z[1], info)
            status, s00, s01, s10, s11, trace_k, nis = info.tolist()
            if status == kernels.UPDATE_COINCIDENT:
                raise EstimationError(f"landmark {slot} estimate coincides with the robot position")
            if status == kernels.UPDATE_NOT_PD:
                self._fail(f"innovation covariance of landmark {slot} is not positive definite: "
                           f"{[[s00, s01], [s10, s11]]}")
            n = self._dim
            self.K, self.S, self.SI, self.y = out[:n], out[n:n + 2], out[n + 2:n + 4], out[n + 4]
            self.tick_trace_K += trace_k
            return trace_k, nis
        xv, P = self._xv, self.P
        i = 3 + 2 * slot
        # scalar maths: at these sizes numpy's per-call overhead would dominate the update
        x, y, th = xv[:3].tolist()
        lx, ly = xv[i:i + 2].tolist()
        dx, dy = lx - x, ly - y
        q = dx * dx + dy * dy
        if q <= 1e-18:
            raise EstimationError(f"landmark {slot} estimate coincides with the robot position")
        r = math.sqrt(q)
        Hs = np.array([[-dx / r, -dy / r, 0.0, dx / r, dy / r],
                       [dy / q, -dx / q, -1.0, -dy / q, dx / q]])
        idx = self._idx
        idx[3] = i
        idx[4] = i + 1
        PHt = P[:, idx] @ Hs.T
        (s00, s01), (s10, s11) = (Hs @ PHt[idx]).tolist()
        (r00, r01), (r10, r11) = self.R.tolist()
        s00 += r00
        s01 += r01
        s10 += r10
        s11 += r11
        a, b, d = s00, 0.5 * (s01 + s10), s11
        det = a * d - b * b
        if not (a > 0.0 and det > 0.0 and math.isfinite(det)):
            self._fail(f"innovation covariance of landmark {slot} is not positive definite: "
                       f"{[[s00, s01], [s10, s11]]}")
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
        n = self._dim
        if self._downdate.size < n * n:
            self._downdate = np.empty(max(n * n, 2 * self._downdate.size))
        WWt = self._downdate[:n * n].reshape(n, n)
        np.matmul(W, W.copy().T, out=WWt)
        P -= WWt
        self.K, self.S, self.y = K, np.array([[a, b], [b, d]]), innov
        self.SI = np.array([[si00, si01], [si01, si11]])
        trace_k = float(K[0, 0] + K[1, 1])
        self.tick_trace_K += trace_k
        nis = (d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det
        return trace_k, nis

    def _update_filterpy(self, slot: int, z: np.ndarray) -> tuple[float, float]:
        n = self._dim
        if self._I.shape != (n, n):
            self._I = np.eye(n)

        def h_jacobian(x):
            x = np.asarray(x, dtype=float).reshape(-1)
            i, _, Hr, Hl = self._jacobian_parts(slot, x)
            H = np.zeros((2, n))
            H[:, :3] = Hr
            H[:, i:i + 2] = Hl
            return H

        def hx(x):
            x = np.asarray(x, dtype=float).reshape(-1)
            return self._jacobian_parts(slot, x)[1].reshape(2, 1)

        ExtendedKalmanFilter.update(self, np.array(z, dtype=float).reshape(2, 1), h_jacobian, hx, R=self.R,
                                    residual=observation_residual)
        S = 0.5 * (self.S + self.S.T)
        if not (S[0, 0] > 0.0 and np.linalg.det(S) > 0.0):
            self._fail(f"innovation covariance of landmark {slot} is not positive definite: {S.tolist()}")
        x = np.asarray(self.x, dtype=float).reshape(-1).copy()
        x[2] = (x[2] + math.pi) % _TWO_PI - math.pi
        self._store(x, self.P)
        y = np.asarray(self.y, dtype=float).reshape(-1)
        trace_k = float(self.K[0, 0] + self.K[1, 1])
        self.tick_trace_K += trace_k
        return trace_k, float(y @ self.SI @ y)

    # ------------------------------------------------------------------ tick
    def end_tick(self) -> TickSummary:
        """Close the tick: check the covariance and summarise the tick's updates.

        Raises:
            NotPositiveDefiniteError: a variance is negative or something is not finite
                (``pd_check="diagonal"``), or the Cholesky factorisation fails
                (``pd_check="cholesky"``). The filter then refuses to continue until reset.
        """
        self._ensure_ok()
        P = self.P
        if self.method == "filterpy":
            P[...] = 0.5 * (P + P.T)
        diag = P.diagonal()
        trace_p = float(diag.sum())
        if self.pd_check != "none":
            # a finite sum proves every term finite; an overflowing one is decided exactly
            if not (math.isfinite(trace_p) and math.isfinite(float(self._xv.sum()))) and not (
                    np.all(np.isfinite(self._xv)) and np.all(np.isfinite(diag))):
                self._fail("state or covariance is not finite")
            if diag.min() < 0.0:
                self._fail(f"covariance has a negative variance at index {int(np.argmin(diag))}")
            if self.pd_check == "cholesky":
                try:
                    np.linalg.cholesky(P)
                except np.linalg.LinAlgError:
                    self._fail("covariance is not positive definite (Cholesky failed)")
        return TickSummary(tuple(self._tick_associations), float(self.tick_trace_K), trace_p, self.n_landmarks)

    def step(self, u, observations=(), landmark_ids=None, dt: float | None = None) -> TickSummary:
        """One control tick: predict with odometry ``u``, apply every observation, close the tick.

        Every input is validated before the estimate is touched, so a bad tick raises
        :class:`EstimationError` and leaves the filter as it was.

        Args:
            u: odometry ``(v, w)``.
            observations: ``(k, 2)`` ``(range, bearing)`` rows, applied in order.
            landmark_ids: ``(k,)`` caller ids (needed in known-correspondence mode).
            dt: tick length (default ``self.dt``).
        """
        self._ensure_ok()
        u, dt = self._check_control(u, dt)
        zs = np.asarray(observations, dtype=float).reshape(-1, 2) if len(observations) else np.empty((0, 2))
        zs = self._check_observations(zs)
        if landmark_ids is not None:
            landmark_ids = np.asarray(landmark_ids).reshape(-1)
            if landmark_ids.shape[0] != len(zs):
                raise EstimationError("landmark_ids must have one id per observation")
        elif self.known_correspondence and zs:
            raise EstimationError("known-correspondence mode needs the landmark id of every observation")
        ids = [None] * len(zs) if landmark_ids is None else [int(i) for i in landmark_ids.tolist()]
        self._predict(u, dt)
        for z, landmark_id in zip(zs, ids):
            self._observe(z, landmark_id, None)
        return self.end_tick()

    def step_frame(self, frame, dt: float | None = None) -> TickSummary:
        """:meth:`step` on anything with ``odometry``, ``landmark_ranges``, ``landmark_bearings``
        and ``landmark_ids`` attributes (such as the world's ``SensorFrame``)."""
        ranges = np.asarray(frame.landmark_ranges, float).reshape(-1)
        zs = np.empty((ranges.shape[0], 2))
        zs[:, 0] = ranges
        zs[:, 1] = np.asarray(frame.landmark_bearings, float).reshape(-1)
        ids = np.asarray(frame.landmark_ids) if len(zs) else None
        return self.step(frame.odometry, zs, ids, dt)
