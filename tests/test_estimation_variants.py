"""Filter variants: the motion models' Jacobians, the first-estimates Jacobian EKF against an
independent dense computation, and the consistency diagnostics (untruncated NIS, the gated
NIS expectation, the odometry-noise fit)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from trajslam_bench.estimation import (EKFSLAM, KinematicStream, TraceRecorder, fit_odometry_noise, fit_odometry_scale,
                                       gated_nis_mean, odometry_residuals, rerun, trace_consistency, true_nis)
from trajslam_bench.estimation.models import MOTION_MODELS, motion_jacobians, motion_model
from trajslam_bench.estimation.synthetic import arc_step, two_rings

Q = np.diag([0.01, 0.0017])
R = np.diag([0.002, 0.00017])
CX = np.diag([1e-4, 2e-4, 3e-4])
DT = 0.1


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("model", MOTION_MODELS)
def test_motion_jacobians_match_finite_differences(model):
    rng = np.random.default_rng(1)
    for k in range(100):
        pose, u, dt = rng.normal(size=3), rng.normal(size=2) * [0.5, 3.0], rng.uniform(0.01, 0.4)
        if k % 4 == 0:
            u[1] = 1e-7 * rng.normal()  # the series branch near w = 0
        G, V = motion_jacobians(pose, u, dt, model)
        h = 1e-6
        for J, arg, n in ((G, 0, 3), (V, 1, 2)):
            for i in range(n):
                e = np.zeros(n)
                e[i] = h
                args_p, args_m = [pose, u], [pose, u]
                args_p[arg], args_m[arg] = args_p[arg] + e, args_m[arg] - e
                d = motion_model(*args_p, dt, model) - motion_model(*args_m, dt, model)
                d[2] = wrap(d[2])
                np.testing.assert_allclose(J[:, i], d / (2 * h), rtol=0, atol=1e-7)


def test_arc_model_is_the_exact_unicycle_and_splits_exactly():
    pose, u = np.array([0.1, -0.2, 2.9]), np.array([0.4, 3.0])
    np.testing.assert_allclose(motion_model(pose, u, 0.3, "arc"), arc_step(pose, u, 0.3), atol=1e-15)
    half = motion_model(motion_model(pose, u, 0.1, "arc"), u, 0.2, "arc")
    np.testing.assert_allclose(half, motion_model(pose, u, 0.3, "arc"), atol=1e-15)
    euler = motion_model(motion_model(pose, u, 0.1, "euler"), u, 0.2, "euler")
    assert np.linalg.norm(euler[:2] - motion_model(pose, u, 0.3, "euler")[:2]) > 1e-3


# ---------------------------------------------------------------- first-estimates Jacobians
class DenseFEJ:
    """FEJ-EKF-SLAM (Huang, Mourikis, Roumeliotis 2008) with full-width matrices, Euler motion.

    Propagation Jacobian from the predicted positions of both ends of the interval; the
    measurement and initialisation Jacobians at the robot's predicted position and the
    landmark's first estimate; innovations from the current estimate.
    """

    def __init__(self, x0, P0):
        self.x, self.P = x0.copy(), P0.copy()
        self.prior = x0[:2].copy()
        self.first: list[np.ndarray] = []

    def predict(self, u, dt):
        n = self.x.size
        v, w = u
        th = self.x[2]
        new = self.x[:2] + dt * v * np.array([np.cos(th), np.sin(th)])
        G = np.eye(n)
        G[0, 2] = -(new[1] - self.prior[1])
        G[1, 2] = new[0] - self.prior[0]
        V = np.zeros((n, 2))
        V[:3] = [[dt * np.cos(th), 0.0], [dt * np.sin(th), 0.0], [0.0, dt]]
        Cx = np.zeros((n, n))
        Cx[:3, :3] = CX
        self.P = G @ self.P @ G.T + V @ Q @ V.T + Cx
        self.x[:2] = new
        self.x[2] = wrap(th + dt * w)
        self.prior = new.copy()

    def augment(self, z):
        n = self.x.size
        r, b = z
        a = self.x[2] + b
        lm = self.x[:2] + r * np.array([np.cos(a), np.sin(a)])
        Gx = np.zeros((n + 2, n))
        Gx[:n] = np.eye(n)
        # d landmark / d theta about the robot's predicted position, like its later updates
        Gx[n:, :3] = [[1.0, 0.0, -(lm[1] - self.prior[1])], [0.0, 1.0, lm[0] - self.prior[0]]]
        Gz = np.zeros((n + 2, 2))
        Gz[n:] = [[np.cos(a), -r * np.sin(a)], [np.sin(a), r * np.cos(a)]]
        self.x, self.P = np.concatenate([self.x, lm]), Gx @ self.P @ Gx.T + Gz @ R @ Gz.T
        self.first.append(lm.copy())

    def update(self, z, j):
        n = self.x.size
        i = 3 + 2 * j
        d = self.first[j] - self.prior
        q = d @ d
        r = np.sqrt(q)
        H = np.zeros((2, n))
        H[:, :3] = [[-d[0] / r, -d[1] / r, 0.0], [d[1] / q, -d[0] / q, -1.0]]
        H[:, i:i + 2] = [[d[0] / r, d[1] / r], [-d[1] / q, d[0] / q]]
        e = self.x[i:i + 2] - self.x[:2]
        y = np.array([z[0] - np.hypot(*e), wrap(z[1] - (np.arctan2(e[1], e[0]) - self.x[2]))])
        S = H @ self.P @ H.T + R
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        self.x[2] = wrap(self.x[2])
        self.P = self.P - K @ S @ K.T
        return y, S


def test_fej_matches_an_independent_dense_fej_ekf():
    from test_estimation_ekf import scripted_run

    x0 = np.array([0.2, -0.1, 0.3])
    P0 = np.diag([1e-3, 2e-3, 1e-3])
    ekf = EKFSLAM(x0, P0, Q=Q, R=R, Cx=CX, dt=DT, motion="euler", linearization="fej", capacity=2)
    ref = DenseFEJ(x0, P0)
    for t, (u, obs) in enumerate(scripted_run()):
        ekf.predict(u)
        ref.predict(u, DT)
        if t % 4 == 2:
            obs = obs[::-1]  # a new landmark after the tick's updates (the pose has moved)
        for z, slot in obs:
            if slot == len(ref.first):
                ekf.observe(z, slot=slot)
                ref.augment(z)
            else:
                y, S = ekf.innovation(z, slot)
                y_ref, S_ref = ref.update(z, slot)
                np.testing.assert_allclose(y, y_ref, rtol=1e-8, atol=1e-10)
                np.testing.assert_allclose(S, S_ref, rtol=1e-8, atol=1e-10)
                a = ekf.observe(z, slot=slot)
                assert a.nis == pytest.approx(y_ref @ np.linalg.solve(S_ref, y_ref), rel=1e-9)
            # the script's random observations drive the state far, which amplifies round-off
            np.testing.assert_allclose(ekf.state, ref.x, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(ekf.covariance, ref.P, rtol=1e-8, atol=1e-10)
        ekf.end_tick()
    assert ekf.n_landmarks == 8
    # and the first estimates really are kept: the current landmarks have moved from them
    assert np.abs(ekf.landmarks - np.array(ref.first)).max() > 1e-3


def test_fej_gains_no_information_along_the_unobservable_rotation():
    """Nothing observes a rotation of the robot and the map together, so the information
    ``N^T P^-1 N`` along that direction (``N = [-y, x, 1, -l1y, l1x, ...]`` at the points the
    filter linearises at) can only come from the prior, and process noise only lowers it. The
    standard EKF's Jacobians at changing estimates invent more (the over-confidence of
    EKF-SLAM, Huang et al. 2008); the first-estimates Jacobians' do not."""
    ratio = {}
    for linearization in ("standard", "fej"):
        stream = KinematicStream(two_rings(30), noise="thesis", seed=4, x0=(0.0, 0.3, 0.0))
        frame = stream.reset()
        P0 = np.diag([1e-4, 1e-4, 0.05])
        ekf = EKFSLAM(frame.pose_true, P0, noise="calibrated", known_correspondence=True, linearization=linearization)
        N0 = np.array([-frame.pose_true[1], frame.pose_true[0], 1.0])
        prior_information = N0 @ np.linalg.solve(P0, N0)
        worst = 0.0
        for _ in range(300):
            ekf.step_frame(frame)
            if linearization == "fej":
                p, lms = ekf.correction.fej_position, np.array(ekf.correction.fej_landmarks).reshape(-1, 2)
            else:
                p, lms = ekf.pose[:2], ekf.landmarks
            N = np.concatenate([[-p[1], p[0], 1.0], np.stack([-lms[:, 1], lms[:, 0]], -1).reshape(-1)])
            worst = max(worst, N @ np.linalg.solve(ekf.P, N) / prior_information)
            frame = stream.step((0.25, 0.4))
        ratio[linearization] = worst
    assert ratio["fej"] <= 1.0 + 1e-9
    assert ratio["standard"] > 1.2


