"""Recording a filter run to ``.npz`` and replaying it offline.

Arrays of a trace (``T`` ticks, ``n_max`` landmarks, ``K`` observations):

==========================  =======================================================
``x_true``  (T, 3)          true pose after tick t (NaN when not given)
``odometry`` (T, 2)         the ``(v, w)`` given to tick t's predict
``obs_tick`` (K,)           tick of each observation, in application order
``obs_range``, ``obs_bearing``  the observation (bearing as applied, wrapped)
``obs_landmark`` (K,)       state slot after association (-1: rejected)
``x_est`` (T, 3 + 2 n_max)  estimate after tick t's predict and updates; NaN where a
                            landmark is not yet in the state
``p_diag`` (T, 3 + 2 n_max) diagonal of P, same layout
``landmarks_true`` (n_max, 2)  true position of the landmark behind each slot (NaN: unknown)
``dt``, ``Q``, ``R``, ``Cx``, ``association_threshold``, ``x0``, ``P0`` (state before the first
predict)
==========================  =======================================================
"""

from __future__ import annotations

import os

import numpy as np

from .ekf_slam import EKFSLAM, EstimationError, TickSummary

__all__ = ["TraceRecorder", "load_trace", "replay", "TRACE_KEYS"]

TRACE_KEYS = ("x_true", "odometry", "obs_tick", "obs_range", "obs_bearing", "obs_landmark", "x_est", "p_diag",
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
    """

    def __init__(self, ekf: EKFSLAM, landmarks_true=None) -> None:
        self.ekf = ekf
        self.arena_landmarks = None if landmarks_true is None else np.asarray(landmarks_true, float).reshape(-1, 2)
        self.x0 = ekf.state
        self.P0 = ekf.covariance
        self._x_true, self._odometry, self._x_est, self._p_diag = [], [], [], []
        self._obs_tick, self._obs_z, self._obs_slot = [], [], []
        self.pose_covariances: list[np.ndarray] = []
        self.nis: list[float] = []
        self.trace_K: list[float] = []
        self.trace_P: list[float] = []

    def step(self, odometry, observations=(), landmark_ids=None, pose_true=None) -> TickSummary:
        """Run one filter tick (:meth:`EKFSLAM.step`) and record it."""
        summary = self.ekf.step(odometry, observations, landmark_ids)
        self.record(summary, odometry, observations, pose_true)
        return summary

    def step_frame(self, frame) -> TickSummary:
        """:meth:`step` on a ``SensorFrame``-like object (uses ``pose_true`` for ``x_true``)."""
        summary = self.ekf.step_frame(frame)
        zs = np.stack([np.asarray(frame.landmark_ranges, float), np.asarray(frame.landmark_bearings, float)], -1)
        self.record(summary, frame.odometry, zs, frame.pose_true)
        return summary

    def record(self, summary: TickSummary, odometry, observations, pose_true=None) -> None:
        """Record a tick the caller already ran on :attr:`ekf` (same observations, same order)."""
        zs = np.asarray(observations, float).reshape(-1, 2)
        if zs.shape[0] != len(summary.associations):
            raise EstimationError("observations do not match the tick's associations")
        t = len(self._x_est)
        self._x_true.append(np.full(3, np.nan) if pose_true is None else np.asarray(pose_true, float)[:3])
        self._odometry.append(np.asarray(odometry, float).reshape(2))
        for z, a in zip(zs, summary.associations):
            self._obs_tick.append(t)
            self._obs_z.append((z[0], (z[1] + np.pi) % (2 * np.pi) - np.pi))
            self._obs_slot.append(a.slot)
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

        lm_true = np.full((n_max, 2), np.nan)
        if self.arena_landmarks is not None:
            for slot, lid in enumerate(ekf.slot_ids):
                if 0 <= lid < len(self.arena_landmarks):
                    lm_true[slot] = self.arena_landmarks[lid]
        z = np.asarray(self._obs_z, float).reshape(-1, 2)
        return {
            "x_true": np.asarray(self._x_true, float).reshape(-1, 3),
            "odometry": np.asarray(self._odometry, float).reshape(-1, 2),
            "obs_tick": np.asarray(self._obs_tick, np.int64),
            "obs_range": z[:, 0].copy(),
            "obs_bearing": z[:, 1].copy(),
            "obs_landmark": np.asarray(self._obs_slot, np.int64),
            "x_est": pad(self._x_est),
            "p_diag": pad(self._p_diag),
            "landmarks_true": lm_true,
            "dt": np.float64(ekf.dt),
            "Q": ekf.control_noise.copy(),
            "R": ekf.R.copy(),
            "Cx": ekf.state_noise.copy(),
            "association_threshold": np.float64(ekf.association_threshold),
            "x0": self.x0.copy(),
            "P0": self.P0.copy(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the trace as a compressed ``.npz``."""
        np.savez_compressed(path, **self.to_arrays())


def load_trace(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trace written by :meth:`TraceRecorder.save`; checks every key is present."""
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in TRACE_KEYS if k not in data.files]
        if missing:
            raise EstimationError(f"{os.fspath(path)} is not a trace: missing {missing}")
        return {k: data[k] for k in data.files}


def replay(trace: dict[str, np.ndarray], method: str = "fast", backend: str = "auto") -> dict[str, np.ndarray]:
    """Re-run the filter offline from a trace with the recorded associations.

    Returns ``{"x_est", "p_diag"}`` in the trace's layout; with the recording's ``method`` and
    ``backend`` (see :class:`EKFSLAM`) it reproduces the recorded arrays exactly, across
    methods or backends to round-off.
    """
    ekf = EKFSLAM(noise=None, Q=trace["Q"], R=trace["R"], Cx=trace["Cx"], dt=float(trace["dt"]),
                  association_threshold=float(trace["association_threshold"]), method=method, backend=backend)
    ekf.set_state(trace["x0"], trace["P0"])
    T, width = trace["x_est"].shape
    x_est = np.full((T, width), np.nan)
    p_diag = np.full((T, width), np.nan)
    ticks = trace["obs_tick"]
    bounds = np.searchsorted(ticks, np.arange(T + 1))
    for t in range(T):
        ekf.predict(trace["odometry"][t])
        for k in range(bounds[t], bounds[t + 1]):
            ekf.observe((trace["obs_range"][k], trace["obs_bearing"][k]), slot=int(trace["obs_landmark"][k]))
        ekf.end_tick()
        n = 3 + 2 * ekf.n_landmarks
        x_est[t, :n] = ekf._xv
        p_diag[t, :n] = np.diagonal(ekf.P)
    return {"x_est": x_est, "p_diag": p_diag}
