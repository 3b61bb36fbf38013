"""Validation of the filter's inputs: odometry, intervals, observations, landmark ids.

Every check runs before the estimate is touched, so a bad tick raises
:class:`~.errors.EstimationError` and leaves the filter as it was. Pure-Python checks on
plain floats: numpy's per-call overhead would cost more than a tick's arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import EstimationError
from .stamp_association import ASSOCIATIONS

__all__ = ["checked_association", "checked_control", "checked_observation", "checked_observations",
           "checked_landmark_ids", "frame_observations"]

_TWO_PI = 2.0 * math.pi


def checked_association(association: str, gate: float, new_landmark: float | None) -> tuple[str, float, float | None]:
    """``(association, gate, new_landmark)`` checked: a known rule, a gate > 0, a new-landmark
    threshold that is ``None`` or at least the gate."""
    if association not in ASSOCIATIONS:
        raise EstimationError(f"association must be one of {ASSOCIATIONS}, got {association!r}")
    if not gate > 0:
        raise EstimationError("association_threshold must be > 0")
    new = None if new_landmark is None else float(new_landmark)
    if new is not None and new < gate:
        raise EstimationError("new_landmark_threshold must be >= association_threshold")
    return association, float(gate), new


def checked_control(u, dt, default_dt: float) -> tuple[np.ndarray, float]:
    """Odometry ``(v, w)`` as a ``(2,)`` array and the interval (``None``: ``default_dt``)."""
    u = np.asarray(u, dtype=float).reshape(-1)
    if u.shape != (2,):
        raise EstimationError(f"odometry must be (v, w), got shape {u.shape}")
    v, w = u.tolist()
    if not (math.isfinite(v) and math.isfinite(w)):
        raise EstimationError(f"odometry must be finite, got {u}")
    if dt is None:
        return u, default_dt
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise EstimationError(f"the interval dt must be a number of seconds, got {dt!r}") from None
    if not math.isfinite(dt):
        raise EstimationError(f"the interval dt must be finite, got {dt}")
    if dt < 0:
        raise EstimationError(f"the interval dt must be >= 0 (a negative interval: time going backwards), got {dt}")
    return u, dt


def checked_observation(z, max_bearing: float) -> tuple[float, float]:
    """One ``(range, bearing)``: finite, range > 0, ``|bearing| <= max_bearing``; the bearing
    wrapped to ``[-pi, pi)``."""
    z = np.asarray(z, dtype=float).reshape(-1)
    if z.shape != (2,):
        raise EstimationError(f"an observation is (range, bearing), got shape {z.shape}")
    r, b = float(z[0]), float(z[1])
    if not (math.isfinite(r) and math.isfinite(b)):
        raise EstimationError(f"observation must be finite, got {z}")
    if not r > 0.0:
        raise EstimationError(f"observed range must be > 0, got {r}")
    if abs(b) > max_bearing:
        raise EstimationError(f"bearing {b} is far outside [-pi, pi) (|b| > {max_bearing})")
    return r, (b + math.pi) % _TWO_PI - math.pi


def checked_observations(observations, max_bearing: float) -> list[tuple[float, float]]:
    """:func:`checked_observation` of every row of a ``(k, 2)`` input (``[]`` or ``(0, 2)``:
    none)."""
    try:
        zs = np.asarray(observations, dtype=float)
    except (TypeError, ValueError):
        raise EstimationError("observations must be a (k, 2) array of (range, bearing) rows") from None
    if zs.size == 0:
        return []
    if zs.ndim != 2 or zs.shape[1] != 2:
        raise EstimationError(f"observations must have shape (k, 2), one (range, bearing) row each, "
                              f"got shape {zs.shape}")
    checked = []
    for r, b in zs.tolist():
        if not (math.isfinite(r) and math.isfinite(b) and r > 0.0 and abs(b) <= max_bearing):
            checked_observation((r, b), max_bearing)  # raises with the specific message
        checked.append((r, (b + math.pi) % _TWO_PI - math.pi))
    return checked


def checked_landmark_ids(landmark_ids, k: int, required: bool) -> list[int | None]:
    """One integer id per observation (``None``: unknown, refused when ``required`` and
    there are observations)."""
    if landmark_ids is not None:
        ids_arr = np.asarray(landmark_ids)
        if ids_arr.shape != (k,):
            raise EstimationError(f"landmark_ids must have shape ({k},), one id per observation, "
                                  f"got {ids_arr.shape}")
        try:
            return [int(i) for i in ids_arr.tolist()]
        except (TypeError, ValueError):
            raise EstimationError(f"landmark_ids must be integers, got {ids_arr.tolist()}") from None
    if required and k:
        raise EstimationError("known-correspondence mode needs the landmark id of every observation")
    return [None] * k


def frame_observations(frame) -> tuple[np.ndarray, np.ndarray | None]:
    """``(k, 2)`` observations and ``(k,)`` ids (``None`` when ``k = 0``) of anything with
    ``landmark_ranges``, ``landmark_bearings`` and ``landmark_ids`` (a ``SensorFrame``)."""
    ranges = np.asarray(frame.landmark_ranges, float).reshape(-1)
    zs = np.empty((ranges.shape[0], 2))
    zs[:, 0] = ranges
    zs[:, 1] = np.asarray(frame.landmark_bearings, float).reshape(-1)
    return zs, (np.asarray(frame.landmark_ids) if len(zs) else None)
