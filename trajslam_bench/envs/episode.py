"""The closed loop of one exploration episode (thesis fig. 4.1), shared by every entry point.

An :class:`Episode` owns the world, the EKF-SLAM, the occupancy-grid mapper and the PD
follower, and advances in *decisions*:

1. a sensing location is chosen (:meth:`Episode.set_target` from a high-level action, or
   :meth:`Episode.set_target_point` for scenarios with prescribed locations);
2. a trajectory to it is shaped (:meth:`Episode.run_trajectory` with a low-level action),
   discretised into ``n_goals`` short-term goals, one per 0.1 s control tick;
3. each tick: PD command from the *estimated* pose -> physics -> sensors -> filter
   predict/update -> mapper update. Data flows one way; nothing here looks at the truth
   except to score.

The Gymnasium environments of both levels and the episode runner all drive this class, so a
policy is trained and scored on exactly the same loop.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from trajslam_bench.contract import DecisionContext, Truth
from trajslam_bench.control import GoalTracker, PDGains
from trajslam_bench.envs.config import GRID_VIEWS, EpisodeConfig
from trajslam_bench.envs.progress import ExplorationProgress
from trajslam_bench.envs.results import TickRecord, TrajectoryLog, TrajectoryResult
from trajslam_bench.estimation import EKFSLAM, EstimationError, TraceRecorder
from trajslam_bench.mapping import OccupancyGridMapper, map_quality
from trajslam_bench.metrics import coverage, trajectory_rmse
from trajslam_bench.noise import get_profile
from trajslam_bench.planning import NoValidSensingLocation, Trajectory, make_trajectory
from trajslam_bench.planning.collision import ClearanceMap, sweep_footprint
from trajslam_bench.planning.sensing import place_sensing_location
from trajslam_bench.timing import Timings
from trajslam_bench.world import Arena, PhysicsError, World

# the settings and the results live in modules of their own; imported from here too
__all__ = ["EpisodeConfig", "Episode", "TrajectoryResult", "TrajectoryLog", "TickRecord", "GRID_VIEWS"]


class Episode:
    """One exploration episode: world, filter, mapper and follower, advanced by decisions.

    Args:
        config: the episode's settings.
        on_tick: optional observer called with a :class:`TickRecord` after every tick.
        record_trace: keep a :class:`~trajslam_bench.estimation.TraceRecorder` of the
            filter (see :meth:`save_trace`).

    After :meth:`reset`, ``progress`` (:class:`~trajslam_bench.envs.progress.ExplorationProgress`)
    follows the distance travelled, the discoveries and a sample per trajectory.
    """

    def __init__(self, config: EpisodeConfig | None = None, on_tick: Callable[[TickRecord], None] | None = None,
                 record_trace: bool = False) -> None:
        self.config = config or EpisodeConfig()
        self.record_trace = record_trace
        self.recorder: TraceRecorder | None = None
        self.world = World(self.config.scenario, noise=self.config.noise, lidar=self.config.lidar)
        self.filter_profile = get_profile(self.config.filter_noise or self.config.noise)
        self.on_tick = on_tick
        self.timings = Timings("filter", "mapper", "planning")
        self.ekf: EKFSLAM | None = None

    # ------------------------------------------------------------------ lifecycle
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (see :meth:`World.reset` for the seed semantics)."""
        frame = self.world.reset(seed)
        arena = self._truth_arena
        cfg = self.config
        self.ekf = EKFSLAM(x0=arena.start_pose, noise=self.filter_profile, dt=self.world.dt,
                           known_correspondence=cfg.known_correspondence, association=cfg.association)
        self.spec = arena.grid_spec(cfg.grid_resolution)
        self.mapper = OccupancyGridMapper(self.spec)
        # the follower's own turn-rate limit (4 rad/s) sits well below the wheels' 12.5 rad/s:
        # spinning at the wheel limit scrubs the tyres and wrecks the odometry
        self.max_v = min(cfg.max_v, self.world.robot.max_v)
        self.max_w = min(cfg.max_w, self.world.robot.max_w)
        self.tracker: GoalTracker | None = None
        self._clearance: tuple[int, ClearanceMap] | None = None
        self._placements: tuple[int, dict] | None = None
        self._ground_truth: np.ndarray | None = None
        self._backoff: TrajectoryLog | None = None
        self.discovered = np.zeros(len(arena.landmarks), np.bool_)
        self.frame = frame
        self.tick = 0
        self.trajectories: list[TrajectoryResult] = []
        self.location = arena.start_pose[:2].copy()
        # the estimated positions driven so far (map channels draw it; an agent's context carries it)
        self._path: list[np.ndarray] = [np.asarray(self.ekf.pose, float)[:2].copy()]
        self.target: np.ndarray | None = None
        self.trajectory: Trajectory | None = None
        self.prev_action = np.zeros(3)
        self.collided = False
        self.aborted: str | None = None
        self.follow_fixed = self.has_fixed_locations
        self.recorder = TraceRecorder(self.ekf, arena.landmarks) if self.record_trace else None
        # tick 0 is a tick like the others (zero odometry): every row of a trace is
        # predict + updates, so it replays exactly
        self._filter_and_map(frame)
        self.discovered[frame.landmark_ids] = True
        self.progress = ExplorationProgress(self)

    # ------------------------------------------------------------------ status
    @property
    def arena(self) -> Arena | None:
        """The current episode's arena (ground truth; ``None`` before :meth:`reset`)."""
        return self.world.arena

    @property
    def _truth_arena(self) -> Arena:
        arena = self.world.arena
        if arena is None:
            raise RuntimeError("call reset() first: the episode has no arena yet")
        return arena

    @property
    def _filter(self) -> EKFSLAM:
        # ``ekf`` stays public and ``None`` before reset(): the environments test it to know
        if self.ekf is None:
            raise RuntimeError("call reset() first: the episode has no filter yet")
        return self.ekf

    @property
    def n_done(self) -> int:
        """Trajectories completed so far."""
        return len(self.trajectories)

    @property
    def has_fixed_locations(self) -> bool:
        """The scenario prescribes its sensing locations (S1..Sn)."""
        return len(self._truth_arena.sensing_locations) > 0

    @property
    def all_discovered(self) -> bool:
        return bool(self.discovered.all())

    @property
    def done(self) -> bool:
        """No further decision is due: collision, abort, all trajectories, everything seen,
        or (when ``follow_fixed``) every prescribed sensing location visited."""
        cfg = self.config
        return (self.collided or self.aborted is not None or self.n_done >= cfg.n_trajectories
                or (cfg.stop_when_all_discovered and self.all_discovered and not self.follow_fixed)
                or (self.follow_fixed and self.n_done >= len(self._truth_arena.sensing_locations)))

    @property
    def coverage(self) -> float:
        """Percentage of the arena's landmarks observed at least once."""
        return coverage(np.flatnonzero(self.discovered), len(self.discovered)) if len(self.discovered) else 100.0

    @property
    def path(self) -> np.ndarray:
        """``(k, 2)`` estimated positions of the robot so far: the start, then every tick."""
        return np.array(self._path, float).reshape(-1, 2)

    def truth(self) -> Truth:
        """Privileged ground truth for oracle heuristics."""
        return Truth(self._truth_arena.landmarks.copy(), self.discovered.copy(), self.world.pose)

    def context(self, level: str, privileged: bool = False) -> DecisionContext:
        """What the robot knows now, for an agent of ``level`` (``"high"`` or ``"low"``).

        ``truth`` (the true landmarks and pose) is filled in only for a ``privileged`` agent,
        one that declares it reads ground truth and is marked for it on the leaderboard.
        """
        cfg = self.config
        ekf = self._filter
        return DecisionContext(
            pose=ekf.pose, state=ekf.state, covariance=ekf.covariance, grid=self.mapper.grid.copy(),
            grid_spec=self.spec, scan_angles=self.frame.scan_angles, scan_ranges=self.frame.scan_ranges.copy(),
            sensing=cfg.sensing, Q=ekf.control_noise.copy(), R=ekf.R.copy(), Cx=ekf.state_noise.copy(),
            dt=self.world.dt, slip=ekf.slip.copy(), odometry_scale=ekf.odometry_scale.copy(),
            target=None if level == "high" or self.target is None else self.target.copy(),
            trajectory_kind=cfg.trajectory, n_goals=cfg.n_goals, action_scale=cfg.action_scale,
            max_v=self.max_v, max_w=self.max_w, robot_radius=cfg.safety.robot_radius, robot=self.world.robot,
            safety=cfg.safety, rotate=cfg.rotate, clearance_map=self.clearance_map(),
            placement_cache=self._placement_cache(), path=self.path, truth=self.truth() if privileged else None,
            sensing_sites=self._truth_arena.sensing_locations.copy() if level == "high" else np.zeros((0, 2)))

    def _placement_cache(self) -> dict:
        """Clear stretches of this tick's scan and map, shared by the agent's tries and the placement."""
        if self._placements is None or self._placements[0] != self.tick:
            self._placements = (self.tick, {})
        return self._placements[1]

    def clearance_map(self) -> ClearanceMap:
        """Distances to the map's occupied and unknown cells now (built once per tick, lazily)."""
        if self._clearance is None or self._clearance[0] != self.tick:
            # this tick's queries (its sensing locations, the sweep to one) lie within the
            # farthest sensing location of the robot: one transform over that disc's square
            around = (*self._filter.pose[:2], self.config.sensing.d_max)
            self._clearance = (self.tick, ClearanceMap(self.mapper.grid, self.spec, around=around))
        return self._clearance[1]

    # ------------------------------------------------------------------ decisions
    def set_target(self, action) -> dict:
        """Turn a high-level action into the next sensing location (valid region of 4.3.2).

        The location and the straight path to it keep ``safety.margin`` from the current
        scan's hits and from the walls already on the map. A robot inside the margin zone
        with no direction straight out of it first backs off (:meth:`back_off`) and the
        location is chosen from where it ends up. Returns the sensing-location details
        (snapped / clipped, ``backed_off``). When still no direction is valid the episode
        is aborted (``self.aborted`` says why) and ``{}`` is returned.
        """
        try:
            try:
                loc = self._sensing_location(action)
                backed_off = False
            except NoValidSensingLocation:
                self.back_off()
                if self.done:  # it touched something while backing off
                    return {}
                loc = self._sensing_location(action)
                backed_off = True
        except NoValidSensingLocation as exc:
            self.aborted = f"no valid sensing location: {exc}"
            return {}
        self.target = np.asarray(loc.position, float)
        return {"distance": loc.distance, "angle": loc.angle, "angle_snapped": loc.angle_snapped,
                "distance_clipped": loc.distance_clipped, "backed_off": backed_off}

    def _sensing_location(self, action):
        cfg = self.config
        with self.timings.timed("planning"):
            return place_sensing_location(self._filter.pose, action, self.frame.scan_angles, self.frame.scan_ranges,
                                          cfg.sensing, cfg.safety, self.clearance_map(), self._placement_cache())

    def back_off(self, max_distance: float = 0.1, step: float = 0.02) -> int:
        """Drive straight to the reachable point within ``max_distance`` that is farthest from obstacles.

        Used when the robot stands inside the margin zone and no direction leads out of it
        at once (a corner, a narrow gap). Directions are the scan's rays; the clearance is
        the distance to the nearest hit of the scan and to the nearest occupied cell of the
        map; the path to the point may not come closer to anything than the robot already
        is. The robot turns on the spot first (a round base never sweeps beyond its
        footprint doing so). The ticks are scored with the next trajectory. Returns the
        number of ticks driven (0: no direction gains clearance).
        """
        pose = self._filter.pose
        frame = self.frame
        hit = frame.scan_ranges < self.config.lidar.max_range - 1e-6
        world_angles = pose[2] + frame.scan_angles
        hits = pose[:2] + frame.scan_ranges[hit, None] * np.column_stack(
            (np.cos(world_angles[hit]), np.sin(world_angles[hit])))
        cmap = self.clearance_map()
        k = np.linspace(0.0, max_distance, int(np.ceil(max_distance / 0.005)) + 1)
        u = np.column_stack((np.cos(world_angles), np.sin(world_angles)))
        pts = pose[:2] + k[None, :, None] * u[:, None, :]  # (rays, samples, 2)
        c = cmap.clearance(pts.reshape(-1, 2)).reshape(pts.shape[:2])
        if len(hits):
            c = np.minimum(c, np.sqrt(((pts[:, :, None, :] - hits[None, None]) ** 2).sum(-1)).min(-1))
        # the clearance may not drop on the way: keep each ray's prefix that never gets closer
        ok = np.minimum.accumulate(c >= c[:, :1] - 1e-9, axis=1)
        gain = np.where(ok, c, -np.inf)
        ray, sample = np.unravel_index(int(np.argmax(gain)), gain.shape)
        if not gain[ray, sample] > c[ray, 0] + 1e-6:
            return 0
        end = pts[ray, sample]
        n = max(1, int(np.ceil(k[sample] / step)))
        goals = pose[:2] + np.linspace(1.0 / n, 1.0, n)[:, None] * (end - pose[:2])
        self.target = end.copy() if self.target is None else self.target
        log = self._follow(goals)
        log.backoff_ticks = log.ticks
        self._backoff = log
        if log.collided or log.aborted:
            self.target = end.copy()
            result = self._score(log, None)
            self.trajectories.append(result)
            self.progress.sample(result.rmse_landmarks)
            self.collided |= log.collided
            self.aborted = log.aborted or self.aborted
            self._backoff = None
        return log.ticks

    def set_target_point(self, point) -> None:
        """Use a prescribed world-frame sensing location (fixed-location scenarios)."""
        p = np.asarray(point, float).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"a sensing location must be two finite numbers, got {point!r}")
        self.target = p

    def run_trajectory(self, action) -> TrajectoryResult:
        """Shape the trajectory to the current target with a low-level action and follow it.

        Before driving, the planned goals are swept with the robot's footprint over the
        map (``predicted_collision`` of the result). Stops early on a collision (the
        trajectory and the episode end there). Physics or filter faults abort the episode
        and are reported in the result, not raised.
        """
        if self.target is None:
            raise RuntimeError("set a sensing location (set_target) before run_trajectory")
        if self.done:
            raise RuntimeError("the episode is over; call reset()")
        cfg = self.config
        with self.timings.timed("planning"):
            traj = make_trajectory(cfg.trajectory, self._filter.pose, self.target, action, n_goals=cfg.n_goals,
                                   action_scale=cfg.action_scale)
            predicted = sweep_footprint(self.clearance_map(), np.vstack((self._filter.pose[:2], traj.goals)),
                                        cfg.safety.robot_radius).as_dict()
        self.trajectory = traj
        backoff, self._backoff = self._backoff, None
        log = self._follow(traj.goals, before=backoff)
        result = self._score(log, predicted)
        self.trajectories.append(result)
        self.progress.sample(result.rmse_landmarks)
        self.collided |= log.collided
        if log.aborted:
            self.aborted = log.aborted
        self.location = self.target.copy()
        self.prev_action = np.asarray(traj.action, float)
        return result

    def _follow(self, goals: np.ndarray, before: TrajectoryLog | None = None) -> TrajectoryLog:
        """Drive the goal sequence tick by tick; the log of what the ticks produced, for scoring.

        ``before`` is the log of a back-off manoeuvre that is scored with these ticks: they
        are added to it.
        """
        cfg = self.config
        tracker = GoalTracker(goals, PDGains(), dt=self.world.dt, max_v=self.max_v, max_w=self.max_w,
                              rotate=cfg.rotate)
        self.tracker = tracker
        if before is None:
            log = TrajectoryLog(self._filter.n_landmarks, int(self.discovered.sum()))
        else:
            log = before
            log.backoff_ticks = before.ticks
        log.collided, log.aborted = False, None
        first = len(log.est)
        while not tracker.done:
            g = int(tracker.index[0])
            with self.timings.timed("planning"):
                command = tracker.command(self._filter.pose)
            try:
                summary = self._tick(command)
            except (PhysicsError, EstimationError) as exc:
                log.aborted = f"{type(exc).__name__}: {exc}"
                break
            tracker.advance()
            log.ticks += 1
            log.sum_trace_K += summary.trace_K
            log.sum_trace_P += summary.trace_P
            log.true.append(self.frame.pose_true)
            log.est.append(self._filter.pose)
            log.landmarks.append(self._filter.landmarks)
            if self.on_tick is not None:
                self.on_tick(TickRecord(self.tick, self.n_done, g, goals, self.target, self.frame.command,
                                        self.frame.pose_true, self._filter.state, self._filter.covariance, self.frame,
                                        self.frame.collided, summary))
            if self.frame.collided:
                log.collided = True
                break
        self._path.extend(pose[:2] for pose in log.est[first:])
        log.turn_ticks = int(tracker.held[0])
        return log

    def _tick(self, command):
        frame = self.world.step(command)
        summary = self._filter_and_map(frame)
        self.discovered[frame.landmark_ids] = True
        self.frame = frame
        self.tick += 1
        self.progress.tick(frame.pose_true)
        return summary

    def _filter_and_map(self, frame):
        with self.timings.timed("filter"):
            summary = self._filter.step_frame(frame)
            if self.recorder is not None:
                self.recorder.record(summary, frame.odometry, frame.observations, frame.pose_true)
        with self.timings.timed("mapper"):
            self.mapper.update(self._filter.pose, frame.scan_angles, frame.scan_ranges, self.config.lidar.max_range)
        return summary

    def _score(self, log: TrajectoryLog, predicted: dict | None) -> TrajectoryResult:
        steps = len(log.true)
        if steps:
            m = self._filter.n_landmarks
            padded = np.full((steps, m, 2), np.nan)
            for k, lm in enumerate(log.landmarks):
                padded[k, : len(lm)] = lm
            metrics = trajectory_rmse(np.array(log.true), np.array(log.est), self.landmark_truth(), padded)
        else:
            metrics = {"rmse_position": float("nan"), "rmse_orientation": float("nan"), "rmse_landmarks": float("nan")}
        return TrajectoryResult(
            index=self.n_done, steps=steps, rmse_position=metrics["rmse_position"],
            rmse_orientation=metrics["rmse_orientation"], rmse_landmarks=metrics["rmse_landmarks"],
            sum_trace_K=float(log.sum_trace_K), sum_trace_P=float(log.sum_trace_P), collided=bool(log.collided),
            target_error=float(np.linalg.norm(self.world.pose[:2] - self.target)),
            landmarks_discovered=int(self.discovered.sum()) - log.discovered_before,
            new_landmarks=self._filter.n_landmarks - log.n_before, aborted=log.aborted,
            turn_ticks=log.turn_ticks, backoff_ticks=log.backoff_ticks, predicted_collision=predicted)

    def landmark_truth(self) -> np.ndarray:
        """True position behind each landmark slot of the state ``(n, 2)`` (NaN: no true landmark)."""
        ids = np.asarray(self._filter.slot_ids, int)
        truth = np.full((len(ids), 2), np.nan)
        ok = (ids >= 0) & (ids < len(self._truth_arena.landmarks))
        truth[ok] = self._truth_arena.landmarks[ids[ok]]
        return truth

    def save_trace(self, path) -> None:
        """Write the filter's trace of this episode to ``path`` (``.npz``)."""
        if self.recorder is None:
            raise RuntimeError("the episode was not recording; create it with record_trace=True")
        self.recorder.save(path)

    def ground_truth_grid(self) -> np.ndarray:
        """The arena's true occupancy at the mapper's resolution (computed once per episode)."""
        if self._ground_truth is None:
            self._ground_truth = self._truth_arena.ground_truth_grid(self.spec)
        return self._ground_truth

    def map_quality(self) -> dict:
        """Map quality of the current grid against the arena's ground truth."""
        return map_quality(self.mapper.grid, self.ground_truth_grid(), self.spec)
