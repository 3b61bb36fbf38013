"""Speed of one EKF-SLAM tick: predict + 5 range-bearing updates, dense correlated P.

Three implementations, grouped per landmark count:

* ``fast``: the suite's sparse path (robot + one landmark columns per update), default backend;
* ``dense``: a PythonRobotics-style reference with full-width Jacobians and dense products;
* ``filterpy``: filterpy's generic ``predict`` and (Joseph-form) ``update``.

Group "ekf tick, 100 landmarks, motion models": the fast path of the ``calibrated`` profile
(turn-rate slip noise) with the Euler (its default) and the exact-arc motion model, checked
against filterpy's predict/update with the same models.

Group "closed-loop filter tick": :meth:`EKFSLAM.step_frame` as the closed loop calls it,
predict + 4 observations associated by Mahalanobis distance + ``end_tick``, at 15/30/100
landmarks, with the numpy and the numba backend of the fast path.

Run ``python -m pytest tests/benchmarks/test_speed_ekf.py --benchmark-only``; with
``--benchmark-disable`` each body runs once and the results are still checked.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM
from trajslam_bench.estimation.kernels import HAVE_NUMBA

DT = 0.1
U = (0.3, 0.2)
SIZES = [15, 30, 100, 300]
N_OBS = 5


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def make_case(n_landmarks: int, seed: int = 0):
    """A state with ``n_landmarks`` and a dense correlated SPD covariance; 5 observations."""
    rng = np.random.default_rng(seed)
    n = 3 + 2 * n_landmarks
    x = np.concatenate([[0.0, 0.0, 0.3], rng.uniform(-3, 3, 2 * n_landmarks)])
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    P = 0.01 * A @ A.T + 1e-4 * np.eye(n)
    slots = rng.choice(n_landmarks, N_OBS, replace=False)
    zs = []
    for j in slots:
        d = x[3 + 2 * j:5 + 2 * j] - x[:2]
        zs.append((np.hypot(*d) + 0.01, wrap(np.arctan2(d[1], d[0]) - x[2] + 0.01)))
    return x, P, np.array(zs), slots


def new_filter(x, P, method):
    ekf = EKFSLAM(noise="thesis", method=method, capacity=(x.size - 3) // 2)
    ekf.set_state(x, P)
    return ekf


def ekf_tick(ekf, zs, slots):
    ekf.predict(U)
    for z, j in zip(zs, slots):
        ekf.observe(z, slot=int(j))
    return ekf.end_tick()


# ---------------------------------------------------------------- dense reference
class DenseEKFSLAM:
    """Textbook EKF-SLAM with full-width Jacobians (the PythonRobotics layout)."""

    def __init__(self, x, P, Qu, R, Cx):
        self.x, self.P, self.Qu, self.R, self.Cx = x.copy(), P.copy(), Qu, R, Cx

    def predict(self, u, dt):
        n = self.x.size
        v, w = u
        th = self.x[2]
        Fx = np.hstack([np.eye(3), np.zeros((3, n - 3))])
        G = np.eye(n) + Fx.T @ np.array([[0, 0, -dt * v * np.sin(th)], [0, 0, dt * v * np.cos(th)], [0, 0, 0]]) @ Fx
        V = np.array([[dt * np.cos(th), 0], [dt * np.sin(th), 0], [0, dt]])
        self.x[:3] += [dt * v * np.cos(th), dt * v * np.sin(th), dt * w]
        self.x[2] = wrap(self.x[2])
        self.P = G @ self.P @ G.T + Fx.T @ (V @ self.Qu @ V.T + self.Cx) @ Fx

    def update(self, z, j):
        n = self.x.size
        i = 3 + 2 * j
        dx, dy = self.x[i] - self.x[0], self.x[i + 1] - self.x[1]
        q = dx * dx + dy * dy
        sq = np.sqrt(q)
        J = np.array([[-dx / sq, -dy / sq, 0, dx / sq, dy / sq], [dy / q, -dx / q, -1, -dy / q, dx / q]])
        T = np.zeros((5, n))
        T[:3, :3] = np.eye(3)
        T[3, i] = T[4, i + 1] = 1
        H = J @ T
        S = H @ self.P @ H.T + self.R
        K = self.P @ H.T @ np.linalg.inv(S)
        y = np.array([z[0] - sq, wrap(z[1] - (np.arctan2(dy, dx) - self.x[2]))])
        self.x = self.x + K @ y
        self.x[2] = wrap(self.x[2])
        self.P = (np.eye(n) - K @ H) @ self.P
        return K


def dense_tick(ref, zs, slots):
    ref.predict(U, DT)
    for z, j in zip(zs, slots):
        ref.update(z, int(j))
    ref.P = 0.5 * (ref.P + ref.P.T)


def reference_after_one_tick(x, P, zs, slots):
    ekf = new_filter(x, P, "fast")
    ref = DenseEKFSLAM(x, P, ekf.control_noise, ekf.R, ekf.state_noise)
    dense_tick(ref, zs, slots)
    return ref


@pytest.mark.parametrize("n_landmarks", SIZES)
@pytest.mark.parametrize("impl", ["fast", "dense", "filterpy"])
def test_tick_speed(benchmark, impl, n_landmarks):
    x, P, zs, slots = make_case(n_landmarks)
    expected = reference_after_one_tick(x, P, zs, slots)
    benchmark.group = f"ekf tick, {n_landmarks} landmarks"
    benchmark.extra_info.update({"landmarks": n_landmarks, "state_dim": x.size, "observations": N_OBS,
                                 "implementation": impl})
    if impl == "dense":
        once = DenseEKFSLAM(x, P, expected.Qu, expected.R, expected.Cx)
        dense_tick(once, zs, slots)
        got_x, got_P = once.x, once.P
        ref = DenseEKFSLAM(x, P, expected.Qu, expected.R, expected.Cx)
        benchmark(dense_tick, ref, zs, slots)
        assert np.all(np.isfinite(ref.P))
    else:
        once = new_filter(x, P, impl)
        ekf_tick(once, zs, slots)
        got_x, got_P = once.state, once.covariance
        ekf = new_filter(x, P, impl)
        benchmark(ekf_tick, ekf, zs, slots)
        assert np.all(np.diagonal(ekf.P) > 0)
    np.testing.assert_allclose(got_x, expected.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got_P, expected.P, rtol=0, atol=1e-10)


@pytest.mark.parametrize("motion", ["euler", "arc"])
def test_tick_speed_motion_models(benchmark, motion):
    x, P, zs, slots = make_case(100)
    cap = (x.size - 3) // 2

    def new(method):
        ekf = EKFSLAM(noise="calibrated", motion=motion, method=method, capacity=cap)
        ekf.set_state(x, P)
        return ekf

    once, ref = new("fast"), new("filterpy")
    ekf_tick(once, zs, slots)
    ekf_tick(ref, zs, slots)
    assert once.motion == motion and np.any(once.slip)
    np.testing.assert_allclose(once.state, ref.state, rtol=0, atol=1e-10)
    np.testing.assert_allclose(once.covariance, ref.covariance, rtol=0, atol=1e-10)
    benchmark.group = "ekf tick, 100 landmarks, motion models"
    benchmark.extra_info.update({"landmarks": 100, "observations": N_OBS, "motion": motion, "profile": "calibrated"})
    ekf = new("fast")
    benchmark(ekf_tick, ekf, zs, slots)


# ---------------------------------------------------------------- closed-loop tick
CLOSED_LOOP_SIZES = [15, 30, 100]
N_CLOSED_LOOP_OBS = 4


def make_closed_loop_case(n_landmarks: int, seed: int = 0):
    """A mapped state and a sensor frame re-observing 4 of its landmarks, zero odometry.

    Zero odometry keeps the frame consistent with the estimate, so every repetition of the tick
    associates the same landmarks and does the same work.
    """
    rng = np.random.default_rng(seed)
    n = 3 + 2 * n_landmarks
    x = np.concatenate([[0.0, 0.0, 0.3], rng.uniform(-3, 3, 2 * n_landmarks)])
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    P = 1e-3 * A @ A.T + 1e-4 * np.eye(n)
    slots = rng.choice(n_landmarks, N_CLOSED_LOOP_OBS, replace=False)
    ranges, bearings = [], []
    for j in slots:
        d = x[3 + 2 * j:5 + 2 * j] - x[:2]
        ranges.append(np.hypot(*d) + 0.005)
        bearings.append(wrap(np.arctan2(d[1], d[0]) - x[2] + 0.005))
    frame = SimpleNamespace(odometry=np.zeros(2), landmark_ranges=np.array(ranges),
                            landmark_bearings=np.array(bearings), landmark_ids=slots.copy())
    return x, P, frame, slots


@pytest.mark.parametrize("n_landmarks", CLOSED_LOOP_SIZES)
@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not HAVE_NUMBA, reason="numba is not importable"))])
def test_closed_loop_tick_speed(benchmark, backend, n_landmarks):
    x, P, frame, slots = make_closed_loop_case(n_landmarks)
    ekf = EKFSLAM(noise="calibrated", capacity=n_landmarks, backend=backend)
    assert ekf.backend == backend
    ekf.set_state(x, P)
    summary = ekf.step_frame(frame)
    assert [(a.kind, a.slot) for a in summary.associations] == [("update", int(j)) for j in slots]
    ref = DenseEKFSLAM(x, P, ekf.control_noise, ekf.R, ekf.state_noise)
    ref.predict(frame.odometry, ekf.dt)
    for z, j in zip(np.stack([frame.landmark_ranges, frame.landmark_bearings], -1), slots):
        ref.update(z, int(j))
    np.testing.assert_allclose(ekf.state, ref.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ekf.covariance, 0.5 * (ref.P + ref.P.T), rtol=0, atol=1e-10)
    benchmark.group = "closed-loop filter tick"
    benchmark.extra_info.update({"landmarks": n_landmarks, "state_dim": x.size, "observations": N_CLOSED_LOOP_OBS,
                                 "backend": backend})
    summary = benchmark(ekf.step_frame, frame)
    assert [(a.kind, a.slot) for a in summary.associations] == [("update", int(j)) for j in slots]
