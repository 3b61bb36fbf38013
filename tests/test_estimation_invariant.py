"""The invariant EKF against an independent computation: a dense Kalman filter written in the
invariant error coordinates themselves, with Jacobians by finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM
from trajslam_bench.estimation.models import inverse_observation, motion_model, observation_model
from trajslam_bench.estimation.synthetic import KinematicStream, two_rings
from trajslam_bench.geometry import wrap_angle

J = np.array([[0.0, -1.0], [1.0, 0.0]])


def to_delta(x: np.ndarray) -> np.ndarray:
    """T(x): delta = T e, the theta column carrying J p for every position p of x."""
    n = x.size
    T = np.eye(n)
    for i in [0] + list(range(3, n, 2)):
        T[i:i + 2, 2] = J @ x[i:i + 2]
    return T


def jacobian(fn, at: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for k in range(at.size):
        d = np.zeros_like(at)
        d[k] = eps
        cols.append((fn(at + d) - fn(at - d)) / (2 * eps))
    return np.stack(cols, axis=-1)


class InvariantReference:
    """Dense EKF whose covariance is that of e = T(x)^-1 (true - x)."""

    def __init__(self, x0, Q, R, Cx, motion, dt):
        self.x, self.Pe = np.asarray(x0, float).copy(), np.zeros((3, 3))
        self.Q, self.R, self.Cx, self.motion, self.dt = Q, R, Cx, motion, dt

    def predict(self, u):
        x = self.x
        x_new = x.copy()
        x_new[:3] = motion_model(x[:3], u, self.dt, self.motion)

        def propagated_error(e):  # the error after propagating a true state x + T e
            true = x + to_delta(x) @ e
            true[:3] = motion_model(true[:3], u, self.dt, self.motion)
            d = true - x_new
            d[2] = wrap_angle(d[2])
            return np.linalg.solve(to_delta(x_new), d)

        def noise_error(n):  # the error a noisy command adds
            d = np.zeros_like(x_new)
            d[:3] = motion_model(x[:3], u + n, self.dt, self.motion) - x_new[:3]
            d[2] = wrap_angle(d[2])
            return np.linalg.solve(to_delta(x_new), d)

        F = jacobian(propagated_error, np.zeros(x.size))
        G = jacobian(noise_error, np.zeros(2))
        Ti = np.linalg.inv(to_delta(x_new))
        Cx = np.zeros((x.size, x.size))
        Cx[:3, :3] = self.Cx
        self.Pe = F @ self.Pe @ F.T + G @ self.Q @ G.T + Ti @ Cx @ Ti.T
        self.x = x_new

    def update(self, z, slot):
        x, i = self.x, 3 + 2 * slot

        def h(e):
            true = x + to_delta(x) @ e
            return observation_model(true[:3], true[i:i + 2])

        H = jacobian(h, np.zeros(x.size))
        y = np.asarray(z) - observation_model(x[:3], x[i:i + 2])
        y[1] = wrap_angle(y[1])
        S = H @ self.Pe @ H.T + self.R
        K = self.Pe @ H.T @ np.linalg.inv(S)
        self.x = x + to_delta(x) @ (K @ y)
        self.x[2] = wrap_angle(self.x[2])
        IKH = np.eye(x.size) - K @ H
        self.Pe = IKH @ self.Pe @ IKH.T + K @ self.R @ K.T

    def add(self, z):
        x = self.x
        p = inverse_observation(x[:3], z)

        def landmark_error(en):  # robot error and observation noise -> the new landmark's error
            e_r, n = en[:3], en[3:]
            true_r = x[:3] + to_delta(x[:3]) @ e_r
            return inverse_observation(true_r, np.asarray(z) + n) - p - e_r[2] * (J @ p)

        A = jacobian(landmark_error, np.zeros(5))
        Ar, An = A[:, :3], A[:, 3:]
        n = x.size
        Pe = np.zeros((n + 2, n + 2))
        Pe[:n, :n] = self.Pe
        Pe[n:, :n] = Ar @ self.Pe[:3, :]
        Pe[:n, n:] = Pe[n:, :n].T
        Pe[n:, n:] = Ar @ self.Pe[:3, :3] @ Ar.T + An @ self.R @ An.T
        self.Pe, self.x = Pe, np.concatenate([x, p])

    @property
    def P(self):
        T = to_delta(self.x)
        return T @ self.Pe @ T.T


@pytest.mark.parametrize("backend,motion", [("numba", "euler"), ("numpy", "arc")])
def test_invariant_ekf_equals_the_dense_filter_in_invariant_coordinates(backend, motion):
    stream = KinematicStream(two_rings(12), noise="calibrated", max_range=0.8, seed=4, x0=(1.0, 1.0, 1.6))
    ekf = EKFSLAM(x0=stream.x0, noise="calibrated", motion=motion, linearization="invariant",
                  known_correspondence=True, backend=backend, dt=stream.dt, odometry_scale=(1.0, 1.0),
                  slip=np.zeros((2, 2)))
    ref = InvariantReference(stream.x0, ekf.noise.Q, ekf.noise.R, ekf.noise.Cx, motion, stream.dt)
    slots: dict[int, int] = {}
    stream.reset()
    rng = np.random.default_rng(0)
    for _ in range(100):  # around the rings' centre, wobbling
        frame = stream.step((0.25, 0.25 + rng.uniform(-1.0, 1.0)))
        ekf.step(frame.odometry, frame.observations, frame.landmark_ids)
        ref.predict(frame.odometry)
        for z, lid in zip(frame.observations, frame.landmark_ids, strict=True):
            if int(lid) in slots:
                ref.update(z, slots[int(lid)])
            else:
                slots[int(lid)] = len(slots)
                ref.add(z)
    assert len(slots) >= 6
    np.testing.assert_allclose(ekf.state, ref.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ekf.covariance, ref.P, rtol=1e-6, atol=1e-11)


def test_invariant_ekf_gains_no_heading_information_from_a_global_rotation():
    # nothing anchors the map's heading but the start pose's prior: with (almost) exact
    # odometry the heading's variance must stay at that prior however often landmarks are
    # seen again. The standard EKF's Jacobians at the moving estimate make it believe it
    # learned the heading (Huang, Mourikis and Roumeliotis 2008); the invariant one cannot.
    prior = 1e-3
    stream = KinematicStream(two_rings(12), noise="calibrated", max_range=0.8, seed=2, x0=(1.0, 1.0, 1.6))
    found = {}
    for lin in ("standard", "invariant"):
        ekf = EKFSLAM(x0=stream.x0, P0=np.diag([0.0, 0.0, prior]), Q=np.diag([1e-12, 1e-12]),
                      R=EKFSLAM(noise="calibrated").noise.R, Cx=np.zeros((3, 3)), linearization=lin,
                      known_correspondence=True, dt=stream.dt)
        stream.reset()
        rng = np.random.default_rng(1)
        for _ in range(150):
            frame = stream.step((0.25, 0.25 + rng.uniform(-1.0, 1.0)))
            ekf.step(frame.odometry, frame.observations, frame.landmark_ids)
        assert ekf.n_landmarks >= 6
        found[lin] = ekf.covariance[2, 2]
    assert found["invariant"] == pytest.approx(prior, rel=1e-3)
    assert found["standard"] < 0.9 * prior


@pytest.mark.slow
def test_an_invariant_episode_replays_exactly_from_its_trace():
    from trajslam_bench.bench.runner import run_episode
    from trajslam_bench.envs.episode import Episode, EpisodeConfig
    from trajslam_bench.estimation import replay
    from trajslam_bench.noise import CALIBRATED_INVARIANT

    episode = Episode(EpisodeConfig(scenario="landmarks-15", filter_noise=CALIBRATED_INVARIANT, n_trajectories=3),
                      record_trace=True)
    record = run_episode(episode, "frontier", "shortest-path", 201)
    assert episode.ekf is not None and episode.ekf.linearization == "invariant"
    trace = episode.recorder.to_arrays()
    assert str(trace["linearization"]) == "invariant" and record.coverage > 0
    again = replay(trace)
    np.testing.assert_array_equal(again["x_est"], trace["x_est"])
    np.testing.assert_array_equal(again["p_diag"], trace["p_diag"])
    numpy = replay(trace, backend="numpy")
    np.testing.assert_allclose(numpy["x_est"], trace["x_est"], rtol=0, atol=1e-12)
