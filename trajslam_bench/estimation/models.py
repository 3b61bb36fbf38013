"""Motion and observation models of the EKF-SLAM filter, with their Jacobians.

Pose ``(x, y, theta)``; control ``u = (v, w)`` (odometry, m/s and rad/s); observation
``z = (range, bearing)`` with the bearing in the robot frame, wrapped to ``[-pi, pi)``.
All functions work on plain numpy arrays and know nothing about the filter's state layout.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import wrap_angle

__all__ = [
    "MOTION_MODELS",
    "motion_model",
    "motion_jacobians",
    "motion_step",
    "observation_model",
    "observation_jacobians",
    "inverse_observation",
    "inverse_observation_jacobians",
    "observation_residual",
]


def _wrap(a: float) -> float:
    # scalar wrap_angle without the array round-trip (hot path)
    return (a + math.pi) % (2.0 * math.pi) - math.pi


MOTION_MODELS = ("euler", "midpoint", "arc")
"""Integrations of the unicycle over one interval at constant ``(v, w)``:

* ``"euler"``: the heading of the start of the interval moves the robot (thesis eq. 2.15);
* ``"midpoint"``: the heading half-way through the interval, ``theta + w dt / 2``;
* ``"arc"``: the exact motion on the circular arc (Thrun, Burgard and Fox, *Probabilistic
  Robotics*, the velocity motion model): the chord ``2 v / w sin(w dt / 2)`` along the
  midpoint heading, which is the straight line ``v dt`` when ``w = 0``.
"""


def _chord(phi: float) -> tuple[float, float]:
    """``s = sin(phi / 2) / (phi / 2)`` and ``ds / dphi``, with their series near zero."""
    h = 0.5 * phi
    if abs(h) < 1e-4:
        h2 = h * h
        return 1.0 - h2 / 6.0 + h2 * h2 / 120.0, -h / 6.0 + h * h2 / 60.0
    sh, ch = math.sin(h), math.cos(h)
    return sh / h, (h * ch - sh) / (2.0 * h * h)


def motion_model(pose, u, dt: float, model: str = "euler") -> np.ndarray:
    """The pose after driving ``u = (v, w)`` for ``dt`` seconds from ``pose`` (see :data:`MOTION_MODELS`).

    ``"euler"`` (thesis eq. 2.15): ``x' = x + dt v cos(theta)``, ``y' = y + dt v sin(theta)``,
    ``theta' = wrap(theta + dt w)``; ``"midpoint"`` and ``"arc"`` move along
    ``theta + dt w / 2``, ``"arc"`` by the chord ``v dt sin(dt w / 2) / (dt w / 2)``.
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    v, w = float(u[0]), float(u[1])
    if model == "euler":
        return np.array([x + dt * v * math.cos(th), y + dt * v * math.sin(th), _wrap(th + dt * w)])
    phi = dt * w
    heading = th + 0.5 * phi
    step = dt * v * (_chord(phi)[0] if model == "arc" else 1.0)
    return np.array([x + step * math.cos(heading), y + step * math.sin(heading), _wrap(th + phi)])


