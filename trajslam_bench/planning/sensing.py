"""Sensing locations of the high-level policy (thesis 4.3.2).

The policy's action ``(a0, a1)`` in ``[-1, 1]^2`` is a polar point around the robot:

* angle ``phi = a0 * pi``, in the robot frame, i.e. relative to the heading
  (0 = straight ahead, +pi/2 = to the left);
* distance ``d = d_min + (a1 + 1) / 2 * (d_max - d_min)``.

The valid region comes from the current LIDAR scan and, optionally, the accumulated map.
``margin`` is measured from the robot's *centre*: the episodes pass
:attr:`SafetyConfig.margin <trajslam_bench.planning.safety.SafetyConfig.margin>`, the robot's
radius plus a 0.1 m clearance from its edge.

1. *Along the direction*: the direction's range reading (the minimum over the one or two
   rays that bracket ``phi``) must be at least ``margin``, and ``d <= range - margin``,
   ``d <= d_max``. A ray without a hit reads ``max_range``, and sensing locations stay
   ``range_margin`` inside the LIDAR range ("well inside the LIDAR range", 4.3.2).
2. *Against every hit point*: a location at distance ``d`` along ``phi`` can be close to
   a hit of a *neighbouring* ray even when its own ray is long (a wall seen at a grazing
   angle, a post between beams). So ``d`` is clipped against **every** LIDAR hit point.
   For a hit ``h`` (robot frame) and unit direction ``u``, ``|d u - h| < margin`` on the
   open interval ``u.h -/+ sqrt((u.h)^2 - |h|^2 + margin^2)``. Along the ray, the clear
   stretch ``[s, e]`` starts where the ray leaves the union of these zones and ends where
   it next enters one, or at ``D = min(d_max, range - margin)``. The distance is the
   commanded ``d`` clipped to ``[s, e]``. Clipping to the *first* clear stretch, rather
   than jumping to a clear spot behind an obstacle, keeps the straight path to the
   location clear of every hit.
3. *Against the map* (``clearance``, e.g. :meth:`ClearanceMap.clearance
   <trajslam_bench.planning.collision.ClearanceMap.clearance>`): walls seen earlier but
   missed by the current scan's rays. The straight path is sampled every
   ``path_step`` metres and the stretch ends before the first sample closer than
   ``margin - map_tolerance`` to an occupied cell (the map is a grid: one cell of slack).
4. *Starting inside the margin zone* (the robot stopped a few centimetres short of, or
   past, its last location): ``s > 0``. The direction is valid only if it leads out of
   the zone *at once*: along ``[0, s]`` the clearance ``c(k)`` to the hits (and to the
   map) must grow at least as ``c(0) + k cos(exit_angle)``. A direction parallel to a
   wall the robot stands next to keeps ``c`` constant and is refused: it would slide
   along the wall's face. Without any such direction :class:`NoValidSensingLocation`
   is raised and the caller backs off first.

A direction is *valid* when it is covered by the scan and its clear stretch is non-empty.
An invalid commanded angle snaps to the closest valid ray angle. If no ray is valid,
:class:`NoValidSensingLocation` is raised: the caller decides (end the episode, back off).

The guarantee, tested on random scans: the location is never closer than ``margin`` to
any LIDAR hit point, never farther than ``d_max``, never beyond ``range - margin`` along
its own direction, the straight path to it is clear of every hit by ``margin`` once the
robot has left the margin zone it may start in, and inside that zone it moves away from
every hit at the rate ``cos(exit_angle)`` or faster.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable

import numpy as np

from trajslam_bench.geometry import wrap_angle
from trajslam_bench.planning.safety import EXIT_ANGLE, THESIS_CLEARANCE, SafetyConfig
from trajslam_bench.planning.trajectory import parse_action, parse_pose

__all__ = ["NoValidSensingLocation", "SensingLocation", "SensingConfig", "sensing_location", "action_to_polar",
           "place_sensing_location", "prefetch_placements", "D_MIN", "D_MAX"]

D_MIN, D_MAX = 0.1, 0.5
"""The distance range (m) a high-level action maps to (thesis 4.2): the defaults of
:class:`SensingConfig` and of the functions that take the range."""

# Interval end points are computed with a margin this much larger, so that they pass the
# check against the true margin despite rounding.
_MARGIN_PAD = 1e-9
# where the placement cache keeps the scan's geometry (its other keys are float directions)
_SCAN_KEY = "scan"
# sensing_location's defaults, which the suite's placement keeps
_EPS, _PATH_STEP, _MAP_TOLERANCE = 1e-6, 0.0025, 0.005


class NoValidSensingLocation(RuntimeError):
    """No direction of the scan admits a sensing location (the robot is boxed in)."""


@dataclass(frozen=True)
class SensingConfig:
    """How a high-level action becomes a sensing location (thesis 4.3.2).

    Attributes:
        d_min, d_max: the distance range (m) the action maps to.
        max_range: the LIDAR's range (m).

    How far locations keep from obstacles is the suite-wide
    :class:`~trajslam_bench.planning.safety.SafetyConfig`.
    """

    d_min: float = D_MIN
    d_max: float = D_MAX
    max_range: float = 0.6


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


def action_to_polar(action, d_min: float = D_MIN, d_max: float = D_MAX) -> tuple[float, float]:
    """Normalised action ``[-1, 1]^2`` -> ``(distance, angle)``; clipped, NaN raises ValueError."""
    a = parse_action(action, 2)
    angle = float(wrap_angle(a[0] * np.pi))
    distance = float(d_min + 0.5 * (a[1] + 1.0) * (d_max - d_min))
    return distance, angle


class _Scan:
    """One scan's placement geometry: everything :func:`sensing_location` derives from the
    pose, the scan and the settings, computed once and shared by every direction tried.

    Keeping these in the placement cache makes a second placement of the same decision cost
    a dictionary look-up per direction instead of redoing the scan's trigonometry.
    """

    def __init__(self, pose, scan_angles, scan_ranges, max_range: float, d_min: float, d_max: float,
                 margin: float, min_reach: float, eps: float, clearance: Callable[[np.ndarray], np.ndarray] | None,
                 exit_angle: float, path_step: float, map_tolerance: float, range_margin: float | None) -> None:
        p = parse_pose(pose)
        if not (0 <= d_min <= d_max) or not margin >= 0 or not max_range > 0 or min_reach < 0:
            raise ValueError("need 0 <= d_min <= d_max, margin >= 0, max_range > 0, min_reach >= 0")
        if not (0 < exit_angle <= np.pi / 2 and path_step > 0 and map_tolerance >= 0):
            raise ValueError("need 0 < exit_angle <= pi/2, path_step > 0 and map_tolerance >= 0")
        angles = np.asarray(scan_angles, dtype=float).reshape(-1)
        ranges = np.asarray(scan_ranges, dtype=float).reshape(-1)
        if angles.shape != ranges.shape or angles.size == 0:
            raise ValueError(f"need equal, non-empty scan_angles {angles.shape} and scan_ranges {ranges.shape}")
        if not np.all(np.isfinite(angles)) or np.any(np.isnan(ranges)) or np.any(ranges < 0):
            raise ValueError("scan angles must be finite and ranges non-NaN and >= 0")
        self.p = p
        self.d_min, self.d_max, self.max_range, self.margin = d_min, d_max, max_range, margin
        self.min_reach, self.eps, self.clearance = min_reach, eps, clearance
        self.path_step, self.map_tolerance, self.range_margin = path_step, map_tolerance, range_margin
        self.angles = angles = wrap_angle(angles)
        is_hit = ranges < max_range - eps
        self.reading = reading = np.minimum(ranges, max_range)
        self.hits = hits = reading[is_hit, None] * np.column_stack((np.cos(angles[is_hit]), np.sin(angles[is_hit])))
        self.cos_exit = float(np.cos(exit_angle))
        self.map_margin = margin - map_tolerance
        if angles.size > 1:
            srt = np.sort(angles)
            gaps = np.diff(np.append(srt, srt[0] + 2 * np.pi))
            spacing = float(np.median(gaps))
        else:
            spacing = 2 * np.pi
        self.outside_fov = 0.5 * spacing * (1 + 1e-6)
        self.bracket = spacing * (1 - 1e-6)
        if len(hits):
            hh = np.einsum("ij,ij->i", hits, hits)
            m = margin + _MARGIN_PAD
            self.zone_offset = hh - m * m  # disc = b^2 - (|h|^2 - m^2) per hit
            # the exit rule's quadratic f(k) = a k^2 - 2 b k + (|h|^2 - c0^2)
            self.c0 = c0 = float(np.sqrt(hh.min()))
            self.exit_a = 1.0 - self.cos_exit * self.cos_exit
            self.exit_b0 = c0 * self.cos_exit
            self.exit_c = hh - c0 * c0

    def _clear_stretch(self, u: np.ndarray, hi: float) -> tuple[tuple[float, float] | None, np.ndarray | None]:
        """The stretch ``[s, e]`` of distances along ``u`` that keeps every hit ``>= margin`` away.

        ``s`` is where the ray first leaves the margin zones around hits (0 unless the robot
        already stands within the margin of a hit), ``e`` where it next enters one, bounded
        to ``hi``. None when the stretch is empty. Also returns ``hits @ u`` for the exit rule.
        """
        s, e = 0.0, hi
        b = None
        if len(self.hits):
            b = self.hits @ u
            disc = b * b - self.zone_offset
            pos = disc > 0
            bp = b[pos]
            root = np.sqrt(disc[pos])
            starts, ends = bp - root, bp + root
            starts = starts[ends > 0]
            if starts.size:
                if starts.min() < 0:  # the robot stands in a zone: walk out of the chain covering it
                    ends = ends[ends > 0]
                    order = np.argsort(starts)
                    # Sorted by start, once a zone starts at or beyond s, none later covers s.
                    for a, z in zip(starts[order].tolist(), ends[order].tolist(), strict=False):
                        if a >= s:
                            break
                        if s < z:
                            s = z
                    later = starts[starts >= s]
                else:
                    later = starts
                if later.size:
                    e = min(e, float(later.min()))
        if s > e:
            return None, b
        return (s, e), b

    def _hits_left_at_once(self, b_hits: np.ndarray, s: float) -> bool:
        """Exactly: ``min_h |k u - h| >= c0 + k cos_exit`` for every ``k`` in ``[0, s]``.

        Per hit, ``|k u - h|^2 - (c0 + k cos)^2`` is a quadratic in ``k`` with leading
        coefficient ``sin^2 > 0`` and a non-negative value at 0: it is checked at ``s`` and at
        its vertex when that lies inside.
        """
        a = self.exit_a
        b = b_hits + self.exit_b0
        c = self.exit_c
        k = np.clip(b / a, 0.0, s)
        f = np.minimum(a * k * k - 2 * b * k + c, a * s * s - 2 * b * s + c)
        return bool(np.all(f >= -1e-12))

    def _map_stretch(self, k: np.ndarray, c: np.ndarray, s: float, e: float) -> tuple[float, float] | None:
        """Clip ``[s, e]`` by the map clearances ``c`` sampled at distances ``k`` along the path."""
        map_margin = self.map_margin
        if c[0] < map_margin:  # inside the zone of a mapped wall: leave it at once
            out = np.flatnonzero(c >= map_margin)
            if not out.size:
                return None
            j = int(out[0])
            if not _leaves_at_once(k[: j + 1], c[: j + 1], self.cos_exit, self.map_tolerance):
                return None
            s = max(s, float(k[j]))
        blocked = np.flatnonzero((k > s) & (c < map_margin))
        if blocked.size:
            e = min(e, float(k[blocked[0] - 1]))
        return None if s > e else (s, e)

    def _scan_stretch(self, phi: float) -> tuple[float, float] | None:
        """The clear stretch of direction ``phi`` against the scan alone (None: invalid)."""
        diff = np.abs(wrap_angle(self.angles - phi))
        if diff.min() > self.outside_fov:
            return None  # outside the scan's field of view: unobserved, not free
        along = float(self.reading[diff < self.bracket].min())
        margin = self.margin
        if along < margin:
            return None
        free_ray = along >= self.max_range - self.eps
        rm = self.range_margin
        hi = min(self.d_max, along - (margin if rm is None or not free_ray else rm))
        u = np.array([np.cos(phi), np.sin(phi)])
        stretch, b = self._clear_stretch(u, hi)
        if stretch is None:
            return None
        if stretch[0] > 0 and b is not None and not self._hits_left_at_once(b, stretch[0]):
            return None  # inside the margin zone of a hit: only a way straight out
        return stretch

    def clear(self, phis: list[float]) -> list[tuple[float, float] | None]:
        """The clear stretch ``[s, e]`` of each direction (None: the direction is invalid).

        The paths of all directions are checked against the map in one query: a look-up
        per sample either way, so each stretch is the one a query of its own gives.
        """
        out: list[tuple[float, float] | None] = [None] * len(phis)
        paths = []
        clearance = self.clearance
        for i, phi in enumerate(phis):
            stretch = self._scan_stretch(phi)
            if stretch is None:
                continue
            if clearance is None:
                out[i] = self._finish(*stretch)
                continue
            world = self.p[2] + phi
            u_world = np.array([np.cos(world), np.sin(world)])
            k = _samples(0.0, stretch[1], self.path_step)
            paths.append((i, stretch, k, self.p[:2] + k[:, None] * u_world))
        if paths and clearance is not None:
            c_all = np.asarray(clearance(np.concatenate([q for *_, q in paths])), float)
            bounds = np.cumsum([0] + [len(k) for _, _, k, _ in paths])
            for (i, (s, e), k, _), a, z in zip(paths, bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
                stretch = self._map_stretch(k, c_all[a:z], s, e)
                out[i] = None if stretch is None else self._finish(*stretch)
        return out

    def _finish(self, s: float, e: float) -> tuple[float, float] | None:
        s = max(s, self.min_reach)
        return None if s > e else (s, e)


def _leaves_at_once(k: np.ndarray, c: np.ndarray, cos_exit: float, tol: float) -> bool:
    """Clearances ``c`` at distances ``k`` (from 0) grow at least as ``c[0] + k cos_exit``."""
    return bool(np.all(c >= c[0] + k * cos_exit - tol))


def _samples(lo: float, hi: float, step: float) -> np.ndarray:
    n = max(2, int(np.ceil((hi - lo) / step)) + 1)
    return np.linspace(lo, hi, n)


def _geometry(cache: dict | None, pose, scan_angles, scan_ranges, *settings) -> _Scan:
    """The scan's :class:`_Scan`, from ``cache`` when it holds one built with the same settings."""
    key = tuple(v for i, v in enumerate(settings) if i != _CLEARANCE_ARG)
    held = None if cache is None else cache.get(_SCAN_KEY)
    if isinstance(held, _Held) and held.geometry is not None and held.settings == key:
        return held.geometry
    geometry = _Scan(pose, scan_angles, scan_ranges, *settings)
    if cache is not None:
        cache[_SCAN_KEY] = _Held(key, geometry)
    return geometry


