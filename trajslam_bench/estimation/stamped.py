"""Feeding the filter a time-stamped stream: odometry and measurements at their own stamps.

A robot's log does not come in ticks: odometry arrives at its rate (often about 100 Hz, with
jitter and gaps), landmark measurements at their own stamps, often several at one stamp.
:class:`StampedFilter` keeps the filter's time and the last odometry and turns each stamp
into one filter tick:

* ``odometry(t, v, w)``: predict from the filter's time to ``t`` with the velocity held
  since the previous odometry (zero-order hold), then hold ``(v, w)`` from ``t`` on;
* ``measurements(t, z, ids)``: predict to ``t`` with the held velocity, then apply every
  ``(range, bearing)`` row of ``z`` at ``t``; rows sharing a stamp are one call (one
  prediction, several updates), and a stamp equal to the filter's time predicts nothing;
* ``advance(t)``: predict to ``t`` only.

The process noise of each prediction scales with its interval (see
:class:`~trajslam_bench.estimation.EKFSLAM`), so the covariance does not depend on how
often odometry arrives. Stamps must not decrease; a stamp before the filter's time, a
measurement before the first odometry, or anything non-finite raises
:class:`~trajslam_bench.estimation.EstimationError` before the estimate is touched.
"""

from __future__ import annotations

import math

import numpy as np

from .ekf_slam import EKFSLAM, EstimationError, TickSummary

__all__ = ["StampedFilter"]


class StampedFilter:
    """An :class:`EKFSLAM` driven by timestamps instead of fixed ticks.

    Args:
        ekf: the filter, holding the estimate at time ``t0``.
        t0: time of that estimate (s); ``None``: the stamp of the first :meth:`odometry`.
        recorder: optional :class:`~trajslam_bench.estimation.TraceRecorder` of ``ekf``; every
            tick is recorded (its ``t0`` should be this one).

    Attributes:
        time: the time of the estimate (s); ``None`` before the first odometry when no
            ``t0`` was given.
        velocity: the held odometry ``(v, w)``, ``None`` before the first odometry.
    """

    def __init__(self, ekf: EKFSLAM, t0: float | None = None, recorder=None) -> None:
        self.ekf = ekf
        self.time = None if t0 is None else self._check_time(t0, "t0")
        self.velocity: np.ndarray | None = None
        self.recorder = recorder

    @staticmethod
    def _check_time(t, name: str = "t") -> float:
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise EstimationError(f"timestamp {name} must be a number of seconds, got {t!r}") from None
        if not math.isfinite(t):
            raise EstimationError(f"timestamp {name} must be finite, got {t}")
        return t

    def _interval(self, t) -> tuple[float, float]:
        t = self._check_time(t)
        if self.time is not None and t < self.time:
            raise EstimationError(f"timestamp {t!r} is before the filter's time {self.time!r} "
                                  f"(timestamps must not go backwards)")
        return t, 0.0 if self.time is None else t - self.time

    def _tick(self, t: float, dt: float, observations, landmark_ids, pose_true) -> TickSummary:
        u = np.zeros(2) if self.velocity is None else self.velocity
        summary = self.ekf.step(u, observations, landmark_ids, dt=dt)
        self.time = t
        if self.recorder is not None:
            self.recorder.record(summary, u, np.asarray(observations, float).reshape(-1, 2), pose_true)
        return summary

    def odometry(self, t, v: float, w: float, pose_true=None) -> TickSummary | None:
        """Odometry ``(v, w)`` (m/s, rad/s) measured at ``t``: predict to ``t`` with the held
        velocity, then hold this one. Returns the prediction's tick (``None`` when ``t`` is
        the filter's time or the first odometry starts the clock)."""
        t, dt = self._interval(t)
        u = np.array([v, w], dtype=float).reshape(-1)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise EstimationError(f"odometry at t={t!r} must be two finite numbers (v, w), got {(v, w)!r}")
        summary = None
        if self.time is None:
            self.time = t
        elif dt > 0 and self.velocity is not None:
            summary = self._tick(t, dt, np.empty((0, 2)), None, pose_true)
        elif dt > 0:
            raise EstimationError(f"odometry at t={t!r}: no velocity is known between t0={self.time!r} and t "
                                  f"(the first odometry must be stamped t0)")
        self.velocity = u
        return summary

    def measurements(self, t, observations, landmark_ids=None, pose_true=None) -> TickSummary:
        """Apply the ``(k, 2)`` ``(range, bearing)`` rows measured at ``t`` (one tick: a
        prediction to ``t``, none when ``t`` is the filter's time, then the updates)."""
        t, dt = self._interval(t)
        if self.velocity is None:
            raise EstimationError(f"measurements at t={t!r} come before the first odometry: no velocity is known")
        return self._tick(t, dt, observations, landmark_ids, pose_true)

    def advance(self, t, pose_true=None) -> TickSummary:
        """Predict to ``t`` with the held velocity, without measurements."""
        t, dt = self._interval(t)
        if self.velocity is None:
            raise EstimationError(f"advance to t={t!r} before the first odometry: no velocity is known")
        return self._tick(t, dt, np.empty((0, 2)), None, pose_true)
