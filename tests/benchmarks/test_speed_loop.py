"""Speed of the closed loop (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_loop.py --benchmark-enable --benchmark-only``.

The ``LowLevel-v0 step vs physics`` group times one step of the low-level environment on
wall-1 (a whole 25-tick trajectory with random actions, and the next sensing location)
beside the 500 raw ``mj_step`` calls of its physics on the same model, in the same run:
the step's ``extra_info`` holds the physics median measured alongside and their ratio.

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


def test_low_level_env_step_vs_physics(benchmark):
    """One LowLevel-v0 step (wall-1, random actions); ``extra_info``: the raw physics and the ratio."""
    benchmark.group = "LowLevel-v0 step vs physics (wall-1)"
    env = _low_level_wall_1()
    world = env.unwrapped.episode.world
    physics: list[float] = []

    def step():
        # the physics reference interleaved with the steps, so both see the same machine load
        physics.append(_raw_physics(world, env.unwrapped.config.n_goals))
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()

    benchmark(step)
    reference = float(np.median(physics))
    step_s = benchmark.stats.stats.median - reference  # the callable times one reference too
    benchmark.extra_info.update({"physics_median_ms": round(reference * 1e3, 3),
                                 "step_median_ms": round(step_s * 1e3, 3),
                                 "step_over_physics": round(step_s / reference, 2)})
    assert world.tick > 0 and reference > 0


def test_low_level_env_physics_only(benchmark):
    """The physics of one LowLevel-v0 step alone: 25 ticks of bare ``mj_step`` on wall-1's model."""
    benchmark.group = "LowLevel-v0 step vs physics (wall-1)"
    env = _low_level_wall_1()
    world = env.unwrapped.episode.world
    benchmark(_raw_physics, world, env.unwrapped.config.n_goals)
    assert world.n_substeps == 20
