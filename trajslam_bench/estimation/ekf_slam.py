"""EKF-SLAM on filterpy: unicycle predict, range-bearing correct, Mahalanobis association.

State ``X = [x, y, theta, l1x, l1y, ..., lnx, lny]`` and covariance ``P`` (thesis eq. 2.10,
2.11). One tick is :meth:`EKFSLAM.predict` with the tick's odometry over the tick's interval,
then :meth:`EKFSLAM.observe` for each observation in order, then :meth:`EKFSLAM.end_tick`;
:meth:`EKFSLAM.step` does the three. An interval of zero applies observations at the time
of the previous ones (no prediction); :class:`~trajslam_bench.estimation.StampedFilter`
feeds a log with its own timestamps.

Predict over an interval ``dt`` (textbook form of thesis eq. 2.15 to 2.19; the thesis prints
``G^T P G``)::

    pose'  = f(pose, u, dt)                               unicycle: Euler, midpoint or exact arc
    P_rr'  = G P_rr G^T + V Q(u, dt) V^T + Cx(dt)         G = df/dpose, V = df/du
    P_rm'  = G P_rm                                       robot-map cross covariance

``u`` is the odometry ``(v, w)`` times the filter's calibration ``odometry_scale``
``(s_v, s_w)`` (identity unless given: a base whose odometry over-reads its turn rate is
corrected by ``s_w < 1``). ``Q`` is the noise of that corrected odometry, mapped into pose
space by the control Jacobian ``V``; ``Cx`` is the thesis's additive state noise (eq. 2.16).
Both are given per step of the filter's nominal ``dt`` (or as densities per second) and
scale with the interval as white noise does: ``Q(dt) = Q dt_nominal / dt`` (the variance of
a velocity averaged over ``dt``), ``Cx(dt) = Cx dt / dt_nominal``, so the pose covariance
grows by the same amount whether an interval is predicted in one step or in several. ``Q``
may grow with the motion (``slip``). Either can be zero. The map block ``P_mm`` does not
change (landmarks are static), so predict is O(n).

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

``linearization="fej"`` is the first-estimates Jacobian EKF of Huang, Mourikis and
Roumeliotis (2008): the Jacobians (of the motion, of the observations and of a new landmark's
initialisation) are evaluated at each landmark's first estimate and at the robot's predicted
(not corrected) positions, which keeps the filter from gaining information
along the unobservable directions (global translation and rotation) and so from becoming
over-confident; the innovations still use the current estimate. It runs on the numpy path.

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
from .association import (CHI2_2DOF_95, CHI2_2DOF_9999, Association, mahalanobis_linearized,
                          mahalanobis_to_landmarks, nearest_within_gate)
from .stamp_association import ASSOCIATIONS, JointInnovation, exclusive_nearest, jcbb
from .models import (MOTION_MODELS, inverse_observation, inverse_observation_jacobians, motion_model, motion_step,
                     observation_jacobians, observation_model, observation_residual)

__all__ = ["EKFSLAM", "EstimationError", "NotPositiveDefiniteError", "TickSummary"]

_TWO_PI = 2.0 * math.pi
_BACKENDS = ("auto", "numba", "numpy")
_LINEARIZATIONS = ("standard", "fej")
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
        dt: seconds predicted in the tick (0: the observations were applied without a
            prediction).
        predictions: number of predicts in the tick (a recorded tick has at most one).
    """

    associations: tuple[Association, ...]
    trace_K: float
    trace_P: float
    n_landmarks: int
    dt: float = 0.0
    predictions: int = 0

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


def _noise_matrix(value, n: int, name: str) -> np.ndarray:
    """A validated, read-only ``n x n`` noise matrix (a length-``n`` vector is its diagonal).

    Pure-Python checks: the setters run once per predict in a planner's simulated rollouts.
    """
    m = np.array(value, dtype=float)
    if m.ndim == 1 and m.shape[0] == n:
        m = np.diag(m)
    if m.shape != (n, n):
        raise EstimationError(f"{name} must have shape {(n, n)} (or be its diagonal), got {m.shape}")
    rows = m.tolist()
    flat = [v for row in rows for v in row]
    if not all(math.isfinite(v) for v in flat):
        raise EstimationError(f"{name} must be finite, got {rows}")
    if any(abs(rows[i][j] - rows[j][i]) > 1e-12 for i in range(n) for j in range(i)):
        raise EstimationError(f"{name} must be symmetric, got {rows}")
    if n == 2:
        (a, b), (_, d) = rows
        psd = a >= 0.0 and d >= 0.0 and a * d - b * b >= -1e-24
    else:
        psd = bool(np.linalg.eigvalsh(m).min() >= -1e-12)
    if not psd:
        raise EstimationError(f"{name} must be positive semi-definite, got {rows}")
    m = 0.5 * (m + m.T)
    m.setflags(write=False)
    return m


