"""Classic low-level baselines: how to get to the sensing location.

Every agent here returns the trajectory action ``(a1, a2, a3)`` in ``[-1, 1]^3`` of
:mod:`trajslam_bench.planning.bezier` (or of the cubic polynomial, for
``context.trajectory_kind == "cubic"``). For the Bezier, with ``s = context.action_scale``,
``p2 = p1 + a1 s (cos theta, sin theta)`` and ``p3 = p4 + s (a2, a3)``.

Registered names (``make_agent("low", name)``):

* ``random``: a uniform random action (the thesis's baseline, Tables 5.4 and 5.6).
* ``shortest-path``: ``(0, 0, 0)``; for the Bezier ``p2 = p1`` and ``p3 = p4``, the straight
  segment to the sensing location.
* ``greedy-uncertainty``: Kollar & Roy (2008)'s idea as a one-step search: simulate the
  filter (with its own odometry model, turn-dependent noise included) along a set of candidate
  trajectories and keep the one with the least predicted uncertainty (the R_c2 reward)
  plus a cost per radian of turning.
"""

from __future__ import annotations

import math

import numpy as np

from trajslam_bench.contract import Agent, DecisionContext
from trajslam_bench.control import GoalTracker
from trajslam_bench.estimation import EKFSLAM
from trajslam_bench.estimation.corrections import load_kernels
from trajslam_bench.geometry import wrap_angle
from trajslam_bench.planning import make_trajectory
from trajslam_bench.planning.collision import densify_path
from trajslam_bench.world.robot import RobotSpec

__all__ = ["RandomTrajectory", "ShortestPath", "GreedyUncertainty", "STRAIGHT"]

STRAIGHT = np.zeros(3)
"""The action of the straight Bezier segment (p2 = p1, p3 = p4)."""


def _require_target(context: DecisionContext | None, who: str) -> DecisionContext:
    if context is None or context.target is None:
        raise ValueError(f"the {who!r} agent needs a DecisionContext with the sensing location (target)")
    return context


class RandomTrajectory(Agent):
    """Uniform random trajectory parameters: ``(a1, a2, a3) ~ U[-1, 1]^3`` from ``self.rng``."""

    level = "low"
    name = "random"

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """A fresh uniform action; ``observation`` and ``context`` are ignored."""
        return self.rng.uniform(-1.0, 1.0, 3)


class ShortestPath(Agent):
    """The straight line to the sensing location: always ``(0, 0, 0)``.

    For the Bezier the control points collapse to ``p1 = p2``, ``p3 = p4``, a straight
    segment (with goals bunched towards its ends). For the cubic polynomial ``(0, 0, 0)``
    is that parameterisation's neutral action, which is not in general a straight line.
    """

    level = "low"
    name = "shortest-path"

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """``(0, 0, 0)``."""
        return STRAIGHT.copy()


