"""Sensing locations of the high-level policy (thesis 4.3.2).

The policy's action ``(a0, a1)`` in ``[-1, 1]^2`` is a polar point around the robot:

* angle ``phi = a0 * pi``, in the robot frame, i.e. relative to the heading
  (0 = straight ahead, +pi/2 = to the left);
* distance ``d = d_min + (a1 + 1) / 2 * (d_max - d_min)``.

The valid region comes from the current LIDAR scan:

1. *Along the direction*: the direction's range reading (the minimum over the one or two
   rays that bracket ``phi``) must be at least ``margin``, and ``d <= range - margin``,
   ``d <= d_max``. A ray without a hit reads ``max_range``, so sensing locations stay
   ``margin`` inside the LIDAR range ("well inside the LIDAR range", 4.3.2).
2. *Against every hit point*: a location at distance ``d`` along ``phi`` can be close to
   a hit of a *neighbouring* ray even when its own ray is long (a wall seen at a grazing
   angle, a post between beams). So ``d`` is clipped against **every** LIDAR hit point.
   For a hit ``h`` (robot frame) and unit direction ``u``, ``|d u - h| < margin`` on the
   open interval ``u.h -/+ sqrt((u.h)^2 - |h|^2 + margin^2)``. Along the ray, the clear
   stretch ``[s, e]`` starts where the ray leaves the union of these zones (``s = 0``
   unless the robot already stands within ``margin`` of a hit, then ``s`` is where it has
   backed out; at least ``min_reach``) and ends where it next enters one, or at
   ``D = min(d_max, range - margin)``. The distance is the commanded ``d`` clipped to
   ``[s, e]``, so in cramped places it can fall below ``d_min``. Clipping to the *first* clear
   stretch, rather than jumping to a clear spot behind an obstacle, keeps the straight
   path from ``s`` to the location clear of every hit too (4.3.2: an obstacle-free
   straight path to the next sensing location).

A direction is *valid* when it is covered by the scan and its clear stretch is non-empty.
An invalid commanded angle snaps to the closest valid ray angle. If no ray is valid,
:class:`NoValidSensingLocation` is raised: the caller decides (end the episode, back off).

The guarantee, tested on random scans: the location is never closer than ``margin`` to
any LIDAR hit point, never farther than ``d_max``, never beyond ``range - margin`` along
its own direction, and the straight path to it is clear of every hit by ``margin`` once
the robot has left the margin zone it may start in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajslam_bench.geometry import wrap_angle
from trajslam_bench.planning.trajectory import parse_action, parse_pose

__all__ = ["NoValidSensingLocation", "SensingLocation", "sensing_location", "action_to_polar"]

# Interval end points are computed with a margin this much larger, so that they pass the
# check against the true margin despite rounding.
_MARGIN_PAD = 1e-9


class NoValidSensingLocation(RuntimeError):
    """No direction of the scan admits a sensing location (the robot is boxed in)."""


@dataclass(frozen=True)
class SensingLocation:
    """A sensing location and how it was obtained.

    Attributes:
        position: ``(2,)`` world-frame sensing location.
        distance: distance from the robot, metres (after clipping).
        angle: direction relative to the robot heading, radians in ``[-pi, pi)`` (after snapping).
        commanded_distance: the distance the action asked for.
        commanded_angle: the angle the action asked for.
        angle_snapped: the commanded direction was invalid and was moved to a ray.
        distance_clipped: the distance differs from the commanded one.
    """

    position: np.ndarray
    distance: float
    angle: float
    commanded_distance: float
    commanded_angle: float
    angle_snapped: bool
    distance_clipped: bool


def action_to_polar(action, d_min: float = 0.1, d_max: float = 0.5) -> tuple[float, float]:
    """Normalised action ``[-1, 1]^2`` -> ``(distance, angle)``; clipped, NaN raises ValueError."""
    a = parse_action(action, 2)
    angle = float(wrap_angle(a[0] * np.pi))
    distance = float(d_min + 0.5 * (a[1] + 1.0) * (d_max - d_min))
    return distance, angle


def _clear_stretch(u: np.ndarray, lo: float, hi: float, hits: np.ndarray,
                   margin: float) -> tuple[float, float] | None:
    """The stretch ``[s, e]`` of distances along ``u`` that keeps every hit ``>= margin`` away.

    ``s`` is where the ray first leaves the margin zones around hits (0 unless the robot
    already stands within the margin of a hit), ``e`` where it next enters one, both
    bounded to ``[lo, hi]``. None when the stretch is empty.
    """
    s, e = 0.0, hi
    if len(hits):
        b = hits @ u
        m = margin + _MARGIN_PAD
        disc = b * b - (np.einsum("ij,ij->i", hits, hits) - m * m)
        pos = disc > 0
        root = np.sqrt(disc[pos])
        starts, ends = b[pos] - root, b[pos] + root
        ahead = ends > 0
        starts, ends = starts[ahead], ends[ahead]
        order = np.argsort(starts)
        starts, ends = starts[order], ends[order]
        # Sorted by start, one pass walks out of the chain of zones covering the start.
        for a, z in zip(starts.tolist(), ends.tolist()):
            if a < s < z:
                s = z
        later = starts[starts >= s]
        if later.size:
            e = min(e, float(later.min()))
    s = max(s, lo)
    if s > e:
        return None
    return s, e


def sensing_location(pose, action, scan_angles, scan_ranges, max_range: float = 0.6,
                     d_min: float = 0.1, d_max: float = 0.5, margin: float = 0.1,
                     min_reach: float = 0.0, eps: float = 1e-6) -> SensingLocation:
    """World-frame sensing location for a high-level action, inside the scan's valid region.

    Args:
        pose: robot pose ``(x, y, theta)`` (the estimate, in the closed loop).
        action: ``(a0, a1)`` in ``[-1, 1]^2`` (clipped; NaN -> ValueError), see module docstring.
        scan_angles: ``(N,)`` ray bearings in the robot frame.
        scan_ranges: ``(N,)`` ranges; ``>= max_range - eps`` (or inf) means no hit.
        max_range: LIDAR maximum range (0.6 m in this suite).
        d_min, d_max: distance range the action maps to.
        margin: safety margin to any LIDAR hit (0.1 m, thesis 4.3.2).
        min_reach: shortest distance a valid direction must offer (0 = thesis rule: any
            direction whose range reading is at least ``margin``). Raise it to forbid
            sensing locations on top of the robot in cramped spots.
        eps: tolerance below ``max_range`` under which a range counts as a hit.

    Returns:
        :class:`SensingLocation`.

    Raises:
        NoValidSensingLocation: no direction is valid.
        ValueError: malformed inputs (shapes, NaN, inconsistent distance bounds).
    """
    p = parse_pose(pose)
    if not (0 <= d_min <= d_max) or not margin >= 0 or not max_range > 0 or min_reach < 0:
        raise ValueError("need 0 <= d_min <= d_max, margin >= 0, max_range > 0, min_reach >= 0")
    angles = np.asarray(scan_angles, dtype=float).reshape(-1)
    ranges = np.asarray(scan_ranges, dtype=float).reshape(-1)
    if angles.shape != ranges.shape or angles.size == 0:
        raise ValueError(f"need equal, non-empty scan_angles {angles.shape} and scan_ranges {ranges.shape}")
    if not np.all(np.isfinite(angles)) or np.any(np.isnan(ranges)) or np.any(ranges < 0):
        raise ValueError("scan angles must be finite and ranges non-NaN and >= 0")

    d_cmd, phi_cmd = action_to_polar(action, d_min, d_max)
    angles = wrap_angle(angles)
    is_hit = ranges < max_range - eps
    reading = np.minimum(ranges, max_range)
    hits = reading[is_hit, None] * np.column_stack((np.cos(angles[is_hit]), np.sin(angles[is_hit])))

    if angles.size > 1:
        srt = np.sort(angles)
        gaps = np.diff(np.append(srt, srt[0] + 2 * np.pi))
        spacing = float(np.median(gaps))
    else:
        spacing = 2 * np.pi

    def allowed(phi: float) -> float | None:
        diff = np.abs(wrap_angle(angles - phi))
        if diff.min() > 0.5 * spacing * (1 + 1e-6):
            return None  # outside the scan's field of view: unobserved, not free
        near = diff < spacing * (1 - 1e-6)
        along = float(reading[near].min())
        if along < margin:
            return None
        hi = min(d_max, along - margin)
        u = np.array([np.cos(phi), np.sin(phi)])
        stretch = _clear_stretch(u, min_reach, hi, hits, margin)
        return None if stretch is None else min(max(d_cmd, stretch[0]), stretch[1])

    phi, snapped = phi_cmd, False
    d = allowed(phi_cmd)
    if d is None:
        snapped = True
        for i in np.argsort(np.abs(wrap_angle(angles - phi_cmd)), kind="stable"):
            d = allowed(float(angles[i]))
            if d is not None:
                phi = float(angles[i])
                break
    if d is None:
        raise NoValidSensingLocation(
            f"no valid sensing location: every direction of the {angles.size}-ray scan is within "
            f"{margin} m of a hit (min range {reading.min():.3f} m)")

    world = p[2] + phi
    position = p[:2] + d * np.array([np.cos(world), np.sin(world)])
    return SensingLocation(position=position, distance=d, angle=float(wrap_angle(phi)),
                           commanded_distance=d_cmd, commanded_angle=phi_cmd,
                           angle_snapped=snapped, distance_clipped=abs(d - d_cmd) > 1e-12)
