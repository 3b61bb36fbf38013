"""What every trajectory parameterisation shares: the result type and the discretisation.

A trajectory runs over a normalised time ``t in [0, 1]`` from the robot position to the
sensing location. Thesis 4.5 discretises it into ``l`` points at ``t = k / l``,
``k = 1 .. l`` (``t = 0`` is the robot itself and is left out), each point one short-term
goal of the PD follower for one control tick. The thesis uses ``l = 25``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["N_GOALS", "Trajectory", "goal_times", "parse_action", "parse_pose", "parse_point"]

N_GOALS: int = 25


@dataclass(frozen=True)
class Trajectory:
    """A discretised trajectory to one sensing location.

    Attributes:
        kind: ``"bezier"`` or ``"cubic"``.
        goals: ``(N, 2)`` world-frame short-term goals, ``goals[-1]`` is the sensing location.
        t: ``(N,)`` curve parameter of each goal, ``k / N`` for ``k = 1 .. N``.
        params: ``(4, 2)`` array; for ``"bezier"`` the control points ``p1 .. p4`` (rows),
            for ``"cubic"`` the coefficients ``[a, b, c, d]`` (rows) of
            ``x(t), y(t) = a t^3 + b t^2 + c t + d`` (column 0 = x, column 1 = y).
        action: the clipped normalised action in ``[-1, 1]^3`` that made it.
    """

    kind: str
    goals: np.ndarray
    t: np.ndarray
    params: np.ndarray
    action: np.ndarray = field(repr=False)

    @property
    def target(self) -> np.ndarray:
        """The sensing location (last goal)."""
        return self.goals[-1]

    def length(self) -> float:
        """Length of the polyline robot start -> goals (metres)."""
        start = self.params[0] if self.kind == "bezier" else self.params[3]
        pts = np.vstack((start, self.goals))
        return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def goal_times(n_goals: int = N_GOALS) -> np.ndarray:
    """Curve parameters of the short-term goals: ``k / n_goals`` for ``k = 1 .. n_goals``."""
    if int(n_goals) != n_goals or n_goals < 1:
        raise ValueError(f"n_goals must be a positive integer, got {n_goals}")
    n = int(n_goals)
    return np.arange(1, n + 1, dtype=float) / n


def parse_action(action, dim: int = 3) -> np.ndarray:
    """Validate a normalised policy action and clip it to ``[-1, 1]``.

    Clipping (rather than rejecting) out-of-range actions is deliberate: TD3 adds
    exploration noise after the tanh, so actions slightly beyond the box are routine.

    Raises:
        ValueError: wrong shape, NaN or inf.
    """
    a = np.asarray(action, dtype=float)
    if a.shape != (dim,):
        raise ValueError(f"action must have shape ({dim},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN or inf: {a}")
    return np.clip(a, -1.0, 1.0)


def parse_pose(pose) -> np.ndarray:
    """Validate a pose ``(x, y, theta)``; raises ``ValueError`` on wrong shape or non-finite."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"pose must be 3 finite numbers (x, y, theta), got {pose!r}")
    return p


def parse_point(point) -> np.ndarray:
    """Validate a world point ``(x, y)``; raises ``ValueError`` on wrong shape or non-finite."""
    p = np.asarray(point, dtype=float).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"point must be 2 finite numbers (x, y), got {point!r}")
    return p