# ---------------------------------------------------------------- consistency diagnostics
def test_gated_nis_mean_is_the_truncated_chi2_mean():
    rng = np.random.default_rng(0)
    x = chi2.rvs(2, size=400_000, random_state=rng)
    for gate in (5.991464547107979, 9.21):
        assert gated_nis_mean(gate) == pytest.approx(x[x < gate].mean(), abs=5e-3)
    assert gated_nis_mean(5.991464547107979) == pytest.approx(1.6847, abs=1e-4)


@pytest.mark.slow
def test_true_nis_of_a_consistent_filter_is_chi2_and_untruncated():
    """A calibrated filter on the kinematic stream (arc motion, the injected noise): the NIS
    against the true landmark averages 2, while the gated updates' NIS averages near 1.69."""
    stream = KinematicStream(two_rings(30), noise="thesis", seed=8, x0=(0.0, 0.3, 0.0))
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="thesis", Cx=np.diag([1e-6] * 3), motion="arc")
    rec = TraceRecorder(ekf, two_rings(30))
    for _ in range(600):
        rec.step_frame(frame)
        frame = stream.step((0.25, 0.35))
    tr = rec.to_arrays()
    values = true_nis(tr)
    assert values.size > 1500
    summary = trace_consistency(tr)
    assert 1.8 < summary["nis"]["mean"] < 2.3
    assert summary["nis_gated"]["mean"] < summary["nis"]["mean"]
    assert summary["nis_gated"]["expected_mean"] == pytest.approx(1.6847, abs=1e-4)
    assert 1.5 < summary["nees"]["mean"] < 4.5
    # rerun: the same data through another filter; the recorded one reproduces itself
    again = rerun(tr, two_rings(30)).to_arrays()
    np.testing.assert_array_equal(again["x_est"], tr["x_est"])


