"""The ``info`` dictionaries of both environments, with one fixed schema.

Gymnasium's vector environments stack every info key of their sub-environments into one
array per key, typed by the first value they see. A key that holds an int in one
sub-environment and ``None`` in another (a predicted collision that happens in one and not
the other) cannot be stacked, so every key here has the same type and shape at every step of
every environment, and "none" is a sentinel: ``-1`` for an index, ``nan`` for a number or a
point, ``""`` for a string, ``False`` for a flag, ``0`` for a count.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np

from trajslam_bench.envs.episode import TrajectoryResult

__all__ = ["NO_INDEX", "predicted_collision_info", "trajectory_info", "sensing_info", "text"]

NO_INDEX = -1
"""The sentinel of an index that does not exist (no contact, no trajectory)."""

_FLOATS = ("rmse_position", "rmse_orientation", "rmse_landmarks", "sum_trace_K", "sum_trace_P", "target_error")
_INTS = ("steps", "landmarks_discovered", "new_landmarks", "turn_ticks", "backoff_ticks")


def text(value: str | None) -> str:
    """A string info value: ``""`` for ``None``."""
    return "" if value is None else str(value)


def predicted_collision_info(predicted: Mapping[str, Any] | None, end: np.ndarray | None = None) -> dict[str, Any]:
    """The footprint sweep of a trajectory's plan as fixed-type info.

    Keys: ``collides`` (bool), ``index`` (int, the first contact's point on the densified
    path; -1 when none), ``point`` (float64 ``(2,)``, world m: the first contact, or where
    the sweep ended without one, the plan's last goal ``end``, like a path's ``[-1]``; nan
    when there was no plan), ``cause`` (str: ``"occupied"``, ``"unknown"``, ``"outside"``;
    ``""`` when none) and ``clearance`` (float, the smallest clearance in m; nan when
    nothing was swept).
    """
    # a finite point where the sweep ended keeps the info comparable with ==, as
    # Gymnasium's determinism check compares it (nan never equals itself)
    p = predicted or {}
    point = p.get("point")
    if point is None:
        point = np.full(2, np.nan) if end is None or predicted is None else end
    return {"collides": bool(p.get("collides", False)),
            "index": NO_INDEX if p.get("index") is None else int(p["index"]),
            "point": np.asarray(point, dtype=np.float64).reshape(2).copy(),
            "cause": text(p.get("cause")),
            "clearance": float(p.get("clearance", np.nan))}


def trajectory_info(result: TrajectoryResult | None, end: np.ndarray | None = None) -> dict[str, Any]:
    """A trajectory's metrics as fixed-type info (sentinels when no trajectory ran).

    ``end`` is the last goal of the trajectory's plan (the ``point`` of a sweep that
    touched nothing).

    Keys: ``index`` (int; -1 when none), ``steps``, ``landmarks_discovered``,
    ``new_landmarks``, ``turn_ticks``, ``backoff_ticks`` (ints; 0 when none),
    ``rmse_position``, ``rmse_orientation``, ``rmse_landmarks``, ``sum_trace_K``,
    ``sum_trace_P``, ``target_error`` (floats; nan when undefined), ``collided`` (bool) and
    ``predicted_collision`` (:func:`predicted_collision_info`).
    """
    if result is None:
        info: dict[str, Any] = {"index": NO_INDEX, **dict.fromkeys(_INTS, 0), **{k: float("nan") for k in _FLOATS},
                                "collided": False}
    else:
        info = {"index": int(result.index), **{k: int(getattr(result, k)) for k in _INTS},
                **{k: float(getattr(result, k)) for k in _FLOATS}, "collided": bool(result.collided)}
    info["predicted_collision"] = predicted_collision_info(None if result is None else result.predicted_collision, end)
    return info


def sensing_info(placed: Mapping[str, Any]) -> dict[str, Any]:
    """Where a high-level action put the sensing location, as fixed-type info.

    Keys: ``distance`` (m) and ``angle`` (rad, robot frame) as floats (nan when no
    location was placed), ``angle_snapped``, ``distance_clipped``, ``backed_off`` (bools).
    """
    return {"distance": float(placed.get("distance", np.nan)), "angle": float(placed.get("angle", np.nan)),
            "angle_snapped": bool(placed.get("angle_snapped", False)),
            "distance_clipped": bool(placed.get("distance_clipped", False)),
            "backed_off": bool(placed.get("backed_off", False))}