class _Held:
    """A cached :class:`_Scan` and its settings; pickled empty.

    The scan's geometry holds the clearance map's query, and with it the map: a context
    sent to another process (an isolated agent) must not carry a second copy of the map,
    so there the geometry is simply built again.
    """

    def __init__(self, settings: tuple | None, geometry: _Scan | None) -> None:
        self.settings, self.geometry = settings, geometry

    def __reduce__(self):
        return _Held, (None, None)


# the clearance callable's place among _Scan's settings (a bound method: compared by the cache's owner)
_CLEARANCE_ARG = 6


def sensing_location(pose, action, scan_angles, scan_ranges, max_range: float = 0.6,
                     d_min: float = D_MIN, d_max: float = D_MAX, margin: float = THESIS_CLEARANCE,
                     min_reach: float = 0.0, eps: float = _EPS,
                     clearance: Callable[[np.ndarray], np.ndarray] | None = None,
                     exit_angle: float = EXIT_ANGLE, path_step: float = _PATH_STEP,
                     map_tolerance: float = _MAP_TOLERANCE, range_margin: float | None = None,
                     cache: dict | None = None) -> SensingLocation:
    """World-frame sensing location for a high-level action, inside the valid region.

    Args:
        pose: robot pose ``(x, y, theta)`` (the estimate, in the closed loop).
        action: ``(a0, a1)`` in ``[-1, 1]^2`` (clipped; NaN -> ValueError), see module docstring.
        scan_angles: ``(N,)`` ray bearings in the robot frame.
        scan_ranges: ``(N,)`` ranges; ``>= max_range - eps`` (or inf) means no hit.
        max_range: LIDAR maximum range (0.6 m in this suite).
        d_min, d_max: distance range the action maps to.
        margin: distance from the robot's centre to any obstacle. The default is the
            thesis's rule for a point robot (:data:`~trajslam_bench.planning.safety.THESIS_CLEARANCE`,
            0.1 m); the episodes pass ``SafetyConfig.margin`` (robot radius + that clearance,
            0.15 m) through :func:`place_sensing_location`.
        min_reach: shortest distance a valid direction must offer (0 = thesis rule: any
            direction whose range reading is at least ``margin``). Raise it to forbid
            sensing locations on top of the robot in cramped spots.
        eps: tolerance below ``max_range`` under which a range counts as a hit.
        clearance: optional ``(m, 2) world points -> (m,) metres`` to the nearest known
            obstacle of the map (walls seen earlier); ``None`` checks the scan only.
        exit_angle: a robot inside the margin zone may leave only along directions whose
            clearance grows at least at ``cos(exit_angle)`` per metre (module docstring, 4).
        path_step: sampling step (m) of the path checks against the map and of the exit rule.
        map_tolerance: slack (m) of the map check (one grid cell by default).
        range_margin: how far inside the LIDAR's range a location must stay along a
            direction whose rays hit nothing (``None``: ``margin``). Nothing is known to be
            there, so the episodes keep only the thesis's 0.1 m (the clearance) rather
            than the obstacle margin.
        cache: a dict to keep each direction's clear stretch in, shared by calls with the
            same pose, scan, map and settings (a planner trying many actions in one decision);
            the scan's own geometry is kept there too, so later calls skip it.

    Returns:
        :class:`SensingLocation`.

    Raises:
        NoValidSensingLocation: no direction is valid.
        ValueError: malformed inputs (shapes, NaN, inconsistent distance bounds).
    """
    d_cmd, phi_cmd = action_to_polar(action, d_min, d_max)
    geometry = _geometry(cache, pose, scan_angles, scan_ranges, max_range, d_min, d_max, margin, min_reach, eps,
                         clearance, exit_angle, path_step, map_tolerance, range_margin)
    angles = geometry.angles

    def allowed(phi: float) -> float | None:
        if cache is None:
            stretch = geometry.clear([phi])[0]
        else:
            key = float(phi)
            if key not in cache:
                cache[key] = geometry.clear([phi])[0]
            stretch = cache[key]
        return None if stretch is None else min(max(d_cmd, stretch[0]), stretch[1])

    phi, snapped = phi_cmd, False
    d = allowed(phi_cmd)
    if d is None:
        snapped = True
        for i in np.argsort(np.abs(wrap_angle(angles - phi_cmd)), kind="stable").tolist():
            d = allowed(float(angles[i]))
            if d is not None:
                phi = float(angles[i])
                break
    if d is None:
        raise NoValidSensingLocation(
            f"no valid sensing location: every direction of the {angles.size}-ray scan is within "
            f"{margin} m of a hit (min range {geometry.reading.min():.3f} m)")

    p = geometry.p
    world = p[2] + phi
    position = p[:2] + d * np.array([np.cos(world), np.sin(world)])
    return SensingLocation(position=position, distance=d, angle=float(wrap_angle(phi)),
                           commanded_distance=d_cmd, commanded_angle=phi_cmd,
                           angle_snapped=snapped, distance_clipped=abs(d - d_cmd) > 1e-12)