def motion_jacobians(pose, u, dt: float, model: str = "euler") -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`motion_model` at the prior pose.

    Returns:
        ``G`` (3x3), d pose' / d pose (thesis eq. 2.17, robot block), and ``V`` (3x2),
        d pose' / d u, which maps the control noise Q into pose space.
    """
    _, G, V = motion_step(pose, u, dt, model)
    return G, V


def motion_step(pose, u, dt: float, model: str = "euler") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`motion_model` and :func:`motion_jacobians` in one pass (the filter's predict):
    ``(pose', G, V)``, the same numbers as the two functions give."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    v, w = float(u[0]), float(u[1])
    if model == "euler":
        c, s = math.cos(th), math.sin(th)
        new = np.array([x + dt * v * c, y + dt * v * s, _wrap(th + dt * w)])
        G = np.array([[1.0, 0.0, -dt * v * s],
                      [0.0, 1.0, dt * v * c],
                      [0.0, 0.0, 1.0]])
        V = np.array([[dt * c, 0.0],
                      [dt * s, 0.0],
                      [0.0, dt]])
        return new, G, V
    phi = dt * w
    heading = th + 0.5 * phi
    c, s = math.cos(heading), math.sin(heading)
    k, dk = _chord(phi) if model == "arc" else (1.0, 0.0)
    step = dt * v * k
    lw, aw = dt * v * dk * dt, 0.5 * dt * step
    new = np.array([x + step * c, y + step * s, _wrap(th + phi)])
    G = np.array([[1.0, 0.0, -step * s],
                  [0.0, 1.0, step * c],
                  [0.0, 0.0, 1.0]])
    V = np.array([[dt * k * c, lw * c - aw * s],
                  [dt * k * s, lw * s + aw * c],
                  [0.0, dt]])
    return new, G, V


def observation_model(pose, landmark) -> np.ndarray:
    """Expected ``(range, bearing)`` of a landmark from a pose (thesis eq. 2.23 to 2.25)."""
    dx = float(landmark[0]) - float(pose[0])
    dy = float(landmark[1]) - float(pose[1])
    return np.array([math.hypot(dx, dy), _wrap(math.atan2(dy, dx) - float(pose[2]))])


def observation_jacobians(pose, landmark) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`observation_model` (thesis eq. 2.27 without the selector T).

    Returns:
        ``H_r`` (2x3), d z / d pose, and ``H_l`` (2x2), d z / d landmark.

    A landmark at the robot position has no defined bearing; the filter rejects such a
    geometry before it gets here.
    """
    dx = float(landmark[0]) - float(pose[0])
    dy = float(landmark[1]) - float(pose[1])
    q = dx * dx + dy * dy
    r = math.sqrt(q)
    Hr = np.array([[-dx / r, -dy / r, 0.0],
                   [dy / q, -dx / q, -1.0]])
    Hl = np.array([[dx / r, dy / r],
                   [-dy / q, dx / q]])
    return Hr, Hl


def inverse_observation(pose, z) -> np.ndarray:
    """World position of a landmark seen at ``z = (range, bearing)`` from ``pose`` (eq. 2.22)."""
    r, b = float(z[0]), float(z[1])
    a = float(pose[2]) + b
    return np.array([float(pose[0]) + r * math.cos(a), float(pose[1]) + r * math.sin(a)])


def inverse_observation_jacobians(pose, z) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`inverse_observation`.

    Returns:
        ``J_r`` (2x3), d landmark / d pose, and ``J_z`` (2x2), d landmark / d z; they give the
        new landmark's covariance ``J_r P_rr J_r^T + J_z R J_z^T`` and its cross-covariance
        ``J_r P_r*`` with the rest of the state.
    """
    r, b = float(z[0]), float(z[1])
    a = float(pose[2]) + b
    c, s = math.cos(a), math.sin(a)
    Jr = np.array([[1.0, 0.0, -r * s],
                   [0.0, 1.0, r * c]])
    Jz = np.array([[c, -r * s],
                   [s, r * c]])
    return Jr, Jz


def observation_residual(z, z_hat) -> np.ndarray:
    """Innovation ``z - z_hat`` with the bearing difference wrapped to ``[-pi, pi)``.

    Works on ``(2,)`` and ``(2, 1)`` vectors (filterpy passes columns) and on ``(m, 2)`` stacks.
    """
    z = np.asarray(z, dtype=float)
    z_hat = np.asarray(z_hat, dtype=float)
    y = z - z_hat
    if y.ndim == 2 and y.shape[1] == 1 and y.shape[0] == 2:
        y[1, 0] = wrap_angle(y[1, 0])
    else:
        y[..., 1] = wrap_angle(y[..., 1])
    return y
