"""Speed of the closed loop (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_loop.py --benchmark-enable --benchmark-only``.

The ``LowLevel-v0 step vs physics`` group times one step of the low-level environment on
wall-1 (a whole 25-tick trajectory with random actions, and the next sensing location)
beside the raw ``mj_step`` calls of its own physics (its ticks' wheel commands replayed from
the state it started in), in the same run: the step's ``extra_info`` holds the physics
median measured alongside and their ratio.

The ``closed-loop tick`` group compares the suite's tick (physics, scan, landmarks, filter
with 30 landmarks, mapper, controller) with a thesis-style stack driven by the *same*
physics: a Shapely LIDAR and line-of-sight test, a dense full-width EKF (given the true
correspondences, which only flatters it) and a pure-Python Bresenham mapper. The
references live in the sibling benchmark modules.
"""

from __future__ import annotations

import time

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from shapely.geometry import LineString, Polygon
from test_speed_ekf import DenseEKFSLAM
from test_speed_mapper import reference_update
from test_speed_world import shapely_scan

from trajslam_bench.control import PDFollower
from trajslam_bench.bench import run_episode
from trajslam_bench.envs import Episode, EpisodeConfig
from trajslam_bench.geometry import wrap_angle
from trajslam_bench.mapping import UNKNOWN

CENTER = np.array([1.5, 1.5])
RADIUS = 0.3


def _circle_goal(pose: np.ndarray) -> np.ndarray:
    """A goal a little ahead on a circle around the arena centre (clear of every wall)."""
    phi = np.arctan2(pose[1] - CENTER[1], pose[0] - CENTER[0]) + 0.15
    return CENTER + RADIUS * np.array([np.cos(phi), np.sin(phi)])


def _mapped_episode() -> Episode:
    """landmarks-30 with the robot on the circle and all 30 landmarks already in the filter."""
    episode = Episode(EpisodeConfig(scenario="landmarks-30"))
    episode.reset(12)
    q = episode.world.data.qpos
    q[0:2] = CENTER + (RADIUS, 0.0)
    q[3:7] = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]  # heading +y, along the circle
    lms = episode.arena.landmarks
    x = np.concatenate([[*q[0:2], np.pi / 2], lms.reshape(-1)])
    P = np.eye(x.size) * 1e-4
    episode.ekf.set_state(x, P)
    episode.ekf.slot_ids[:] = []
    episode.ekf.slot_ids.extend(range(len(lms)))
    return episode


def test_closed_loop_tick_suite(benchmark):
    benchmark.group = "closed-loop tick (30 landmarks)"
    episode = _mapped_episode()
    benchmark(lambda: episode._tick(_circle_goal(episode.ekf.pose)))
    assert not episode.collided


class ThesisStyleTick:
    """The original 2D stack's sensing, filter and mapper around the same MuJoCo physics."""

    def __init__(self, episode: Episode) -> None:
        world = episode.world
        self.world = world
        self.polygons = [Polygon(b.corners()) for b in world.arena.boxes]
        self.landmarks = world.arena.landmarks
        ekf = episode.ekf
        self.ekf = DenseEKFSLAM(ekf.state, ekf.covariance, ekf.control_noise, ekf.R, ekf.state_noise)
        self.spec = episode.spec
        self.grid = np.full(self.spec.shape, UNKNOWN, np.uint8)
        self.occupied = np.zeros(self.spec.shape, bool)
        self.follower = PDFollower()
        self.angles = world.lidar.angles
        self.rng = np.random.default_rng(0)

    def tick(self) -> None:
        world, ekf = self.world, self.ekf
        est = ekf.x[:3]
        command = np.asarray(self.follower.command(est, _circle_goal(est)))
        wheels0 = world.data.qpos[world._wheel_qpos].copy()
        world.physics_step(command)
        odometry = world.robot.body_velocity((world.data.qpos[world._wheel_qpos] - wheels0) / world.dt)
        pose = world.pose
        ranges = shapely_scan(pose[:2], self.angles + pose[2], self.polygons, 0.6)
        ekf.predict(odometry, world.dt)
        for j, lm in enumerate(self.landmarks):
            d = lm - pose[:2]
            r = np.hypot(*d)
            if r > 0.6:
                continue
            ray = LineString([pose[:2], pose[:2] + d * (1 - 0.03 / max(r, 1e-9))])
            if any(ray.intersects(p) for p in self.polygons):
                continue
            ekf.update((r, wrap_angle(np.arctan2(d[1], d[0]) - pose[2])), j)
        reference_update(self.grid, self.occupied, self.spec, ekf.x[:3], self.angles, ranges, 0.6)


def test_closed_loop_tick_thesis_style(benchmark):
    benchmark.group = "closed-loop tick (30 landmarks)"
    ref = ThesisStyleTick(_mapped_episode())
    benchmark(ref.tick)