def _suite_settings(sensing: SensingConfig, safety: SafetyConfig, clearance_map) -> dict:
    return {"max_range": sensing.max_range, "d_min": sensing.d_min, "d_max": sensing.d_max, "margin": safety.margin,
            "clearance": None if clearance_map is None else clearance_map.clearance,
            "exit_angle": safety.exit_angle, "range_margin": safety.clearance}


def place_sensing_location(pose, action, scan_angles, scan_ranges, sensing: SensingConfig, safety: SafetyConfig,
                           clearance_map=None, cache: dict | None = None) -> SensingLocation:
    """The suite's placement rule: :func:`sensing_location` with the suite-wide settings.

    The margin from obstacles is ``safety.margin`` (robot radius + clearance); along rays
    that hit nothing the location keeps ``safety.clearance`` inside the LIDAR range; with
    a :class:`~trajslam_bench.planning.collision.ClearanceMap` the path is also checked
    against the walls on the map. The episode and :meth:`DecisionContext.sensing_location
    <trajslam_bench.agents.DecisionContext.sensing_location>` both call this.
    """
    return sensing_location(pose, action, scan_angles, scan_ranges, cache=cache,
                            **_suite_settings(sensing, safety, clearance_map))


def prefetch_placements(pose, actions, scan_angles, scan_ranges, sensing: SensingConfig, safety: SafetyConfig,
                        clearance_map, cache: dict) -> None:
    """Work out the commanded directions of ``actions`` for :func:`place_sensing_location` at once.

    Fills ``cache`` (the decision's placement cache) with each direction's clear stretch,
    checking all their paths against the map in one query, so that the placements that
    follow with the same ``cache`` only look them up. The stretches are the ones those
    placements would compute themselves.
    """
    kw = _suite_settings(sensing, safety, clearance_map)
    geometry = _geometry(cache, pose, scan_angles, scan_ranges, kw["max_range"], kw["d_min"], kw["d_max"],
                         kw["margin"], 0.0, _EPS, kw["clearance"], kw["exit_angle"], _PATH_STEP, _MAP_TOLERANCE,
                         kw["range_margin"])
    phis = list(dict.fromkeys(action_to_polar(a, kw["d_min"], kw["d_max"])[1] for a in actions))
    todo = [phi for phi in phis if phi not in cache]
    for phi, stretch in zip(todo, geometry.clear(todo), strict=True):
        cache[phi] = stretch