def _odometry_logs(rng, max_w: float, read):
    """Three runs of 3000 ticks of random ``(v, w)`` driven exactly (arc steps of 0.1 s): the
    true poses and the odometry ``read(u)`` reports for each command ``u``."""
    poses, odometry = [], []
    for run in range(3):
        pose = np.zeros(3)
        p, o = [pose], [np.zeros(2)]
        for t in range(3000):
            u = np.array([rng.uniform(0.0, 0.4), rng.uniform(-max_w, max_w)])
            pose = arc_step(pose, u, 0.1)
            p.append(pose)
            o.append(read(u))
        poses.append(np.array(p))
        odometry.append(np.array(o))
    return poses, odometry


def test_fit_odometry_noise_recovers_noise_that_grows_with_the_turn_rate():
    rng = np.random.default_rng(5)
    poses, odometry = _odometry_logs(
        rng, 3, lambda u: u + np.sqrt([0.01, 0.002 + 0.0015 * abs(u[1])]) * rng.standard_normal(2))
    fit = fit_odometry_noise(poses, odometry, 0.1, "arc")
    assert fit["n"] == 3 * 3000
    assert fit["q"][0] == pytest.approx(0.01, rel=0.1) and fit["q"][1] == pytest.approx(0.002, rel=0.2)
    assert fit["slip"][3] == pytest.approx(0.0015, rel=0.2) and fit["slip"][0] < 2e-3
    assert abs(fit["q_cov"]) < 3e-4 and abs(fit["bias"][1]) < 0.01
    e = odometry_residuals(poses[0], odometry[0], 0.1, "arc")
    assert e.shape == (3000, 4)


@pytest.mark.slow
def test_fit_odometry_scale_recovers_an_over_read_turn_rate_and_its_noise():
    """Odometry that over-reads the turn rate by 2 %: the fitted scale undoes it, and the
    noise fitted after the correction is the injected noise, while the uncorrected fit
    reads the scale error as turn-rate noise."""
    rng = np.random.default_rng(6)
    gain = np.array([1.0, 1.02])
    poses, odometry = _odometry_logs(rng, 4, lambda u: gain * u + np.sqrt([0.01, 0.0025]) * rng.standard_normal(2))
    fit = fit_odometry_scale(poses, odometry, 0.1)
    assert fit["n"] == 9000
    assert fit["scale"][1] == pytest.approx(1 / 1.02, abs=3 * fit["stderr"][1])
    assert fit["stderr"][1] < 1e-3 and abs(fit["scale"][0] - 1.0) < 3 * fit["stderr"][0]
    raw = fit_odometry_noise(poses, odometry, 0.1)
    corrected = fit_odometry_noise(poses, odometry, 0.1, odometry_scale=fit["scale"])
    assert raw["slip"][3] > 1e-3 and raw["bias"][1] == pytest.approx(0.02, abs=2e-3)
    assert corrected["q"][1] == pytest.approx(0.0025, rel=0.1) and corrected["slip"][3] < 2e-4
    assert abs(corrected["bias"][1]) < 2e-3
    # a filter with that calibration on the stream does as well as on odometry without the
    # error (the same noise draws), the uncorrected one does worse
    runs = {}
    for name, g, scale in (("raw", gain, (1.0, 1.0)), ("corrected", gain, fit["scale"]),
                           ("no error", (1.0, 1.0), (1.0, 1.0))):
        stream = KinematicStream(two_rings(30), noise="thesis", seed=3, x0=(0.0, 0.3, 0.0), odometry_gain=g)
        frame = stream.reset()
        ekf = EKFSLAM(frame.pose_true, noise="thesis", Cx=np.diag([1e-6] * 3), motion="arc", odometry_scale=scale,
                      known_correspondence=True)
        rec = TraceRecorder(ekf, two_rings(30))
        for _ in range(400):
            rec.step_frame(frame)
            frame = stream.step((0.25, 0.35))
        tr = rec.to_arrays()
        position_error = np.sqrt(np.mean((tr["x_est"][:, :2] - tr["x_true"][:, :2]) ** 2))
        runs[name] = (trace_consistency(tr)["nees"]["mean"], position_error)
    assert runs["corrected"][0] == pytest.approx(runs["no error"][0], rel=0.05)
    assert runs["corrected"][1] == pytest.approx(runs["no error"][1], rel=0.05)
    assert runs["raw"][0] > 1.3 * runs["corrected"][0] and runs["raw"][1] > runs["corrected"][1]