def test_full_episode_wall_1(benchmark):
    """10 trajectories x 25 ticks, nearest-landmark + shortest-path; shares in extra_info."""
    benchmark.group = "episode (wall-1, 10 x 25 ticks)"
    episode = Episode(EpisodeConfig(scenario="wall-1", stop_when_all_discovered=False))
    results = []
    benchmark(lambda: results.append(run_episode(episode, "nearest-landmark", "shortest-path", seed=12)))
    last = results[-1]
    total = sum(last["timings_s"].values())
    benchmark.extra_info.update({f"share_{k}": round(v / total, 3) for k, v in last["timings_s"].items()})
    benchmark.extra_info["ticks"] = last["ticks"]


@pytest.mark.parametrize("n_envs", [2])
def test_low_level_env_steps_per_second_subproc(benchmark, n_envs):
    """One LowLevel step (a whole 25-tick trajectory) across a 2-process SubprocVecEnv."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from trajslam_bench.envs import LowLevelEnv

    benchmark.group = "LowLevel-v0 vector env"
    venv = SubprocVecEnv([lambda: LowLevelEnv("landmarks-30") for _ in range(n_envs)], start_method="fork")
    try:
        venv.seed(0)
        venv.reset()
        actions = np.zeros((n_envs, 3), np.float32)
        benchmark(venv.step, actions)
        benchmark.extra_info["env_steps_per_call"] = n_envs
    finally:
        venv.close()


def _low_level_wall_1():
    env = gym.make("trajslam_bench/LowLevel-v0", scenario="wall-1")
    env.reset(seed=3)
    env.action_space.seed(3)
    return env


def _raw_physics(world, ticks: int = 25) -> float:
    """Seconds of ``ticks`` control ticks' worth of bare ``mj_step`` calls from ``world``'s state now."""
    model = world.model
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, world.data)  # the robot where it is, under its last command
    start = time.perf_counter()
    mujoco.mj_step(model, data, nstep=ticks * world.n_substeps)
    return time.perf_counter() - start


def _replay(model, start: mujoco.MjData, controls: list[np.ndarray], n_substeps: int) -> tuple[float, np.ndarray]:
    """Seconds of the bare ``mj_step`` calls of a step's own ticks, replayed from its start state."""
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, start)
    t0 = time.perf_counter()
    for ctrl in controls:
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data, nstep=n_substeps)
    return time.perf_counter() - t0, data.qpos.copy()


def test_low_level_env_step_vs_physics(benchmark):
    """One LowLevel-v0 step (wall-1, random actions) against its own physics.

    Each round records the wheel commands the step's ticks send and, outside the timed
    step, replays them with bare ``mj_step`` calls from the state the step started in: the
    same integration, so the same final state. ``extra_info`` holds that reference
    (``own_physics_median_ms``) and ``step_over_own_physics``, and also the older reference
    (``still_physics_*``: as many ticks as a trajectory has goals, from where the step
    ended, under its last command, where the robot has stopped and the solver has little
    to do, so it flatters the ratio's denominator about 2x).
    """
    benchmark.group = "LowLevel-v0 step vs physics (wall-1)"
    env = _low_level_wall_1()
    world = env.unwrapped.episode.world
    n_goals = env.unwrapped.config.n_goals
    controls: list[np.ndarray] = []
    physics_step = world.physics_step

    def recording(u):
        touched = physics_step(u)
        controls.append(world.data.ctrl.copy())
        return touched

    world.physics_step = recording
    own: list[float] = []
    still: list[float] = []
    pending: dict = {}

    def settle() -> None:
        # the previous round's reference, then a fresh start state (untimed)
        if pending:
            seconds, qpos = _replay(world.model, pending["start"], pending["controls"], world.n_substeps)
            assert np.array_equal(qpos, world.data.qpos), "the replay must integrate the same physics"
            own.append(seconds)
            still.append(_raw_physics(world, n_goals))
        if pending.get("done"):
            env.reset()
        start = mujoco.MjData(world.model)
        mujoco.mj_copyData(start, world.model, world.data)
        controls.clear()
        pending.clear()
        pending.update(start=start, controls=controls)

    def step():
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        pending["done"] = terminated or truncated

    benchmark.pedantic(step, setup=settle, rounds=40, warmup_rounds=0, iterations=1)
    settle()
    step_s = benchmark.stats.stats.median
    own_s, still_s = float(np.median(own)), float(np.median(still))
    benchmark.extra_info.update({"own_physics_median_ms": round(own_s * 1e3, 3),
                                 "step_median_ms": round(step_s * 1e3, 3),
                                 "step_over_own_physics": round(step_s / own_s, 2),
                                 "still_physics_median_ms": round(still_s * 1e3, 3),
                                 "step_over_still_physics": round(step_s / still_s, 2)})
    assert world.tick > 0 and own_s > 0


def test_low_level_env_physics_only(benchmark):
    """The physics of one LowLevel-v0 step alone: 25 ticks of bare ``mj_step`` on wall-1's model."""
    benchmark.group = "LowLevel-v0 step vs physics (wall-1)"
    env = _low_level_wall_1()
    world = env.unwrapped.episode.world
    benchmark(_raw_physics, world, env.unwrapped.config.n_goals)
    assert world.n_substeps == 20