def _slip_matrix(value) -> np.ndarray:
    m = np.array(value, dtype=float)
    if m.shape == (4,):
        m = m.reshape(2, 2)
    if m.shape != (2, 2):
        raise EstimationError(f"slip must be 2x2 (or 4 numbers a_vv, a_vw, a_wv, a_ww), got shape {m.shape}")
    if not (np.all(np.isfinite(m)) and np.all(m >= 0)):
        raise EstimationError(f"slip coefficients must be finite and >= 0, got {m.tolist()}")
    m.setflags(write=False)
    return m


class _FilterpyPredict:
    """What filterpy's ``ExtendedKalmanFilter.predict`` reads and writes: ``x``, ``P``, ``F``,
    ``Q`` (full-state) and the ``predict_x`` hook, here the unicycle over one interval."""

    def __init__(self, x, P, F, Q, move) -> None:
        self.x, self.P, self.F, self.Q, self._move = x, P, F, Q, move

    def predict_x(self, u) -> None:
        x = np.array(self.x, dtype=float)
        x[:3, 0] = self._move(x[:3, 0], u)
        self.x = x


class EKFSLAM(ExtendedKalmanFilter):
    """EKF-SLAM with a growing landmark map, on top of filterpy's ``ExtendedKalmanFilter``.

    ``x`` (column, filterpy's convention) and ``P`` are views of the first ``3 + 2n`` entries
    of pre-allocated buffers whose capacity doubles when full; entries beyond the current size
    are never read. Use :attr:`state`, :attr:`covariance`, :attr:`pose` and :attr:`landmarks`
    for copies, :meth:`set_state` to replace the estimate.

    Units: metres, radians, seconds; poses ``(x, y, theta)``, odometry ``(v, w)`` in m/s
    and rad/s, observations ``(range, bearing)`` in m and rad (bearing in the robot frame).

    Noise: a profile (``noise=``) gives every matrix and the odometry calibration, each of
    which an explicit argument overrides. Without a profile ``Q`` (or ``Q_density``) and ``R``
    are required, ``Cx`` and ``slip`` default to zero and ``odometry_scale`` to ``(1, 1)``:
    nothing is ever taken from a profile the caller did not name. ``Q`` and ``Cx`` are per
    step of ``dt`` (what the constructor and the attributes of the same name take);
    ``Q_density`` and ``Cx_density`` are the same noise per second, and a prediction over an
    interval ``t`` uses ``Q_density / t`` and ``Cx_density t`` (see the module docstring). A
    profile's per-step values refer to its own ``dt`` and are converted.

    Every noise attribute (``Q``, ``control_noise``, ``Q_density``, ``R``, ``Cx``,
    ``state_noise``, ``Cx_density``, ``slip``) and the odometry calibration
    ``odometry_scale`` can be assigned, are validated, and are read by the next predict or
    update; the arrays they return are read-only, so changing one in
    place raises instead of doing nothing.

    Args:
        x0: initial robot pose ``(x, y, theta)``.
        P0: initial ``3x3`` pose covariance (default zeros: the start pose defines the map frame).
        noise: a :class:`~trajslam_bench.noise.NoiseProfile` or its registry name providing
            ``Q``, ``R``, ``Cx``, ``slip`` and ``odometry_scale``; ``None`` (default): give them
            explicitly.
        Q: odometry noise ``2x2`` on ``(v, w)``, per step of ``dt``: the covariance of the
            odometry's mean velocity over one step, in (m/s)^2, (rad/s)^2 and m rad/s^2.
        Q_density: the same noise per second ((m/s)^2 s = m^2/s, rad^2/s); not with ``Q``.
        R: observation noise ``2x2`` on ``(range, bearing)``, in m^2, rad^2 (and m rad).
        Cx: additive pose noise ``3x3`` per step of ``dt``, in m^2, m^2, rad^2.
        Cx_density: the same per second (m^2/s, rad^2/s); not with ``Cx``.
        slip: odometry noise that grows with the motion (wheel slip), per step of ``dt``: a
            2x2 ``A`` (or its four entries row by row) adding ``A @ (|v|, |w|)`` to the
            diagonal of ``Q``: variance per metre and per radian travelled, the odometry error
            model of Chong and Kleeman (1997). Units (m/s)^2 per m/s and per rad/s in the
            first row, (rad/s)^2 per m/s and per rad/s in the second. ``(v, w)`` is the
            corrected odometry (``odometry_scale``).
        odometry_scale: the odometry's calibration ``(s_v, s_w)``, dimensionless: every
            predict (and :meth:`step_noise`) uses ``(s_v v, s_w w)`` for the odometry
            ``(v, w)`` it is given, the true speed per unit of reported speed. ``Q`` and
            ``slip`` are the noise of the corrected odometry. Default: the profile's, ``(1, 1)``
            (none) without one.
        dt: nominal interval in seconds: the default of :meth:`predict` and :meth:`step`, and
            the step ``Q`` and ``Cx`` refer to.
        motion: unicycle integration, ``"euler"`` (thesis eq. 2.15), ``"midpoint"`` or
            ``"arc"`` (exact for constant ``(v, w)``, so splitting an interval does not change
            the mean); see :data:`~trajslam_bench.estimation.models.MOTION_MODELS`. Default:
            the profile's (Euler for the registered ones), ``"arc"`` without one.
        linearization: ``"standard"`` (the textbook EKF) or ``"fej"`` (first-estimates
            Jacobians, see the module docstring; numpy backend, ``method="fast"`` only).
        association_threshold: chi-square gate on the squared Mahalanobis distance.
        new_landmark_threshold: squared distance from which an unmatched observation becomes a
            new landmark; between the two thresholds it is rejected. ``None`` (or the gate's
            value): the thesis's single-threshold rule, every observation is used.
        known_correspondence: associate by the caller's landmark id instead of by distance.
        association: without known correspondence, how the observations of one tick are
            associated: ``"nn"`` (default; each on its own, nearest neighbour within the gate,
            applied one after the other), ``"exclusive"`` (one gated one-to-one assignment
            of the tick's observations, so two never share a landmark) or ``"jcbb"`` (joint
            compatibility branch and bound); see :mod:`.stamp_association`. The last two
            decide from the state before the tick's updates; a tick with one observation
            is decided as by ``"nn"``.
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

    Landmark ids: :attr:`slot_ids` lists, per state slot, the caller's id of the observation
    that created the landmark (-1 when none was given); the landmark of slot ``k`` is
    ``landmarks[k]``, i.e. ``x[3 + 2k : 5 + 2k]``.
    """

    def __init__(self, x0=(0.0, 0.0, 0.0), P0=None, *, noise: str | NoiseProfile | None = None,
                 Q=None, R=None, Cx=None, Q_density=None, Cx_density=None, slip=None, dt: float = 0.1,
                 motion: str | None = None, odometry_scale=None, linearization: str = "standard",
                 association_threshold: float = CHI2_2DOF_95,
                 new_landmark_threshold: float | None = CHI2_2DOF_9999,
                 known_correspondence: bool = False, association: str = "nn", method: str = "fast",
                 backend: str = "auto",
                 capacity: int = 32, max_landmarks: int | None = None, pd_check: str = "diagonal",
                 max_bearing: float = _TWO_PI) -> None:
        super().__init__(dim_x=3, dim_z=2)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise EstimationError(f"dt must be a number of seconds, got {dt!r}") from None
        if not (math.isfinite(dt) and dt > 0):
            raise EstimationError(f"dt must be finite and > 0, got {dt}")
        self._dt = dt
        try:
            profile = get_profile(noise) if noise is not None else None
        except KeyError as exc:
            raise EstimationError(str(exc.args[0])) from None
        if Q is not None and Q_density is not None:
            raise EstimationError("give Q (per step of dt) or Q_density (per second), not both")
        if Cx is not None and Cx_density is not None:
            raise EstimationError("give Cx (per step of dt) or Cx_density (per second), not both")
        if profile is None and ((Q is None and Q_density is None) or R is None):
            raise EstimationError("without a noise profile (noise=...), Q (or Q_density) and R must be given; "
                                  "Cx and slip then default to zero")
        self.profile_name = profile.name if profile is not None else None
        # a profile's per-step values refer to its own step; the ratio is exactly 1.0 when the
        # steps agree, so the common case is bit-for-bit the profile's numbers
        to_step = 1.0 if profile is None else profile.dt / dt
        if Q_density is not None:
            self.Q_density = Q_density
        elif Q is not None:
            self.Q = Q
        elif profile is not None:  # the check above: without a profile, Q or Q_density is given
            self.Q = profile.Q * to_step
        if R is not None:
            self.R = R
        elif profile is not None:  # likewise R
            self.R = profile.R
        if Cx_density is not None:
            self.Cx_density = Cx_density
        elif Cx is not None:
            self.Cx = Cx
        else:
            self.Cx = np.zeros((3, 3)) if profile is None else profile.Cx / to_step
        if slip is not None:
            self.slip = slip
        else:
            self.slip = np.zeros((2, 2)) if profile is None else profile.slip_matrix * to_step
        if odometry_scale is not None:
            self.odometry_scale = odometry_scale
        else:
            self.odometry_scale = (1.0, 1.0) if profile is None else profile.odometry_scale
        if motion is None:
            motion = "arc" if profile is None else profile.motion
        if motion not in MOTION_MODELS:
            raise EstimationError(f"motion must be one of {MOTION_MODELS}, got {motion!r}")
        self.motion = motion
        if linearization not in _LINEARIZATIONS:
            raise EstimationError(f"linearization must be one of {_LINEARIZATIONS}, got {linearization!r}")
        self.linearization = linearization
        if not association_threshold > 0:
            raise EstimationError("association_threshold must be > 0")
        self.association_threshold = float(association_threshold)
        self.new_landmark_threshold = (None if new_landmark_threshold is None else float(new_landmark_threshold))
        if self.new_landmark_threshold is not None and self.new_landmark_threshold < self.association_threshold:
            raise EstimationError("new_landmark_threshold must be >= association_threshold")
        self.known_correspondence = bool(known_correspondence)
        if association not in ASSOCIATIONS:
            raise EstimationError(f"association must be one of {ASSOCIATIONS}, got {association!r}")
        self.association = association
        if method not in ("fast", "filterpy"):
            raise EstimationError(f"method must be 'fast' or 'filterpy', got {method!r}")
        if method == "filterpy" and linearization != "standard":
            raise EstimationError("method='filterpy' implements the standard linearization only")
        self.method = method
        if backend not in _BACKENDS:
            raise EstimationError(f"backend must be one of {_BACKENDS}, got {backend!r}")
        if linearization == "fej" and backend == "numba":
            raise EstimationError("linearization='fej' runs on the numpy backend")
        self._kernels = None
        if backend != "numpy" and linearization == "standard":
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
        self._start_tick()
        self._tick_open = False
        # first estimates (linearization="fej"): the robot position predicted for the current
        # time and each landmark's position when it was added
        self._fej_position = self._xbuf[:2, 0].copy()
        self._fej_landmarks: list[tuple[float, float]] = []
        self.F = np.eye(3)
        self._I = np.eye(3)
        self.K = np.zeros((3, 2))
        self._idx = np.array([0, 1, 2, 3, 4])
        self._downdate = np.empty(0)

    def set_state(self, x, P) -> None:
        """Replace state and covariance (``3 + 2n`` entries); validates shape, symmetry, PSD.

        The slots keep their :attr:`slot_ids` where there are as many; with
        ``linearization="fej"`` the new estimate becomes the first estimate of every entry.
        """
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
        # a replaced estimate is the first estimate of everything in it
        self._fej_position = x[:2].copy()
        self._fej_landmarks = [tuple(p) for p in x[3:].reshape(-1, 2).tolist()]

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
        state.setdefault("association", "nn")  # pickled before the option existed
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
    def dt(self) -> float:
        """Nominal interval (s): the default of :meth:`predict` / :meth:`step` and the step
        :attr:`Q` and :attr:`Cx` refer to. Assigning it keeps the noise densities."""
        return self._dt

    @dt.setter
    def dt(self, value) -> None:
        value = float(value)
        if not (math.isfinite(value) and value > 0):
            raise EstimationError(f"dt must be finite and > 0, got {value}")
        q_density, cx_density, slip_density = self.Q_density, self.Cx_density, self._slip * self._dt
        self._dt = value
        self.Q_density, self.Cx_density, self.slip = q_density, cx_density, slip_density / value

    @property
    def Q(self) -> np.ndarray:
        """Odometry noise ``2x2`` on ``(v, w)`` per step of :attr:`dt` (read-only array; assign
        a new one). The filter's own, not filterpy's full-state ``Q``."""
        return self._q

    @Q.setter
    def Q(self, value) -> None:
        if "_dt" not in self.__dict__:
            return  # filterpy's constructor assigns its full-state default; this class has none
        self._q = _noise_matrix(value, 2, "Q")
        self._q_entries = self._q.tolist()  # for the slip noise's per-predict Q, in plain floats

    control_noise = Q

    @property
    def Q_density(self) -> np.ndarray:
        """:attr:`Q` per second, ``Q dt`` (read-only array; assign a new one)."""
        m = self._q * self._dt
        m.setflags(write=False)
        return m

    @Q_density.setter
    def Q_density(self, value) -> None:
        self.Q = _noise_matrix(value, 2, "Q_density") / self._dt

    @property
    def Cx(self) -> np.ndarray:
        """Additive pose noise ``3x3`` per step of :attr:`dt` (read-only array; assign a new one)."""
        return self._cx

    @Cx.setter
    def Cx(self, value) -> None:
        self._cx = _noise_matrix(value, 3, "Cx")

    state_noise = Cx

    @property
    def Cx_density(self) -> np.ndarray:
        """:attr:`Cx` per second, ``Cx / dt`` (read-only array; assign a new one)."""
        m = self._cx / self._dt
        m.setflags(write=False)
        return m

    @Cx_density.setter
    def Cx_density(self, value) -> None:
        self._cx = _noise_matrix(_noise_matrix(value, 3, "Cx_density") * self._dt, 3, "Cx")

    @property
    def slip(self) -> np.ndarray:
        """2x2 ``A``: a predict with odometry ``(v, w)`` adds ``A @ (|v|, |w|)`` to the
        diagonal of :attr:`Q` (per step of :attr:`dt`; read-only array, assign a new one)."""
        return self._slip

    @slip.setter
    def slip(self, value) -> None:
        self._slip = _slip_matrix(value)
        self._slip_coefficients = self._slip.tolist()
        self._has_slip = bool(np.any(self._slip))

    @property
    def odometry_scale(self) -> np.ndarray:
        """``(s_v, s_w)``: a predict with odometry ``(v, w)`` uses ``(s_v v, s_w w)``
        (read-only array; assign a new one)."""
        return self._odometry_scale

    @odometry_scale.setter
    def odometry_scale(self, value) -> None:
        try:
            m = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise EstimationError(f"odometry_scale must be two numbers (s_v, s_w), got {value!r}") from None
        if m.shape != (2,) or not (np.all(np.isfinite(m)) and np.all(m > 0)):
            raise EstimationError(f"odometry_scale must be two finite numbers > 0 (s_v, s_w), got {m.tolist()}")
        m.setflags(write=False)
        self._odometry_scale = m
        self._has_scale = bool(np.any(m != 1.0))

    @property
    def R(self) -> np.ndarray:
        """Observation noise ``2x2`` on ``(range, bearing)`` (filterpy's attribute; read-only
        array, assign a new one)."""
        view = self._R.view()
        view.setflags(write=False)
        return view

    @R.setter
    def R(self, value) -> None:
        # stored as a writable C-contiguous float array, the only kind the compiled kernels take
        self._R = np.array(_noise_matrix(value, 2, "R"), order="C")

    def step_noise(self, u, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, Cx)`` a predict with odometry ``u`` over ``dt`` (default :attr:`dt`) uses
        (the slip noise at the corrected odometry, see :attr:`odometry_scale`)."""
        u, dt = self._check_control(u, dt)
        return self._step_noise(self.corrected_odometry(u), dt)

    def corrected_odometry(self, u) -> np.ndarray:
        """The ``(v, w)`` a predict with odometry ``u`` moves by: ``u`` times :attr:`odometry_scale`."""
        u = np.asarray(u, dtype=float).reshape(-1)
        return u * self._odometry_scale if self._has_scale else u

    def _step_noise(self, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        q, cx = self._q, self._cx
        if self._has_slip:
            v, w = u.tolist()
            v, w = abs(v), abs(w)
            (a, b), (c, d) = self._slip_coefficients
            (q00, q01), (q10, q11) = self._q_entries
            q = np.array([[q00 + a * v + b * w, q01], [q10, q11 + c * v + d * w]])
        if dt != self._dt:
            ratio = dt / self._dt
            q, cx = q / ratio, cx * ratio
        return q, cx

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
        if dt is None:
            return u, self._dt
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise EstimationError(f"the interval dt must be a number of seconds, got {dt!r}") from None
        if not math.isfinite(dt):
            raise EstimationError(f"the interval dt must be finite, got {dt}")
        if dt < 0:
            raise EstimationError(f"the interval dt must be >= 0 (a negative interval: time going backwards), got {dt}")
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
    def _start_tick(self) -> None:
        self.tick_trace_K = 0.0
        self._tick_associations: list[Association] = []
        self._tick_dt = 0.0
        self._tick_predictions = 0
        self._tick_open = True

    def predict(self, u=(0.0, 0.0), dt: float | None = None) -> None:
        """Propagate the pose with odometry ``u = (v, w)`` over ``dt`` seconds (default
        :attr:`dt`); ``dt = 0`` leaves the estimate as it is, a negative ``dt`` raises.

        Starts a new tick: the per-tick gain accumulator :attr:`tick_trace_K` is reset.
        """
        self._ensure_ok()
        u, dt = self._check_control(u, dt)
        self._start_tick()
        self._predict(u, dt)

    def _predict(self, u: np.ndarray, dt: float) -> None:
        if dt == 0.0:
            return
        self._tick_dt += dt
        self._tick_predictions += 1
        if self._has_scale:
            u = u * self._odometry_scale
        pose = self._xv[:3]
        model = self.motion
        new_pose, G, V = motion_step(pose, u, dt, model)
        q, cx = self._step_noise(u, dt)
        noise = V @ q @ V.T + cx
        if self.method == "filterpy":
            n = self._dim
            F = np.eye(n)
            F[:3, :3] = G
            Qf = np.zeros((n, n))
            Qf[:3, :3] = noise
            proxy = _FilterpyPredict(self.x, self.P, F, Qf, lambda pose_, u_: motion_model(pose_, u_, dt, model))
            ExtendedKalmanFilter.predict(proxy, u)
            self.F = F
            self._store(proxy.x, proxy.P)
            return
        if self.linearization == "fej":
            # d pose' / d theta from the predicted positions of both ends (Huang et al. 2008)
            G = G.copy()
            G[0, 2] = -(new_pose[1] - self._fej_position[1])
            G[1, 2] = new_pose[0] - self._fej_position[0]
            self._fej_position = new_pose[:2].copy()
        P = self.P
        Prr = G @ P[:3, :3] @ G.T
        Prr += noise
        P[:3, :3] = 0.5 * (Prr + Prr.T)
        if self._dim > 3:
            P[:3, 3:] = G @ P[:3, 3:]
            P[3:, :3] = P[:3, 3:].T
        pose[:] = new_pose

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

        Observations applied without a :meth:`predict` since the last :meth:`end_tick` are a
        tick of their own, at the time of the previous one.
        """
        self._ensure_ok()
        z = self._check_observation(z)
        if self.known_correspondence and slot is None and landmark_id is None:
            raise EstimationError("known-correspondence mode needs the landmark id of every observation")
        if not self._tick_open:
            self._start_tick()
        return self._observe(z, landmark_id, slot)

    def innovation(self, z, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """Innovation ``y = z - h(x)`` (bearing wrapped) and its covariance ``S`` (2x2) of the
        observation ``z`` against landmark ``slot``, as the update would use them; the
        estimate is not changed. ``y^T S^-1 y`` is the observation's NIS."""
        self._ensure_ok()
        z = self._check_observation(z)
        n = self.n_landmarks
        if not 0 <= int(slot) < n:
            raise EstimationError(f"slot {slot} out of range for {n} landmarks")
        i, z_hat, _, _ = self._jacobian_parts(int(slot), self._xv)
        Hr, Hl = self._linearized_jacobians(int(slot))
        H = np.hstack([Hr, Hl])
        idx = np.array([0, 1, 2, i, i + 1])
        S = H @ self.P[np.ix_(idx, idx)] @ H.T + self.R
        return observation_residual(np.asarray(z, float), z_hat), 0.5 * (S + S.T)

    def _linearized_jacobians(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """``H_r``, ``H_l`` of landmark ``slot`` at the point the filter linearises at."""
        i = 3 + 2 * slot
        pose: np.ndarray | tuple[float, float, float]
        lm: np.ndarray | tuple[float, float]
        if self.linearization == "fej":
            pose = (self._fej_position[0], self._fej_position[1], 0.0)
            lm = self._fej_landmarks[slot]
        else:
            pose, lm = self._xv[:3], self._xv[i:i + 2]
        if (lm[0] - pose[0]) ** 2 + (lm[1] - pose[1]) ** 2 <= 1e-18:
            raise EstimationError(f"landmark {slot} linearization point coincides with the robot position")
        return observation_jacobians(pose, lm)

    def _distances(self, z: tuple[float, float]) -> np.ndarray:
        """Squared Mahalanobis distances of ``z`` to every landmark in the state."""
        if self._kernels is not None:
            return self._kernels.mahalanobis_state(self._xv, self.P, self._R, z[0], z[1])
        if self.linearization == "fej":
            return mahalanobis_linearized(self._xv[:3], self._xv[3:].reshape(-1, 2), self.P, self.R, z,
                                          self._fej_position, np.array(self._fej_landmarks).reshape(-1, 2))
        return mahalanobis_to_landmarks(self._xv[:3], self._xv[3:].reshape(-1, 2), self.P, self.R, z)

    def _observe_stamp(self, zs: list[tuple[float, float]], ids: list[int | None]) -> None:
        """Associate a tick's observations together (``association`` "exclusive" or "jcbb"),
        from the state before any of them, then apply them in order."""
        d2 = np.array([self._distances(z) for z in zs]).reshape(len(zs), self.n_landmarks)
        if self.association == "jcbb":
            joint = JointInnovation(self._xv, self.P, self.R, np.asarray(zs, float))
            decisions = jcbb(d2, joint, self.association_threshold, self.new_landmark_threshold)
        else:
            decisions = exclusive_nearest(d2, self.association_threshold, self.new_landmark_threshold)
        for z, landmark_id, decision in zip(zs, ids, decisions, strict=True):
            slot = {"update": decision.slot, "new": self.n_landmarks, "rejected": -1}[decision.kind]
            self._observe(z, landmark_id, slot, decision.d2)

    def _observe(self, z: tuple[float, float], landmark_id, slot, d2_decided: float = float("nan")) -> Association:
        n = self.n_landmarks
        if slot is not None:
            slot = int(slot)
            if slot < -1 or slot > n:
                raise EstimationError(f"slot {slot} out of range for {n} landmarks")
            kind = "rejected" if slot == -1 else ("new" if slot == n else "update")
            d2 = d2_decided
        elif self.known_correspondence:
            known = self._id_to_slot.get(int(landmark_id))
            kind, slot, d2 = ("new", n, float("nan")) if known is None else ("update", known, float("nan"))
        else:
            kind, slot, d2 = nearest_within_gate(self._distances(z), self.association_threshold,
                                                 self.new_landmark_threshold)
        lid = -1 if landmark_id is None else int(landmark_id)
        if kind == "new":
            self._augment(z)
            if landmark_id is not None:
                self._id_to_slot.setdefault(lid, slot)
            self.slot_ids.append(lid)
            result = Association(slot, "new", d2, landmark_id=lid)
        elif kind == "update":
            trace_k, nis = self._update(slot, z)
            result = Association(slot, "update", nis if math.isnan(d2) else d2, trace_k, nis, lid)
        else:
            result = Association(-1, "rejected", d2, landmark_id=lid)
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
        landmark = inverse_observation(pose, z)
        if self.linearization == "fej":
            # d landmark / d theta at the same points as the landmark's later measurement
            # Jacobians: the robot's predicted position and this first estimate
            Jr = Jr.copy()
            Jr[0, 2] = -(landmark[1] - self._fej_position[1])
            Jr[1, 2] = landmark[0] - self._fej_position[0]
        cross = Jr @ self.P[:3, :n]
        Pll = Jr @ self.P[:3, :3] @ Jr.T + Jz @ self.R @ Jz.T
        self._xbuf[n:n + 2, 0] = landmark
        self._Pbuf[n:n + 2, :n] = cross
        self._Pbuf[:n, n:n + 2] = cross.T
        self._Pbuf[n:n + 2, n:n + 2] = 0.5 * (Pll + Pll.T)
        self._dim = n + 2
        self._bind()
        self._fej_landmarks.append((float(self._xbuf[n, 0]), float(self._xbuf[n + 1, 0])))

    def _jacobian_parts(self, slot: int, x: np.ndarray):
        i = 3 + 2 * slot
        pose, lm = x[:3], x[i:i + 2]
        if (lm[0] - pose[0]) ** 2 + (lm[1] - pose[1]) ** 2 <= 1e-18:
            raise EstimationError(f"landmark {slot} estimate coincides with the robot position")
        Hr, Hl = observation_jacobians(pose, lm)
        return i, observation_model(pose, lm), Hr, Hl

    def _update(self, slot: int, z: np.ndarray | tuple[float, float]) -> tuple[float, float]:
        if self.method == "filterpy":
            return self._update_filterpy(slot, z)
        kernels = self._kernels
        if kernels is not None:
            info = self._update_info
            out = kernels.sparse_update(self._xv, self.P, self._R, slot, z[0], z[1], info)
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
        if self.linearization == "fej":
            (hx, hy), (hlx, hly) = self._fej_position.tolist(), self._fej_landmarks[slot]
            hdx, hdy = hlx - hx, hly - hy
            hq = hdx * hdx + hdy * hdy
            if hq <= 1e-18:
                raise EstimationError(f"landmark {slot} linearization point coincides with the robot position")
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

    def _update_filterpy(self, slot: int, z: np.ndarray | tuple[float, float]) -> tuple[float, float]:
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
        self._tick_open = False
        return TickSummary(tuple(self._tick_associations), float(self.tick_trace_K), trace_p, self.n_landmarks,
                           float(self._tick_dt), self._tick_predictions)

    def step(self, u, observations=(), landmark_ids=None, dt: float | None = None) -> TickSummary:
        """One tick: predict with odometry ``u`` over ``dt``, apply every observation, close the tick.

        Every input is validated before the estimate is touched, so a bad tick raises
        :class:`EstimationError` and leaves the filter as it was.

        Args:
            u: odometry ``(v, w)`` in m/s and rad/s.
            observations: ``(k, 2)`` ``(range, bearing)`` rows, applied in order (``[]`` or a
                ``(0, 2)`` array: none).
            landmark_ids: ``(k,)`` caller ids (needed in known-correspondence mode).
            dt: seconds since the previous tick (default :attr:`dt`); ``0`` applies the
                observations without a prediction (measurements sharing a timestamp).
        """
        self._ensure_ok()
        u, dt = self._check_control(u, dt)
        zs = self._observation_rows(observations)
        ids: list[int | None]
        if landmark_ids is not None:
            ids_arr = np.asarray(landmark_ids)
            if ids_arr.shape != (len(zs),):
                raise EstimationError(f"landmark_ids must have shape ({len(zs)},), one id per observation, "
                                      f"got {ids_arr.shape}")
            try:
                ids = [int(i) for i in ids_arr.tolist()]
            except (TypeError, ValueError):
                raise EstimationError(f"landmark_ids must be integers, got {ids_arr.tolist()}") from None
        elif self.known_correspondence and zs:
            raise EstimationError("known-correspondence mode needs the landmark id of every observation")
        else:
            ids = [None] * len(zs)
        self._start_tick()
        self._predict(u, dt)
        if len(zs) > 1 and self.association != "nn" and not self.known_correspondence:
            self._observe_stamp(zs, ids)
        else:
            for z, landmark_id in zip(zs, ids, strict=False):
                self._observe(z, landmark_id, None)
        return self.end_tick()

    def _observation_rows(self, observations) -> list[tuple[float, float]]:
        """Validated, wrapped ``(range, bearing)`` rows of a ``(k, 2)`` input."""
        try:
            zs = np.asarray(observations, dtype=float)
        except (TypeError, ValueError):
            raise EstimationError("observations must be a (k, 2) array of (range, bearing) rows") from None
        if zs.size == 0:
            return []
        if zs.ndim != 2 or zs.shape[1] != 2:
            raise EstimationError(f"observations must have shape (k, 2), one (range, bearing) row each, "
                                  f"got shape {zs.shape}")
        return self._check_observations(zs)

    def step_frame(self, frame, dt: float | None = None) -> TickSummary:
        """:meth:`step` on anything with ``odometry``, ``landmark_ranges``, ``landmark_bearings``
        and ``landmark_ids`` attributes (such as the world's ``SensorFrame``)."""
        ranges = np.asarray(frame.landmark_ranges, float).reshape(-1)
        zs = np.empty((ranges.shape[0], 2))
        zs[:, 0] = ranges
        zs[:, 1] = np.asarray(frame.landmark_bearings, float).reshape(-1)
        ids = np.asarray(frame.landmark_ids) if len(zs) else None
        return self.step(frame.odometry, zs, ids, dt)
