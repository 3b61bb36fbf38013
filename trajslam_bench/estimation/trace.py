"""Recording a filter run to ``.npz`` and replaying it offline.

Arrays of a trace (``T`` ticks, ``n_max`` landmarks, ``K`` observations):

==========================  =======================================================
``x_true``  (T, 3)          true pose after tick t (NaN when not given)
``odometry`` (T, 2)         the ``(v, w)`` given to tick t's predict (as reported,
                            before the filter's ``odometry_scale``)
``dt`` (T,)                 seconds tick t predicted over (0: no prediction, the
                            observations share the previous tick's time)
``t`` (T,)                  time of tick t: the recorder's ``t0`` plus the intervals so far
``obs_tick`` (K,)           tick of each observation, in application order
``obs_range``, ``obs_bearing``  the observation (bearing as applied, wrapped)
``obs_landmark`` (K,)       state slot after association (-1: rejected)
``obs_id`` (K,)             the caller's landmark id of the observation (-1: none given)
``x_est`` (T, 3 + 2 n_max)  estimate after tick t's predict and updates; NaN where a
                            landmark is not yet in the state
``p_diag`` (T, 3 + 2 n_max) diagonal of P, same layout
``P_pose`` (T, 3, 3)        robot block of P after tick t (for the pose NEES)
``landmarks_true`` (n_max, 2)  true position of the landmark behind each slot (NaN: unknown)
``slot_ids`` (n_max,)       the caller's id of the observation that created each slot
``dt_nominal``, ``Q``, ``R``, ``Cx``, ``slip`` the filter's noise (``Q``, ``Cx``, ``slip``
                            per step of ``dt_nominal``), ``odometry_scale`` (2,) its
                            odometry calibration, ``motion``, ``linearization``,
                            ``association_threshold``, ``new_landmark_threshold`` (NaN:
                            single threshold), ``association`` (the rule: ``nn``,
                            ``exclusive`` or ``jcbb``), ``x0``, ``P0`` (state before the
                            first predict)
==========================  =======================================================

:func:`load_trace` also reads traces written before ``dt`` became per tick (a scalar ``dt``,
no ``t``, ``obs_id``, ``P_pose``, ``slot_ids``, ``slip``, ``odometry_scale``, ``motion``,
``linearization``, ``dt_nominal``, ``new_landmark_threshold`` or ``association``): the missing arrays take
the values those runs had (``association``: ``nn``, the only rule there was).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from .association import CHI2_2DOF_9999
from .ekf_slam import EKFSLAM, EstimationError, TickSummary

__all__ = ["TraceRecorder", "load_trace", "replay", "rerun", "filter_from_trace", "TRACE_KEYS"]

TRACE_KEYS = ("x_true", "odometry", "dt", "t", "obs_tick", "obs_range", "obs_bearing", "obs_landmark", "obs_id",
              "x_est", "p_diag", "P_pose", "landmarks_true", "slot_ids", "dt_nominal", "Q", "R", "Cx", "slip",
              "odometry_scale", "motion", "linearization", "association_threshold", "new_landmark_threshold",
              "association", "x0", "P0")
#: keys every trace has had; the others are filled in by :func:`load_trace` when absent
_REQUIRED_KEYS = ("x_true", "odometry", "obs_tick", "obs_range", "obs_bearing", "obs_landmark", "x_est", "p_diag",
                  "landmarks_true", "dt", "Q", "R", "Cx", "association_threshold", "x0", "P0")


class TraceRecorder:
    """Runs (or watches) an :class:`EKFSLAM` tick by tick and records the trace.

    Besides the trace arrays it keeps, in memory, the pose covariance of every tick
    (:attr:`pose_covariances`) and the NIS of every update (:attr:`nis`) for
    :mod:`.consistency`.

    Args:
        ekf: the filter, in the state the run starts from.
        landmarks_true: ``(L, 2)`` true landmark positions, indexed by the ids given to
            :meth:`step`; used to fill ``landmarks_true``.
        t0: time of the state the run starts from (s); ``t`` counts from it.
    """

    def __init__(self, ekf: EKFSLAM, landmarks_true=None, t0: float = 0.0) -> None:
        self.ekf = ekf
        self.arena_landmarks = None if landmarks_true is None else np.asarray(landmarks_true, float).reshape(-1, 2)
        self.x0 = ekf.state
        self.P0 = ekf.covariance
        self.t0 = float(t0)
        self._x_true: list[np.ndarray] = []
        self._odometry: list[np.ndarray] = []
        self._dt: list[float] = []
        self._x_est: list[np.ndarray] = []
        self._p_diag: list[np.ndarray] = []
        self._obs_tick: list[int] = []
        self._obs_z: list[tuple[float, float]] = []
        self._obs_slot: list[int] = []
        self._obs_id: list[int] = []
        self.pose_covariances: list[np.ndarray] = []
        self.nis: list[float] = []
        self.trace_K: list[float] = []
        self.trace_P: list[float] = []

    def step(self, odometry, observations=(), landmark_ids=None, pose_true=None,
             dt: float | None = None) -> TickSummary:
        """Run one filter tick (:meth:`EKFSLAM.step`) and record it."""
        summary = self.ekf.step(odometry, observations, landmark_ids, dt)
        self.record(summary, odometry, observations, pose_true)
        return summary

    def step_frame(self, frame, dt: float | None = None) -> TickSummary:
        """:meth:`step` on a ``SensorFrame``-like object (uses ``pose_true`` for ``x_true``)."""
        summary = self.ekf.step_frame(frame, dt)
        zs = np.stack([np.asarray(frame.landmark_ranges, float), np.asarray(frame.landmark_bearings, float)], -1)
        self.record(summary, frame.odometry, zs, frame.pose_true)
        return summary

    def record(self, summary: TickSummary, odometry, observations, pose_true=None) -> None:
        """Record a tick the caller already ran on :attr:`ekf` (same observations, same order).

        The tick's interval comes from ``summary.dt``; a tick with more than one predict
        cannot be replayed and raises :class:`EstimationError`.
        """
        zs = np.asarray(observations, float).reshape(-1, 2)
        if zs.shape[0] != len(summary.associations):
            raise EstimationError("observations do not match the tick's associations")
        if summary.predictions > 1:
            raise EstimationError(f"a recorded tick has at most one predict, this one had {summary.predictions}")
        t = len(self._x_est)
        self._x_true.append(np.full(3, np.nan) if pose_true is None else np.asarray(pose_true, float)[:3])
        self._odometry.append(np.asarray(odometry, float).reshape(2))
        self._dt.append(float(summary.dt))
        for z, a in zip(zs, summary.associations, strict=False):
            self._obs_tick.append(t)
            self._obs_z.append((z[0], (z[1] + np.pi) % (2 * np.pi) - np.pi))
            self._obs_slot.append(a.slot)
            self._obs_id.append(a.landmark_id)
            if a.kind == "update":
                self.nis.append(a.nis)
        self._x_est.append(self.ekf.state)
        self._p_diag.append(np.diagonal(self.ekf.P).copy())
        self.pose_covariances.append(self.ekf.pose_covariance)
        self.trace_K.append(summary.trace_K)
        self.trace_P.append(summary.trace_P)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The trace as a dict of arrays (keys :data:`TRACE_KEYS`)."""
        ekf = self.ekf
        width = max([3 + 2 * ekf.n_landmarks, self.x0.size] + [r.size for r in self._x_est])
        n_max = (width - 3) // 2

        def pad(rows):
            out = np.full((len(rows), width), np.nan)
            for i, r in enumerate(rows):
                out[i, :r.size] = r
            return out

        slot_ids = np.full(n_max, -1, np.int64)
        slot_ids[:len(ekf.slot_ids)] = ekf.slot_ids[:n_max]
        lm_true = np.full((n_max, 2), np.nan)
        if self.arena_landmarks is not None:
            for slot, lid in enumerate(ekf.slot_ids):
                if 0 <= lid < len(self.arena_landmarks):
                    lm_true[slot] = self.arena_landmarks[lid]
        z = np.asarray(self._obs_z, float).reshape(-1, 2)
        dt = np.asarray(self._dt, float)
        return {
            "x_true": np.asarray(self._x_true, float).reshape(-1, 3),
            "odometry": np.asarray(self._odometry, float).reshape(-1, 2),
            "dt": dt,
            "t": self.t0 + np.cumsum(dt),
            "obs_tick": np.asarray(self._obs_tick, np.int64),
            "obs_range": z[:, 0].copy(),
            "obs_bearing": z[:, 1].copy(),
            "obs_landmark": np.asarray(self._obs_slot, np.int64),
            "obs_id": np.asarray(self._obs_id, np.int64),
            "x_est": pad(self._x_est),
            "p_diag": pad(self._p_diag),
            "P_pose": np.asarray(self.pose_covariances, float).reshape(-1, 3, 3),
            "landmarks_true": lm_true,
            "slot_ids": slot_ids,
            "dt_nominal": np.float64(ekf.dt),
            "Q": np.array(ekf.Q),
            "R": np.array(ekf.R),
            "Cx": np.array(ekf.Cx),
            "slip": np.array(ekf.slip),
            "odometry_scale": np.array(ekf.odometry_scale),
            "motion": np.str_(ekf.motion),
            "linearization": np.str_(ekf.linearization),
            "association_threshold": np.float64(ekf.association_threshold),
            "new_landmark_threshold": np.float64(np.nan if ekf.new_landmark_threshold is None
                                                 else ekf.new_landmark_threshold),
            "association": np.str_(ekf.association),
            "x0": self.x0.copy(),
            "P0": self.P0.copy(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the trace as a compressed ``.npz``."""
        # numpy's stub lets a ``**`` mapping reach ``allow_pickle``: the keys here are array names
        np.savez_compressed(path, **self.to_arrays())  # type: ignore[arg-type]


def load_trace(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trace written by :meth:`TraceRecorder.save`; checks every key is present.

    Traces of earlier versions (a scalar ``dt`` and fewer arrays) come back in the current
    layout, see the module docstring.
    """
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in _REQUIRED_KEYS if k not in data.files]
        if missing:
            raise EstimationError(f"{os.fspath(path)} is not a trace: missing {missing}")
        trace = {k: data[k] for k in data.files}
    return _complete(trace)


def _complete(trace: dict) -> dict:
    """Fill in the arrays a trace of an earlier layout lacks."""
    trace = dict(trace)
    T = trace["x_est"].shape[0]
    dt = np.asarray(trace["dt"], float)
    if dt.ndim == 0:
        trace.setdefault("dt_nominal", np.float64(dt))
        trace["dt"] = np.full(T, float(dt))
    trace.setdefault("dt_nominal", np.float64(trace["dt"][0] if T else 0.1))
    trace.setdefault("t", np.cumsum(trace["dt"]))
    trace.setdefault("obs_id", np.full(trace["obs_tick"].shape, -1, np.int64))
    trace.setdefault("P_pose", np.full((T, 3, 3), np.nan))
    trace.setdefault("slot_ids", np.full(trace["landmarks_true"].shape[0], -1, np.int64))
    trace.setdefault("slip", np.zeros((2, 2)))
    trace.setdefault("odometry_scale", np.ones(2))
    trace.setdefault("motion", np.str_("euler"))
    trace.setdefault("linearization", np.str_("standard"))
    trace.setdefault("new_landmark_threshold", np.float64(CHI2_2DOF_9999))
    trace.setdefault("association", np.str_("nn"))
    return trace


def filter_from_trace(trace: dict[str, np.ndarray], **options) -> EKFSLAM:
    """A filter with the trace's settings (its association rule included) and start state;
    ``options`` override any :class:`EKFSLAM` argument (``motion=``, ``linearization=``,
    ``association=``, ``Q=``, ``backend=``, ...)."""
    trace = _complete(trace)
    threshold = float(trace["new_landmark_threshold"])
    kwargs: dict[str, Any] = {"noise": None, "Q": trace["Q"], "R": trace["R"], "Cx": trace["Cx"], "slip": trace["slip"],
                  "odometry_scale": trace["odometry_scale"], "dt": float(trace["dt_nominal"]),
                  "motion": str(trace["motion"]),
                  "linearization": str(trace["linearization"]),
                  "association_threshold": float(trace["association_threshold"]),
                  "new_landmark_threshold": None if np.isnan(threshold) else threshold,
                  "association": str(trace["association"])}
    kwargs.update(options)
    if "Q_density" in options:
        kwargs.pop("Q")
    if "Cx_density" in options:
        kwargs.pop("Cx")
    ekf = EKFSLAM(**kwargs)
    ekf.set_state(trace["x0"], trace["P0"])
    return ekf


def _tick_bounds(trace) -> np.ndarray:
    T = trace["x_est"].shape[0]
    return np.searchsorted(trace["obs_tick"], np.arange(T + 1))


def replay(trace: dict[str, np.ndarray], method: str = "fast", backend: str = "auto",
           on_observation: Callable[[EKFSLAM, int], None] | None = None) -> dict[str, np.ndarray]:
    """Re-run the filter offline from a trace with the recorded associations and intervals.

    Returns ``{"x_est", "p_diag"}`` in the trace's layout; with the recording's ``method`` and
    ``backend`` (see :class:`EKFSLAM`) it reproduces the recorded arrays exactly, across
    methods or backends to round-off. ``on_observation(ekf, k)`` is called before
    observation ``k`` is applied (for diagnostics such as :func:`.consistency.true_nis`).
    """
    trace = _complete(trace)
    ekf = filter_from_trace(trace, method=method, backend=backend)
    T, width = trace["x_est"].shape
    x_est = np.full((T, width), np.nan)
    p_diag = np.full((T, width), np.nan)
    bounds = _tick_bounds(trace)
    for t in range(T):
        ekf.predict(trace["odometry"][t], float(trace["dt"][t]))
        for k in range(bounds[t], bounds[t + 1]):
            if on_observation is not None:
                on_observation(ekf, k)
            ekf.observe((trace["obs_range"][k], trace["obs_bearing"][k]), slot=int(trace["obs_landmark"][k]))
        ekf.end_tick()
        n = 3 + 2 * ekf.n_landmarks
        x_est[t, :n] = ekf.state
        p_diag[t, :n] = np.diagonal(ekf.P)
    return {"x_est": x_est, "p_diag": p_diag}


def rerun(trace: dict[str, np.ndarray], landmarks_true=None, known_correspondence: bool = False,
          **options) -> TraceRecorder:
    """Run another filter on a trace's data (odometry, intervals, observations, truth),
    associating by itself, and record it.

    For ablations: the same recorded inputs through a filter with other ``options`` (any
    :class:`EKFSLAM` argument). ``known_correspondence=True`` associates by the recorded
    ``obs_id``. ``landmarks_true`` ``(L, 2)`` indexed by id fills the new trace's
    ``landmarks_true``.
    """
    trace = _complete(trace)
    ekf = filter_from_trace(trace, known_correspondence=known_correspondence, **options)
    rec = TraceRecorder(ekf, landmarks_true, t0=float(trace["t"][0] - trace["dt"][0]) if len(trace["dt"]) else 0.0)
    bounds = _tick_bounds(trace)
    ids_all = trace["obs_id"]
    for t in range(trace["x_est"].shape[0]):
        sl = slice(bounds[t], bounds[t + 1])
        zs = np.stack([trace["obs_range"][sl], trace["obs_bearing"][sl]], -1)
        ids = ids_all[sl] if (known_correspondence or np.any(ids_all[sl] >= 0)) else None
        rec.step(trace["odometry"][t], zs, ids, trace["x_true"][t], dt=float(trace["dt"][t]))
    return rec
