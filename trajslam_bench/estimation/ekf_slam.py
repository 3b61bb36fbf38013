"""EKF-SLAM: unicycle predict, range-bearing correct, Mahalanobis association.

State ``X = [x, y, theta, l1x, l1y, ..., lnx, lny]`` and covariance ``P`` (thesis eq. 2.10,
2.11). One tick is :meth:`EKFSLAM.predict` with the tick's odometry over the tick's interval,
then :meth:`EKFSLAM.observe` for each observation in order, then :meth:`EKFSLAM.end_tick`;
:meth:`EKFSLAM.step` does the three. An interval of zero applies observations at the time
of the previous ones (no prediction); :class:`~trajslam_bench.estimation.StampedFilter`
feeds a log with its own timestamps.

This module is the front end: inputs, the noise model (:class:`~trajslam_bench.noise.FilterNoise`),
the association decision (:meth:`EKFSLAM.associate`) and the tick's bookkeeping. The
equations are in :mod:`.textbook` (the reference, on filterpy, to read first); the fast
versions that compute them in O(n) and O(n^2) are in :mod:`.corrections`, chosen by
``method=`` and ``backend=``.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NoReturn

import numpy as np

from ..noise import LINEARIZATIONS, FilterNoise, NoiseProfile, NoiseValue, get_profile
from .association import CHI2_2DOF_95, CHI2_2DOF_9999, Association, nearest_within_gate
from .corrections import Correction, innovation, make_correction
from .errors import EstimationError, NotPositiveDefiniteError, TickSummary
from .inputs import (checked_association, checked_control, checked_landmark_ids, checked_observation,
                     checked_observations, frame_observations)
from .models import MOTION_MODELS
from .stamp_association import StampDecision, decide_stamp
from .state import SlamState

__all__ = ["EKFSLAM", "EstimationError", "NotPositiveDefiniteError", "TickSummary"]

_value = partial(NoiseValue, error=EstimationError)  # a noise value, refused as an EstimationError


class EKFSLAM:
    """EKF-SLAM with a growing landmark map.

    ``x`` (column) and ``P`` are views of the first ``3 + 2n`` entries of pre-allocated
    buffers whose capacity doubles when full. Use :attr:`state`, :attr:`covariance`,
    :attr:`pose` and :attr:`landmarks` for copies, :meth:`set_state` to replace the estimate.

    Units: metres, radians, seconds; poses ``(x, y, theta)``, odometry ``(v, w)`` in m/s
    and rad/s, observations ``(range, bearing)`` in m and rad (bearing in the robot frame).

    Noise: :attr:`noise`, one :class:`~trajslam_bench.noise.FilterNoise` (see there for the
    units and the scaling with the interval), built from a profile (``noise=``) whose every
    value an explicit argument overrides; nothing is taken from a profile the caller did not
    name. Each value (``Q`` alias ``control_noise``, ``Q_density``, ``R``, ``Cx`` alias
    ``state_noise``, ``Cx_density``, ``slip``, ``odometry_scale``) is also an attribute that
    can be assigned; the arrays are read-only, so changing one in place raises.

    Args:
        x0: initial robot pose ``(x, y, theta)``.
        P0: initial ``3x3`` pose covariance (default zeros: the start pose defines the map frame).
        noise: a :class:`~trajslam_bench.noise.NoiseProfile` or its registry name; ``None``
            (default): give ``Q`` (or ``Q_density``) and ``R``; ``Cx`` and ``slip`` are then
            zero, ``odometry_scale`` ``(1, 1)``.
        Q, Q_density, R, Cx, Cx_density, slip, odometry_scale: the noise values of
            :meth:`FilterNoise.create <trajslam_bench.noise.FilterNoise.create>`: ``Q`` (or
            ``Q_density`` per second) the odometry noise on ``(v, w)``, ``R`` the observation
            noise, ``Cx`` (or ``Cx_density``) the additive pose noise, ``slip`` the odometry
            noise that grows with the motion, ``odometry_scale`` the calibration ``(s_v, s_w)``
            (a predict with odometry ``(v, w)`` uses ``(s_v v, s_w w)``).
        dt: nominal interval in seconds: the default of :meth:`predict` and :meth:`step`, and
            the step ``Q`` and ``Cx`` refer to.
        motion: unicycle integration, ``"euler"`` (thesis eq. 2.15), ``"midpoint"`` or ``"arc"``
            (exact for constant ``(v, w)``); see :data:`~.models.MOTION_MODELS`. Default: the
            profile's, ``"arc"`` without one.
        linearization: ``"standard"``, ``"fej"`` (first estimates, :mod:`.corrections`; numpy,
            ``method="fast"``) or ``"invariant"`` (:mod:`.invariant`). Default: the profile's.
        association_threshold: chi-square gate on the squared Mahalanobis distance.
        new_landmark_threshold: squared distance from which an unmatched observation becomes a
            new landmark; between the two thresholds it is rejected. ``None`` (or the gate's
            value): the thesis's single-threshold rule, every observation is used.
        known_correspondence: associate by the caller's landmark id instead of by distance.
        association: otherwise ``"nn"`` (default: each observation on its own, nearest within
            the gate), ``"exclusive"`` or ``"jcbb"`` (a tick's together; :mod:`.stamp_association`).
        method: ``"fast"`` (sparse, default) or ``"filterpy"`` (the dense textbook EKF of
            :mod:`.textbook` on filterpy, for cross-checking).
        backend: the fast method's kernels: ``"numba"`` (compiled; raises if numba is not
            importable), ``"numpy"`` or ``"auto"`` (numba when importable). The version in use
            is :attr:`backend` (``"filterpy"`` with that method).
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

    _noise: FilterNoise
    _R: np.ndarray
    Q = control_noise = _value("Q", "Odometry noise ``2x2`` on ``(v, w)`` per step of :attr:`dt`.")
    Q_density = _value("Q_density", ":attr:`Q` per second, ``Q dt``.")
    R = _value("R", "Observation noise ``2x2`` on ``(range, bearing)``.")
    Cx = state_noise = _value("Cx", "Additive pose noise ``3x3`` per step of :attr:`dt`.")
    Cx_density = _value("Cx_density", ":attr:`Cx` per second, ``Cx / dt``.")
    slip = _value("slip", "2x2 ``A``: a predict adds ``A @ (|v|, |w|)`` to the diagonal of ``Q``.")
    odometry_scale = _value("odometry_scale", "``(s_v, s_w)``: a predict moves by ``(s_v v, s_w w)``.")

    def __init__(self, x0=(0.0, 0.0, 0.0), P0=None, *, noise: str | NoiseProfile | None = None,
                 Q=None, R=None, Cx=None, Q_density=None, Cx_density=None, slip=None, dt: float = 0.1,
                 motion: str | None = None, odometry_scale=None, linearization: str | None = None,
                 association_threshold: float = CHI2_2DOF_95,
                 new_landmark_threshold: float | None = CHI2_2DOF_9999,
                 known_correspondence: bool = False, association: str = "nn", method: str = "fast",
                 backend: str = "auto",
                 capacity: int = 32, max_landmarks: int | None = None, pd_check: str = "diagonal",
                 max_bearing: float = 2.0 * math.pi) -> None:
        try:
            profile = get_profile(noise) if noise is not None else None
            self.noise = FilterNoise.create(dt, profile=profile, Q=Q, R=R, Cx=Cx, Q_density=Q_density,
                                            Cx_density=Cx_density, slip=slip, odometry_scale=odometry_scale)
        except (KeyError, ValueError) as exc:
            raise EstimationError(str(exc.args[0])) from None
        self.profile_name = profile.name if profile is not None else None
        motion = ("arc" if profile is None else profile.motion) if motion is None else motion
        if motion not in MOTION_MODELS:
            raise EstimationError(f"motion must be one of {MOTION_MODELS}, got {motion!r}")
        self.motion = motion
        linearization = linearization or ("standard" if profile is None else profile.linearization)
        if linearization not in LINEARIZATIONS:
            raise EstimationError(f"linearization must be one of {LINEARIZATIONS}, got {linearization!r}")
        self.linearization = linearization
        self.association, self.association_threshold, self.new_landmark_threshold = checked_association(
            association, association_threshold, new_landmark_threshold)
        self.known_correspondence = bool(known_correspondence)
        self.method = method
        self.correction: Correction = make_correction(method, backend, linearization)
        if pd_check not in ("diagonal", "cholesky", "none"):
            raise EstimationError(f"pd_check must be 'diagonal', 'cholesky' or 'none', got {pd_check!r}")
        self.pd_check = pd_check
        self.max_landmarks = max_landmarks
        self.max_bearing = float(max_bearing)
        self._capacity = max(int(capacity), 1)
        self.reset(x0, P0)

    # ------------------------------------------------------------------ state
    def reset(self, x0=(0.0, 0.0, 0.0), P0=None) -> None:
        """Forget the map; start again from pose ``x0`` with pose covariance ``P0``."""
        self._state = SlamState.at_pose(x0, P0, self._capacity)
        self.x0, self.P0 = self._state.xv.copy(), self._state.P.copy()
        self._id_to_slot: dict[int, int] = {}
        self.slot_ids: list[int] = []
        self._failed: str | None = None
        self._start_tick()
        self._tick_open = False
        self.correction.rebase(self._state)

    def set_state(self, x, P) -> None:
        """Replace state and covariance (``3 + 2n`` entries); validates shape, symmetry, PSD.

        The slots keep their :attr:`slot_ids` where there are as many; with
        ``linearization="fej"`` the new estimate becomes the first estimate of every entry.
        """
        self._state.replace(x, P)
        self._failed = None
        self.correction.rebase(self._state)

    @property
    def noise(self) -> FilterNoise:
        """The noise model (per step of :attr:`dt`); assign another to change it."""
        return self._noise

    @noise.setter
    def noise(self, value: FilterNoise) -> None:
        if not isinstance(value, FilterNoise):
            raise EstimationError(f"noise must be a FilterNoise, got {type(value).__name__}")
        if "_noise" in self.__dict__ and value.dt != self._noise.dt:
            value = value.at_step(self._noise.dt)
        if "_noise" not in self.__dict__ or value.R is not self._noise.R:
            # a writable C-contiguous copy: the only kind the compiled kernels take
            self._R = np.array(value.R, order="C")
        self._noise = value

    @property
    def dt(self) -> float:
        """Nominal interval (s): the default of :meth:`predict` / :meth:`step` and the step
        :attr:`Q` and :attr:`Cx` refer to. Assigning it keeps the noise densities."""
        return self._noise.dt

    @dt.setter
    def dt(self, value) -> None:
        try:
            self._noise = self._noise.at_step(value)
        except ValueError as exc:
            raise EstimationError(str(exc)) from None

    @property
    def backend(self) -> str:
        """The version computing the filter: ``"numba"``, ``"numpy"`` or ``"filterpy"``."""
        return self.correction.name

    def step_noise(self, u, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, Cx)`` a predict with odometry ``u`` over ``dt`` (default :attr:`dt`) uses
        (the slip noise at the corrected odometry, see :attr:`odometry_scale`)."""
        u, dt = checked_control(u, dt, self._noise.dt)
        return self._noise.step_noise(self._noise.corrected(u), dt)

    def corrected_odometry(self, u) -> np.ndarray:
        """The ``(v, w)`` a predict with odometry ``u`` moves by: ``u`` times :attr:`odometry_scale`."""
        return self._noise.corrected(np.asarray(u, dtype=float).reshape(-1))

    # ------------------------------------------------------------------ read-only views
    x = property(lambda self: self._state.x, doc="``(3 + 2n, 1)`` view of the state (a column).")
    P = property(lambda self: self._state.P, doc="View of the covariance ``P``.")
    K = property(lambda self: self.correction.K, doc="Gain of the last update.")
    S = property(lambda self: self.correction.S, doc="Innovation covariance of the last update.")
    SI = property(lambda self: self.correction.SI, doc="Inverse of :attr:`S`.")
    y = property(lambda self: self.correction.y, doc="Innovation of the last update.")
    n_landmarks = property(lambda self: self._state.n_landmarks, doc="Landmarks currently in the state.")
    state = property(lambda self: self._state.xv.copy(), doc="Copy of ``X`` as a flat ``(3 + 2n,)`` array.")
    covariance = property(lambda self: self._state.P.copy(), doc="Copy of ``P``.")
    pose = property(lambda self: self._state.xv[:3].copy(), doc="Copy of the pose estimate ``(x, y, theta)``.")
    pose_covariance = property(lambda self: self._state.P[:3, :3].copy(), doc="Copy of the robot block of ``P``.")
    landmarks = property(lambda self: self._state.xv[3:].reshape(-1, 2).copy(), doc="Copy of the ``(n, 2)`` map.")
    trace_P = property(lambda self: float(np.trace(self._state.P)), doc="``trace(P)`` of the current estimate.")

    def slot_of(self, landmark_id: int) -> int | None:
        """State slot of a caller's landmark id (known-correspondence mode), or ``None``."""
        return self._id_to_slot.get(int(landmark_id))

    def _ensure_ok(self) -> None:
        if self._failed is not None:
            raise EstimationError(f"the filter failed earlier ({self._failed}); call reset() or set_state()")

    def _fail(self, message: str) -> NoReturn:
        self._failed = message
        raise NotPositiveDefiniteError(message)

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
        u, dt = checked_control(u, dt, self._noise.dt)
        self._start_tick()
        self._predict(u, dt)

    def _predict(self, u: np.ndarray, dt: float) -> None:
        if dt == 0.0:
            return
        self._tick_dt += dt
        self._tick_predictions += 1
        noise = self._noise
        if noise.has_scale:
            u = u * noise.odometry_scale
        q, cx = noise.step_noise(u, dt)
        self.correction.predict(self._state, u, dt, q, cx, self.motion)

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
        z = checked_observation(z, self.max_bearing)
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
        z = checked_observation(z, self.max_bearing)
        n, slot = self.n_landmarks, int(slot)
        if not 0 <= slot < n:
            raise EstimationError(f"slot {slot} out of range for {n} landmarks")
        return innovation(self.correction, self._state, self.noise.R, z, slot)

    def associate(self, z: tuple[float, float], landmark_id: int | None, slot: int | None) -> tuple[str, int, float]:
        """The association decision for one observation: ``(kind, slot, d2)`` with kind
        ``"update"`` (of ``slot``), ``"new"`` (``slot`` = the new landmark's) or ``"rejected"``.

        A forced ``slot`` is taken as given, known correspondence maps the caller's id to its
        slot, and otherwise the nearest landmark by Mahalanobis distance within the gate is
        chosen (:func:`~.association.nearest_within_gate`); the tick's earlier decisions are in
        ``_tick_associations``. ``d2`` is ``nan`` where no distance was computed.
        """
        n = self._state.n_landmarks
        if slot is not None:
            slot = int(slot)
            if slot < -1 or slot > n:
                raise EstimationError(f"slot {slot} out of range for {n} landmarks")
            return ("rejected" if slot == -1 else ("new" if slot == n else "update")), slot, float("nan")
        if self.known_correspondence:
            known = self._id_to_slot.get(int(landmark_id))  # type: ignore[arg-type]
            return ("new", n, float("nan")) if known is None else ("update", known, float("nan"))
        d2s = self.correction.distances(self._state, self._R, z)
        return nearest_within_gate(d2s, self.association_threshold, self.new_landmark_threshold)

    def _observe(self, z: tuple[float, float], landmark_id, slot, decided: StampDecision | None = None) -> Association:
        # a decision made with the tick's other observations is applied as it is
        kind, slot, d2 = self.associate(z, landmark_id, slot) if decided is None else decided.applied(self.n_landmarks)
        lid = -1 if landmark_id is None else int(landmark_id)
        if kind == "new":
            if self.max_landmarks is not None and self._state.n_landmarks >= self.max_landmarks:
                raise EstimationError(f"the map is full ({self.max_landmarks} landmarks)")
            self.correction.add_landmark(self._state, self._R, z)
            if landmark_id is not None:
                self._id_to_slot.setdefault(lid, slot)
            self.slot_ids.append(lid)
            result = Association(slot, "new", d2, landmark_id=lid)
        elif kind == "update":
            try:
                trace_k, nis = self.correction.update(self._state, self._R, slot, z)
            except NotPositiveDefiniteError as exc:
                self._fail(str(exc))
            self.tick_trace_K += trace_k
            result = Association(slot, "update", nis if math.isnan(d2) else d2, trace_k, nis, lid)
        else:
            result = Association(-1, "rejected", d2, landmark_id=lid)
        self._tick_associations.append(result)
        return result

    # ------------------------------------------------------------------ tick
    def end_tick(self) -> TickSummary:
        """Close the tick: check the covariance and summarise the tick's updates.

        Raises:
            NotPositiveDefiniteError: a variance is negative or something is not finite
                (``pd_check="diagonal"``), or the Cholesky factorisation fails
                (``pd_check="cholesky"``). The filter then refuses to continue until reset.
        """
        self._ensure_ok()
        trace_p, problem = self._state.check(self.pd_check)
        if problem is not None:
            self._fail(problem)
        self._tick_open = False
        return TickSummary(tuple(self._tick_associations), float(self.tick_trace_K), trace_p, self._state.n_landmarks,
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
        u, dt = checked_control(u, dt, self._noise.dt)
        zs = checked_observations(observations, self.max_bearing)
        ids = checked_landmark_ids(landmark_ids, len(zs), self.known_correspondence)
        self._start_tick()
        self._predict(u, dt)
        together = len(zs) > 1 and self.association != "nn" and not self.known_correspondence
        decided = decide_stamp(self.association, self.correction, self._state, self._R, zs, self.association_threshold,
                               self.new_landmark_threshold) if together else [None] * len(zs)
        for z, landmark_id, decision in zip(zs, ids, decided, strict=False):
            self._observe(z, landmark_id, None, decision)
        return self.end_tick()

    def step_frame(self, frame, dt: float | None = None) -> TickSummary:
        """:meth:`step` on anything with ``odometry``, ``landmark_ranges``, ``landmark_bearings``
        and ``landmark_ids`` attributes (such as the world's ``SensorFrame``)."""
        return self.step(frame.odometry, *frame_observations(frame), dt)