class GreedyUncertainty(Agent):
    """Kollar & Roy (2008) as a one-step search: least predicted uncertainty, least turning.

    Per decision:

    1. Candidates: the straight line ``(0, 0, 0)`` and ``n_candidates`` uniform random
       actions from ``self.rng``.
    2. Each becomes a trajectory (``make_trajectory`` with the context's kind, goals and
       scale). Candidates that pass within ``clearance`` of an occupied cell of
       ``context.grid``, or leave the grid, are dropped. The path is checked densely
       (the robot's start, the goals and points between them every grid cell), not only
       at the goals, and so is the path the follower is expected to drive (step 3's
       rollout), which leaves the curve when a goal lies behind the robot. A robot already
       closer than ``clearance`` to an obstacle may not get any closer. Unknown cells
       count as passable.
    3. For each remaining candidate the filter is simulated along it. The mean motion is
       the closed loop's with noise-free odometry: ``motion="pd"`` runs the suite's
       :class:`~trajslam_bench.control.PDFollower` (Table 5.1 gains, the episode
       follower's limits ``max_v``, ``max_w`` within the robot's) on the predicted pose,
       one goal per tick, saturates the wheels as the base does (what the odometry then
       reports), and integrates :func:`~trajslam_bench.estimation.models.motion_model`
       with that odometry corrected as the filter corrects it
       (``context.odometry_scale``); ``motion="direct"`` instead turns to face each goal
       and moves to its foot on the heading line in one tick (``w = dPhi / dt``,
       ``v = e cos(dPhi) / dt``, reported as that motion divided by the scale). The
       covariance runs through a copy of the real :class:`EKFSLAM` with the context's
       noise model and calibration: ``predict(u)`` with the reported odometry, then for
       every *estimated* landmark within ``context.sensing.max_range`` of the predicted pose,
       ``observe(h(x), slot=j)``. An observation equal to its prediction has zero
       innovation, so the mean stays put while ``P`` shrinks exactly as a real update
       would shrink it (the EKF covariance update does not depend on ``z``). Line of
       sight is not checked, and landmarks not yet in the map are unknown to the
       simulation (the agent reads only the robot's knowledge, never ``context.truth``).
    4. Wheel slip: the odometry noise the simulation predicts with is the filter's own
       (``slip="filter"``, the default): ``context.Q`` plus ``context.slip @ (|v|, |w|)``
       on its diagonal, the real filter's turn-rate dependent noise. ``slip=None``
       predicts with the constant ``context.Q``; ``slip=(base, per_rad_s)`` replaces the
       yaw-rate variance by ``Q_ww (base + per_rad_s |w|)`` and ignores ``context.slip``
       (the model of this agent before the filter had one: ``(0.55, 0.33)`` turned the
       then constant ``Q_ww = 0.004`` into the fit ``0.0022 + 0.0013 |w|`` of the base's
       uncorrected odometry).
    5. Score: ``score="sum"``: the sum over the ticks of ``trace(P)`` after the tick (the
       negated R_c2 reward, eq. 4.18); ``score="final"``: ``trace(P)`` at the end
       (:attr:`last_scores`). The decision cost (:attr:`last_costs`) of candidate ``i``,
       relative to the straight line ``0``, is::

           J_i = S_i / S_0 + turn_cost (Theta_i - Theta_0) + gain_threshold [i != 0]

       with ``Theta = sum_k |w_k| dt`` the heading change (rad) of the rollout. This is
       Kollar & Roy's finding that sharp turns cause mapping errors, made a cost: even
       with the slip-aware ``Q`` the predicted ``trace(P)`` barely reacts to turning
       (landmark variances dominate it), yet loopy paths are where the real filter is
       most likely to become overconfident in its heading, mis-associate and duplicate
       landmarks. ``gain_threshold`` leaves the straight line only for a
       predicted gain worth it. The lowest cost wins and the straight line wins ties.
       When the straight line is blocked the best finite score stands in for ``S_0``
       and no threshold applies. When every candidate is blocked, the one keeping
       farthest from obstacles is returned.

    The simulated EKF updates are most of a decision's cost (the rollout is vectorised over
    the candidates). How the defaults compare with the plain search and the other low-level
    baselines, and what a decision costs, is in the README (the closed loop's agents).

    Args:
        n_candidates: random candidates besides the straight line.
        clearance: metres a path must keep from occupied cells (default: the robot
            radius 0.05 m plus 0.01 m).
        motion: ``"pd"`` or ``"direct"`` (see above).
        score: ``"sum"`` or ``"final"``.
        update_stride: apply the simulated observations only every ``update_stride``-th
            tick (counted back from the last); every tick still predicts and is scored.
            The default 2 halves the cost and nearly always picks the candidate the exact
            ``1`` picks.
        robot: the base whose limits and wheel saturation the ``"pd"`` rollout applies
            (``None``: ``context.robot``, else the suite's default base).
        slip: the odometry noise of the simulation (step 4): ``"filter"`` (the context's
            ``Q`` and ``slip``), ``None`` (the constant ``context.Q``) or ``(base,
            per_rad_s)`` (the yaw-rate variance ``Q_ww (base + per_rad_s |w|)``).
        turn_cost: cost per radian of heading change beyond the straight line's, in units
            of the straight line's score (step 5). 0.2: one extra radian must buy 20 %
            less predicted uncertainty.
        gain_threshold: relative predicted gain a curve must bring over the straight line.
        max_v, max_w: the follower's limits (``None``: ``context.max_v`` / ``context.max_w``,
            the episode follower's 0.5 m/s and 4 rad/s: it turns well below the wheels'
            12.5 rad/s, and a rollout at the wheel limit predicts tighter arcs than the
            robot drives).

    Attributes:
        last_candidates: ``(K + 1, 3)`` actions of the last decision (row 0 the straight line).
        last_scores: ``(K + 1,)`` their simulated uncertainty (``inf`` for blocked candidates).
        last_turning: ``(K + 1,)`` heading change (rad) of each candidate's rollout.
        last_costs: ``(K + 1,)`` decision costs ``J`` (``inf`` for blocked candidates).
        last_choice: index of the chosen candidate.
        last_clearance: ``(K + 1,)`` smallest distance (m) to an occupied cell along each
            candidate's paths (``-inf``: leaves the grid).
    """

    level = "low"
    name = "greedy-uncertainty"

    def __init__(self, n_candidates: int = 16, clearance: float | None = None, motion: str = "pd",
                 score: str = "sum", update_stride: int = 2, robot: RobotSpec | None = None,
                 slip: str | tuple[float, float] | None = "filter", turn_cost: float = 0.2,
                 gain_threshold: float = 0.02, max_v: float | None = None,
                 max_w: float | None = None) -> None:
        super().__init__()
        if int(n_candidates) != n_candidates or n_candidates < 0:
            raise ValueError(f"n_candidates must be a non-negative integer, got {n_candidates}")
        if motion not in ("pd", "direct"):
            raise ValueError(f"motion must be 'pd' or 'direct', got {motion!r}")
        if score not in ("sum", "final"):
            raise ValueError(f"score must be 'sum' or 'final', got {score!r}")
        self.n_candidates = int(n_candidates)
        self.clearance = None if clearance is None else float(clearance)
        self.motion = motion
        self.score = score
        if int(update_stride) != update_stride or update_stride < 1:
            raise ValueError(f"update_stride must be a positive integer, got {update_stride}")
        self.update_stride = int(update_stride)
        self.robot = robot
        if isinstance(slip, str):
            if slip != "filter":
                raise ValueError(f"slip must be 'filter', None or two finite non-negative numbers, got {slip!r}")
        elif slip is not None:
            try:
                values = tuple(float(x) for x in slip)
            except (TypeError, ValueError):
                raise ValueError(f"slip must be 'filter', None or two finite non-negative numbers, "
                                 f"got {slip!r}") from None
            if len(values) != 2 or min(values) < 0 or not np.all(np.isfinite(values)):
                raise ValueError(f"slip must be 'filter', None or two finite non-negative numbers, got {values!r}")
            slip = (values[0], values[1])
        self.slip = slip
        if not (turn_cost >= 0 and gain_threshold >= 0 and math.isfinite(turn_cost) and math.isfinite(gain_threshold)):
            raise ValueError(f"turn_cost and gain_threshold must be finite and >= 0, got {turn_cost}, {gain_threshold}")
        self.turn_cost = float(turn_cost)
        self.gain_threshold = float(gain_threshold)
        if not all(m is None or m > 0 for m in (max_v, max_w)):
            raise ValueError(f"max_v and max_w must be > 0, got {max_v}, {max_w}")
        self.max_v = None if max_v is None else float(max_v)
        self.max_w = None if max_w is None else float(max_w)
        self.last_candidates = np.zeros((0, 3))
        self.last_scores = np.zeros(0)
        self.last_turning = np.zeros(0)
        self.last_costs = np.zeros(0)
        self.last_choice = 0
        self.last_clearance = np.zeros(0)

    # ------------------------------------------------------------------ pieces (public for tests)
    def candidates(self) -> np.ndarray:
        """``(n_candidates + 1, 3)`` actions: the straight line first, then random ones."""
        return np.vstack((STRAIGHT, self.rng.uniform(-1.0, 1.0, (self.n_candidates, 3))))

    def trajectory(self, context: DecisionContext, action) -> np.ndarray:
        """Short-term goals ``(n_goals, 2)`` of ``action`` in ``context``."""
        return make_trajectory(context.trajectory_kind, context.pose, context.target, action,
                               n_goals=context.n_goals, action_scale=context.action_scale).goals

    def path_points(self, context: DecisionContext, points: np.ndarray) -> np.ndarray:
        """The polyline robot -> ``points`` ``(k, 2)`` sampled at least every grid cell ``(m, 2)``."""
        pts = np.vstack((np.asarray(context.pose, float)[:2], np.asarray(points, float)[:, :2]))
        return densify_path(pts, context.grid_spec.resolution)

    def path_clearance(self, context: DecisionContext, paths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) from the robot's centre to the nearest occupied cell along each path, and at its start.

        The footprint sweep of :meth:`DecisionContext.predict_collision` over each path
        (unknown cells passable).

        Args:
            paths: ``(m, 2)`` point sequences, each starting at the robot.

        Returns:
            ``(min_clearance, start_clearance)``, each ``(len(paths),)``; a path that
            leaves the grid reads 0. Distances are capped at the map's horizon.
        """
        low, first = np.empty(len(paths)), np.empty(len(paths))
        if context.clearance_map is not None and paths:
            # one look-up over every path first gives the map one box for them all (its
            # distances do not depend on the box), not a larger one per path that leaves it
            context.clearance_map.clearance(np.concatenate(paths))
        for i, path in enumerate(paths):
            sweep = context.predict_collision(path[1:], unknown_blocks=False, radius=0.0)
            low[i], first[i] = sweep.clearance, sweep.start_clearance
        return low, first

    def rollout(self, context: DecisionContext, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free mean motion along ``goals``: commands ``(T, 2)`` and poses after each tick ``(T, 3)``."""
        commands, poses, ticks = self.rollout_many(context, np.asarray(goals, float)[None])
        return commands[0, : ticks[0]], poses[0, : ticks[0]]

    def rollout_many(self, context: DecisionContext,
                     goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`rollout` of ``K`` goal sequences ``(K, n, 2)`` at once.

        The closed loop's own :class:`~trajslam_bench.control.GoalTracker` (Table 5.1 PD,
        the context's turn-on-the-spot rule and limits), the base's wheel saturation
        (:meth:`RobotSpec.saturate`) and :func:`motion_model` of the odometry times
        ``context.odometry_scale``, vectorised over the candidates. A candidate whose goals
        wait for turns takes more ticks.

        Returns:
            commands ``(K, T, 2)`` (the odometry the filter would be given), poses
            ``(K, T, 3)`` and ticks ``(K,)``; row ``k`` is valid
            up to ``ticks[k]`` (later entries repeat its last pose with zero commands).
        """
        goals = np.asarray(goals, float)
        k_count = len(goals)
        dt = float(context.dt)
        robot = self.robot or context.robot or RobotSpec.default()
        max_v = context.max_v if self.max_v is None else self.max_v
        max_w = context.max_w if self.max_w is None else self.max_w
        pose = np.tile(np.asarray(context.pose, float)[:3], (k_count, 1))
        # the filter moves by the odometry times its calibration, and so, by that
        # calibration's definition, does the base
        s_v, s_w = (float(s) for s in np.asarray(context.odometry_scale, float).reshape(2))
        if self.motion == "pd":
            tracker = GoalTracker(goals, dt=dt, max_v=min(max_v, robot.max_v), max_w=min(max_w, robot.max_w),
                                  rotate=context.rotate)
        commands, poses, ticks = [], [], np.zeros(k_count, int)
        active = np.ones(k_count, bool)
        step = 0
        while active.any():
            if self.motion == "pd":
                v, w = tracker.command(pose)
                # the base scales both wheels down together when one saturates, which is
                # what the odometry (and so the filter's predict) then reports
                v, w = robot.saturate(v, w)
                v, w = np.where(active, v, 0.0), np.where(active, w, 0.0)
                mv, mw = v * s_v, w * s_w
            else:
                g = goals[:, min(step, goals.shape[1] - 1)]
                dx, dy = g[:, 0] - pose[:, 0], g[:, 1] - pose[:, 1]
                d_phi = wrap_angle(np.arctan2(dy, dx) - pose[:, 2])
                mv, mw = np.hypot(dx, dy) * np.cos(d_phi) / dt, d_phi / dt
                mv, mw = np.where(active, mv, 0.0), np.where(active, mw, 0.0)
                v, w = mv / s_v, mw / s_w
            # the filter's unicycle Euler step (motion_model), vectorised
            moved = np.column_stack((pose[:, 0] + dt * mv * np.cos(pose[:, 2]),
                                     pose[:, 1] + dt * mv * np.sin(pose[:, 2]), wrap_angle(pose[:, 2] + dt * mw)))
            pose = np.where(active[:, None], moved, pose)
            commands.append(np.column_stack((v, w)))
            poses.append(pose.copy())
            ticks += active
            step += 1
            if self.motion == "pd":
                tracker.advance()
                active = ~tracker.done
            else:
                active = np.full(k_count, step < goals.shape[1])
        return np.stack(commands, axis=1), np.stack(poses, axis=1), ticks

    def scratch_filter(self, context: DecisionContext) -> EKFSLAM:
        """A filter with the context's noise model and odometry calibration (the slip noise
        as :attr:`slip` chooses), for :meth:`uncertainty` to overwrite."""
        slip = context.slip if self.slip == "filter" else None
        # pd_check="none": every simulated update still checks its innovation covariance
        return EKFSLAM(np.asarray(context.pose, float), noise=None, Q=context.Q, R=context.R, Cx=context.Cx,
                       slip=slip, odometry_scale=context.odometry_scale, dt=context.dt,
                       motion="euler", pd_check="none")  # the rollout's own integration

    def uncertainty(self, context: DecisionContext, commands: np.ndarray, poses: np.ndarray,
                    ekf: EKFSLAM | None = None) -> float:
        """Score (lower is better) of driving ``commands`` through the mean ``poses``.

        ``ekf`` is a scratch filter to reuse (its estimate is overwritten).
        """
        ekf = ekf if ekf is not None else self.scratch_filter(context)
        ekf.set_state(context.state, context.covariance)
        score, end = self._uncertainty(context, commands, poses, ekf, (ekf.state, ekf.covariance))
        if end is not None:  # computed outside the filter: it is left at the end of the simulation all the same
            ekf.set_state(*end)
        return score

    def _uncertainty(self, context: DecisionContext, commands: np.ndarray, poses: np.ndarray, ekf: EKFSLAM,
                     start: tuple[np.ndarray, np.ndarray]) -> tuple[float, tuple[np.ndarray, np.ndarray] | None]:
        """:meth:`uncertainty` from ``start``, the context's estimate as ``ekf`` validated it
        (a decision validates it once for all its candidates), and the final state and
        covariance where they were computed outside ``ekf`` (the compiled path; ``None``:
        ``ekf`` holds them)."""
        seen, ranges, bearings = self._expected_observations(context, poses)
        # slip=(base, per_rad_s): this agent's own yaw-rate noise at each tick's turn rate
        # (with "filter" the scratch filter's slip matrix does it, as the real filter does)
        turn_q = None
        if isinstance(self.slip, tuple):
            q_ww = float(np.asarray(context.Q, float)[1, 1])
            turn_q = q_ww * (self.slip[0] + self.slip[1] * np.abs(commands[:, 1]))
        compiled = self._compiled_trace(ekf, start, commands, turn_q, seen, ranges, bearings)
        if compiled is not None:
            total, final, x, P = compiled
            return (total if self.score == "sum" else final), (x, P)
        ekf.set_state(context.state, context.covariance)
        Qk = np.array(context.Q, float)
        total = 0.0
        for k in range(len(poses)):
            if turn_q is not None:
                Qk[1, 1] = turn_q[k]
                ekf.control_noise = Qk  # predict reads it; the scratch filter is overwritten per call
            ekf.predict(commands[k])
            for j in np.flatnonzero(seen[k]).tolist():
                ekf.observe((ranges[k, j], bearings[k, j]), slot=j)
            total += ekf.trace_P
        return (total if self.score == "sum" else ekf.trace_P), None

    def _expected_observations(self, context: DecisionContext,
                               poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which estimated landmarks each predicted pose updates ``(T, m)``, and their ranges and bearings."""
        landmarks = np.asarray(context.state, float)[3:].reshape(-1, 2)
        r_max = float(context.sensing.max_range)
        # zero-innovation updates leave the mean alone, so every expected observation is
        # known up front: ranges and bearings of all landmarks from all predicted poses
        dx = landmarks[None, :, 0] - poses[:, None, 0]
        dy = landmarks[None, :, 1] - poses[:, None, 1]
        ranges = np.hypot(dx, dy)
        bearings = wrap_angle(np.arctan2(dy, dx) - poses[:, None, 2])
        seen = (ranges <= r_max) & (ranges > 1e-6)
        # the last tick always updates, so "final" scores see the sensing location
        seen[(np.arange(len(poses)) - (len(poses) - 1)) % self.update_stride != 0] = False
        return seen, ranges, bearings

    def _compiled_trace(self, ekf: EKFSLAM, start: tuple[np.ndarray, np.ndarray], commands: np.ndarray,
                        turn_q: np.ndarray | None, seen: np.ndarray, ranges: np.ndarray,
                        bearings: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray] | None:
        """``(sum of trace(P), final trace(P), final state, final P)`` of :meth:`uncertainty`'s
        loop in one compiled call.

        The same predicts (the filter's noise and calibration) and zero-innovation updates
        (the filter's own update kernel), without a call into the filter per tick; the
        predict's products are summed in scalars, so the numbers agree with the loop to
        round-off. ``None`` where it does not apply (no numba, a filter other than the
        standard euler one, a tick whose update fails: the loop then raises as the
        filter does).
        """
        kernels = load_kernels()
        corr = ekf.correction
        if not kernels.HAVE_NUMBA or corr.name != "numba" or corr.linearization != "standard" \
                or ekf.motion != "euler":
            return None
        noise = ekf.noise
        u = noise.corrected(np.asarray(commands, float).reshape(-1, 2))
        qs = noise.step_noises(u)
        if turn_q is not None:
            qs[:, 1, 1] = turn_q
        x, P = np.array(start[0], float), np.array(start[1], float, order="C")
        totals = np.empty(3)
        kernels.simulate_trace(x, P, np.ascontiguousarray(u), qs, np.array(noise.Cx, float),
                               float(noise.dt), np.ascontiguousarray(seen), np.ascontiguousarray(ranges),
                               np.ascontiguousarray(bearings), np.array(noise.R, float), totals)
        if totals[0] != kernels.UPDATE_OK:
            return None
        return float(totals[1]), float(totals[2]), x, P

    def simulate(self, context: DecisionContext, action, ekf: EKFSLAM | None = None) -> float:
        """Score of ``action`` (lower is better): the filter simulated along its trajectory."""
        context = _require_target(context, self.name)
        commands, poses = self.rollout(context, self.trajectory(context, action))
        return self.uncertainty(context, commands, poses, ekf)

    def decision_costs(self, scores: np.ndarray, turning: np.ndarray) -> np.ndarray:
        """Costs ``J`` (step 5) of candidates with simulated ``scores`` and ``turning`` (rad).

        Row 0 is the straight line; ``inf`` scores (blocked) stay ``inf``.
        """
        scores, turning = np.asarray(scores, float), np.asarray(turning, float)
        finite = np.isfinite(scores)
        if not finite.any():
            return scores.copy()
        # the straight line is the reference; when it is blocked, the best open candidate is
        ref = 0 if finite[0] else int(np.argmin(np.where(finite, scores, np.inf)))
        costs = scores / max(float(scores[ref]), 1e-300) + self.turn_cost * (turning - turning[ref])
        if finite[0]:
            costs[1:] += self.gain_threshold
        return np.where(finite, costs, np.inf)

    # ------------------------------------------------------------------ decision
    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """The candidate with the lowest decision cost (see the class docstring)."""
        context = _require_target(context, self.name)
        actions = self.candidates()
        all_goals = np.stack([self.trajectory(context, a) for a in actions])
        all_commands, all_poses, ticks = self.rollout_many(context, all_goals)
        plans = [(c[:t], p[:t]) for c, p, t in zip(all_commands, all_poses, ticks, strict=False)]
        # both the planned curve and where the follower is expected to drive must be clear:
        # a goal behind the robot makes the PD follower sweep a wide arc off the curve
        paths = [np.vstack((self.path_points(context, g), self.path_points(context, p)))
                 for g, (_, p) in zip(all_goals, plans, strict=False)]
        low, first = self.path_clearance(context, paths)
        # a robot already closer than the clearance may stay that close (it has to leave
        # somehow), but no path may take it closer still
        clearance = context.safety.margin if self.clearance is None else self.clearance
        ok = low >= np.minimum(clearance, first) - 1e-9
        scores = np.full(len(actions), np.inf)
        ekf = self.scratch_filter(context)
        if ok.any():
            ekf.set_state(context.state, context.covariance)
            start = (ekf.state, ekf.covariance)
        for i in np.flatnonzero(ok).tolist():
            commands, poses = plans[i]
            scores[i] = self._uncertainty(context, commands, poses, ekf, start)[0]
        turning = np.abs(all_commands[:, :, 1]).sum(axis=1) * float(context.dt) * float(
            np.asarray(context.odometry_scale, float).reshape(2)[1])
        costs = self.decision_costs(scores, turning)
        if np.isfinite(costs).any():
            best = int(np.argmin(costs))
            # the straight line keeps ties (up to round-off)
            if np.isfinite(costs[0]) and costs[0] <= costs[best] + 1e-9 * max(1.0, abs(costs[best])):
                best = 0
        else:
            best = int(np.argmax(low))  # all blocked: the one that keeps farthest away (first on ties)
        self.last_candidates, self.last_scores, self.last_choice = actions, scores, best
        self.last_turning, self.last_costs, self.last_clearance = turning, costs, low
        return actions[best].copy()
