"""The stepping API: one arena, one robot, its sensors, at the 0.1 s control tick.

``World.reset(seed)`` builds (or reuses) the MuJoCo model of the scenario's arena for that
seed and returns tick 0; ``World.step((v, w))`` runs the physics substeps of one control
tick and returns the tick's :class:`~trajslam_bench.world.frame.SensorFrame`. Everything
random (layout, sensor noise) comes from generators seeded by ``reset``.

A world pickles and deep-copies at any point, and the copy continues bit for bit as the
original would: the ``MjModel`` travels as MuJoCo pickles it, the ``MjData`` as its
integration state (``mj_getState(mjSTATE_INTEGRATION)``: time, qpos, qvel, act, warm start,
controls, applied forces, ...) plus the sensor readings and warning counters, and the
``MjSpec`` (which does not pickle) is rebuilt from the arena the first time it is needed.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from trajslam_bench.noise import DEFAULT_NOISE, NoiseProfile, get_profile
from trajslam_bench.timing import Timings
from trajslam_bench.world.arena import Arena
from trajslam_bench.world.errors import ArenaError, PhysicsError
from trajslam_bench.world.frame import SensorFrame
from trajslam_bench.world.mjcf_builder import ROBOT_PREFIX, build_spec, compile_model
from trajslam_bench.world.robot import RobotSpec
from trajslam_bench.world.scenarios import Scenario, get_scenario, is_registered
from trajslam_bench.world.sensors import LandmarkDetector, Lidar, LidarConfig

__all__ = ["World", "CONTROL_DT"]

CONTROL_DT = 0.1
"""Control tick (s): one short-term goal, one filter predict, one scan."""

_TIP_COS = np.cos(np.radians(45))
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class World:
    """A scenario's arena with the differential-drive robot and its sensors, on MuJoCo.

    Args:
        scenario: a registered scenario name, a path to an MJCF arena file, or a
            :class:`~trajslam_bench.world.scenario.Scenario`.
        noise: noise profile (name or object) whose ``sim_q`` / ``sim_r`` the sensors use.
        lidar: the LIDAR fan; default 120 rays at 3 deg, 0.6 m.
        dt: control tick (s); must be a whole number of physics timesteps.
    """

    def __init__(self, scenario: str | Scenario = "landmarks-15", *, noise: str | NoiseProfile = DEFAULT_NOISE,
                 lidar: LidarConfig | None = None, dt: float = CONTROL_DT) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else get_scenario(scenario)
        self.noise = get_profile(noise)
        # standard deviations, derived once rather than every tick
        self._odometry_std = np.sqrt(self.noise.sim_q)
        self._landmark_std = np.sqrt(self.noise.sim_r)
        self.lidar_config = lidar or LidarConfig()
        if not dt > 0:
            raise ValueError(f"control tick dt must be > 0, got {dt}")
        self.dt = float(dt)
        self._master = np.random.default_rng()
        self._model_key: tuple[str, int, int | None] | None = None
        self.arena: Arena | None = None
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._mjspec: mujoco.MjSpec | None = None
        self.episode_seed: int | None = None
        self.tick = 0
        self.frame: SensorFrame | None = None
        self.timings = Timings("physics", "sensing")
        """Seconds spent in physics substeps and in sensing since construction."""

    # --- lifecycle ----------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> SensorFrame:
        """Start an episode and return its tick-0 frame.

        With a seed, the episode is the one that seed defines (arena and noise), and the
        world's generator is reseeded so later ``reset()`` calls without a seed follow a
        reproducible sequence of episodes.
        """
        if seed is not None:
            seed = int(seed)
            self._master = np.random.default_rng(seed)
            episode_seed = seed
        else:
            episode_seed = int(self._master.integers(0, 2**31 - 1))
        self.episode_seed = episode_seed
        key = (self.scenario.name, self.scenario.version, episode_seed if self.scenario.randomized else None)
        if key != self._model_key:
            self._load(self.scenario.make(episode_seed))
            self._model_key = key
        self._rng = np.random.default_rng([episode_seed, 0x5E45])
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._warnings = self._warning_count()
        self.tick = 0
        self._wheel_angles = self._live.qpos[self._wheel_qpos].copy()
        self.frame = self._sense(np.zeros(2), np.zeros(2), collided=False)
        return self.frame

    def _load(self, arena: Arena) -> None:
        model, mjspec = compile_model(arena)
        ratio = self.dt / model.opt.timestep
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"dt={self.dt} is not a whole number of physics timesteps ({model.opt.timestep})")
        self.arena, self.model, self._mjspec = arena, model, mjspec
        self.data = mujoco.MjData(model)
        self.n_substeps = int(round(ratio))
        self.robot = RobotSpec.from_model(model, ROBOT_PREFIX)
        self._base_body = int(model.geom(f"{ROBOT_PREFIX}chassis").bodyid[0])
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self._free_qpos = int(model.jnt_qposadr[free[0]])
        self._wheel_qpos = np.array([model.joint(f"{ROBOT_PREFIX}wheel_left").qposadr[0],
                                     model.joint(f"{ROBOT_PREFIX}wheel_right").qposadr[0]])
        self._lidar_z = float(model.site(f"{ROBOT_PREFIX}lidar").pos[2])
        self._bumper = int(model.sensor_adr[model.sensor(f"{ROBOT_PREFIX}bumper").id])
        self.lidar = Lidar(model, self.lidar_config, exclude_body=self._base_body)
        self.detector = LandmarkDetector(model, arena.landmarks, self.lidar_config.max_range,
                                         exclude_body=self._base_body)

    # --- the tick ----------------------------------------------------------------------
    def step(self, command) -> SensorFrame:
        """Apply ``command = (v, w)`` for one control tick and return the sensed frame.

        Raises:
            RuntimeError: before ``reset``.
            ValueError: a command that is not two finite numbers.
            PhysicsError: the simulation produced NaNs, warnings, or tipped the robot.
        """
        if self.data is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(command, dtype=float).reshape(-1)
        if u.shape != (2,) or not (math.isfinite(u[0]) and math.isfinite(u[1])):
            raise ValueError(f"command must be two finite numbers (v, w), got {command!r}")
        with self.timings.timed("physics"):
            collided = self.physics_step(u)
        with self.timings.timed("sensing"):
            # fancy indexing copies: the new angles are this tick's and the next tick's reference
            wheels = self.data.qpos[self._wheel_qpos]
            wheel_speeds = (wheels - self._wheel_angles) / self.dt
            self._wheel_angles = wheels
            # what ``rng.normal(0.0, std)`` draws, bit for bit (``0.0 + std * z``), at a sixth of
            # its cost: numpy's broadcasting path for array arguments is slow for two numbers
            noise = self._rng.standard_normal(2) * self._odometry_std + 0.0
            odometry = self.robot.body_velocity(wheel_speeds) + noise
            self.tick += 1
            self.frame = self._sense(odometry, u, collided)
        return self.frame

    def physics_step(self, u: np.ndarray) -> bool:
        """Run the substeps of one tick under command ``u``; return whether a wall was touched."""
        m, d = self.model, self._live
        d.ctrl[:] = self.robot.wheel_speeds(float(u[0]), float(u[1]))
        # the bumper touch sensor sums contact normal forces over the chassis side; reading
        # one float per substep is far cheaper than scanning d.contact from Python
        bumper, touched = self._bumper, 0.0
        sensordata = d.sensordata
        for _ in range(self.n_substeps):
            mujoco.mj_step(m, d)
            touched += sensordata[bumper]
        self._check_physics()
        return touched > 0.0

    def _check_physics(self) -> None:
        d = self._live
        # a NaN or an infinity anywhere makes the sum non-finite, so one reduction per array
        # decides the common case; only a non-finite sum (also finite values overflowing)
        # is looked at element by element
        if not (math.isfinite(d.qpos.sum()) and math.isfinite(d.qvel.sum())) and \
                not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise PhysicsError(f"non-finite state at tick {self.tick + 1} (episode seed {self.episode_seed})")
        count = self._warning_count()
        if count != self._warnings:
            names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(d.warning.number)]
            self._warnings = count
            raise PhysicsError(f"MuJoCo warnings at tick {self.tick + 1}: {', '.join(names)}")
        a = self._free_qpos + 4
        qx, qy = float(d.qpos[a]), float(d.qpos[a + 1])
        up = 1 - 2 * (qx ** 2 + qy ** 2)  # z-component of the chassis' up axis
        if up < _TIP_COS:
            raise PhysicsError(f"robot tipped over at tick {self.tick + 1} (tilt {np.degrees(np.arccos(up)):.0f} deg)")

    def _warning_count(self) -> int:
        return int(self._live.warning.number.sum())

    def _sense(self, odometry: np.ndarray, command: np.ndarray, collided: bool) -> SensorFrame:
        pose = self.pose
        origin = np.array([pose[0], pose[1], float(self._live.qpos[self._free_qpos + 2]) + self._lidar_z])
        ranges = self.lidar.scan(self.data, origin, pose[2], self._rng)
        ids, lm_range, lm_bearing = self.detector.observe(self.data, origin, pose[2], self._landmark_std, self._rng)
        return SensorFrame(tick=self.tick, pose_true=pose, odometry=np.asarray(odometry, float),
                           scan_angles=self.lidar.angles, scan_ranges=ranges, landmark_ids=ids,
                           landmark_ranges=lm_range, landmark_bearings=lm_bearing, collided=collided,
                           command=np.asarray(command, float))

    # --- pickling -----------------------------------------------------------------------
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_mjspec"] = None  # MjSpec does not pickle; rebuilt from the arena on demand
        if is_registered(self.scenario):
            # a registered scenario travels as its name (its generator may be a closure)
            state["scenario"] = (self.scenario.name, self.scenario.version)
        data = state.pop("data")
        if data is not None:
            physics = np.empty(mujoco.mj_stateSize(self.model, _STATE))
            mujoco.mj_getState(self.model, data, physics, _STATE)
            state["_physics"] = {"state": physics, "sensordata": data.sensordata.copy(),
                                 "warnings": [(w.number, w.lastinfo) for w in data.warning]}
        return state

    def __setstate__(self, state: dict) -> None:
        physics = state.pop("_physics", None)
        if isinstance(state["scenario"], tuple):
            name, version = state["scenario"]
            scenario = get_scenario(name)
            if scenario.version != version:
                raise ArenaError(f"cannot restore the world: scenario {name!r} is version {scenario.version} "
                                 f"here, the pickled world ran version {version}")
            state["scenario"] = scenario
        self.__dict__.update(state)
        self.data = None
        if physics is not None:
            data = mujoco.MjData(self.model)
            mujoco.mj_setState(self.model, data, physics["state"], _STATE)
            # derived quantities (poses, contacts) consistent with the state; the next
            # mj_step recomputes them from the integration state alone either way
            mujoco.mj_forward(self.model, data)
            data.sensordata[:] = physics["sensordata"]
            for w, (number, lastinfo) in zip(data.warning, physics["warnings"], strict=False):
                w.number, w.lastinfo = number, lastinfo
            self.data = data

    # --- state --------------------------------------------------------------------------
    @property
    def _live(self) -> mujoco.MjData:
        # the simulation state exists from the first reset() on
        if self.data is None:
            raise RuntimeError("call reset() first: there is no model yet")
        return self.data

    @property
    def mjspec(self) -> mujoco.MjSpec | None:
        """The editable MuJoCo model of the current arena (``None`` before ``reset``)."""
        if self._mjspec is None and self.arena is not None:
            self._mjspec = build_spec(self.arena)
        return self._mjspec

    @property
    def pose(self) -> np.ndarray:
        """True planar pose ``(x, y, theta)`` of the robot."""
        # Python floats: the same IEEE arithmetic as numpy scalars, without their overhead
        px, py, _, w, x, y, z = self._live.qpos[self._free_qpos: self._free_qpos + 7].tolist()
        theta = float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        return np.array([px, py, theta])

    @property
    def xml(self) -> str:
        """Standalone MJCF text of the current model (``mujoco.MjModel.from_xml_string`` loads it)."""
        if self.mjspec is None:
            raise RuntimeError("call reset() first: there is no model yet")
        return self.mjspec.to_xml()

    @property
    def landmarks(self) -> np.ndarray:
        """True landmark positions ``(L, 2)`` of the current arena."""
        if self.arena is None:
            raise RuntimeError("call reset() first: there is no arena yet")
        return self.arena.landmarks
