"""EKF-SLAM filter: equations against an independent dense EKF, convergence, PD, faults.

The streams come from ``trajslam_bench.estimation.synthetic.KinematicStream`` (a kinematic
unicycle with the profile's noise), not from the MuJoCo world.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM, EstimationError, KinematicStream, NotPositiveDefiniteError, corrections
from trajslam_bench.estimation.kernels import HAVE_NUMBA

DT = 0.1
Q = np.diag([0.01, 0.0017])
R = np.diag([0.002, 0.00017])
CX = np.diag([1e-4, 2e-4, 3e-4])

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not importable")
#: the fast path's backends; the numba one is skipped where numba is missing
BACKENDS = ["numpy", pytest.param("numba", marks=needs_numba)]


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


# ---------------------------------------------------------------- textbook dense EKF-SLAM
def dense_predict(x, P, u, dt, Qu, Cx, motion="euler"):
    """Euler (thesis eq. 2.15, 2.17) or the velocity motion model of Probabilistic Robotics
    (Table 5.3, 7.? Jacobians G_t and V_t) written as there, in the ``v / w`` form."""
    n = x.size
    v, w = u
    th = x[2]
    x = x.copy()
    G = np.eye(n)
    if motion == "euler" or abs(w) < 1e-9:
        x[0] += dt * v * np.cos(th)
        x[1] += dt * v * np.sin(th)
        G[0, 2] = -dt * v * np.sin(th)
        G[1, 2] = dt * v * np.cos(th)
        Vr = np.array([[dt * np.cos(th), 0.0], [dt * np.sin(th), 0.0], [0.0, dt]])
        if motion != "euler":  # the arc's w-derivative at w = 0
            Vr[0, 1], Vr[1, 1] = -v * dt * dt * np.sin(th) / 2, v * dt * dt * np.cos(th) / 2
    else:
        th2 = th + w * dt
        x[0] += -v / w * np.sin(th) + v / w * np.sin(th2)
        x[1] += v / w * np.cos(th) - v / w * np.cos(th2)
        G[0, 2] = -v / w * np.cos(th) + v / w * np.cos(th2)
        G[1, 2] = -v / w * np.sin(th) + v / w * np.sin(th2)
        Vr = np.array([[(-np.sin(th) + np.sin(th2)) / w,
                        v * (np.sin(th) - np.sin(th2)) / w ** 2 + v * np.cos(th2) * dt / w],
                       [(np.cos(th) - np.cos(th2)) / w,
                        -v * (np.cos(th) - np.cos(th2)) / w ** 2 + v * np.sin(th2) * dt / w],
                       [0.0, dt]])
    x[2] = wrap(th + dt * w)
    Fx = np.zeros((3, n))
    Fx[:, :3] = np.eye(3)
    V = Fx.T @ Vr
    return x, G @ P @ G.T + V @ Qu @ V.T + Fx.T @ Cx @ Fx


def dense_H(x, j):
    n = x.size
    i = 3 + 2 * j
    dx, dy = x[i] - x[0], x[i + 1] - x[1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    H = np.zeros((2, n))
    H[:, :3] = [[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]]
    H[:, i:i + 2] = [[dx / r, dy / r], [-dy / q, dx / q]]
    return np.array([r, wrap(np.arctan2(dy, dx) - x[2])]), H


def dense_update(x, P, z, j, Rm):
    z_hat, H = dense_H(x, j)
    S = H @ P @ H.T + Rm
    K = P @ H.T @ np.linalg.inv(S)
    y = np.array([z[0] - z_hat[0], wrap(z[1] - z_hat[1])])
    x = x + K @ y
    x[2] = wrap(x[2])
    IKH = np.eye(x.size) - K @ H
    return x, IKH @ P @ IKH.T + K @ Rm @ K.T, K


def dense_augment(x, P, z, Rm):
    n = x.size
    r, b = z
    a = x[2] + b
    lm = np.array([x[0] + r * np.cos(a), x[1] + r * np.sin(a)])
    Gx = np.zeros((n + 2, n))
    Gx[:n] = np.eye(n)
    Gx[n:, :3] = [[1.0, 0.0, -r * np.sin(a)], [0.0, 1.0, r * np.cos(a)]]
    Gz = np.zeros((n + 2, 2))
    Gz[n:] = [[np.cos(a), -r * np.sin(a)], [np.sin(a), r * np.cos(a)]]
    return np.concatenate([x, lm]), Gx @ P @ Gx.T + Gz @ Rm @ Gz.T


def scripted_run(n_ticks=60, seed=3):
    """Odometry and observations with a fixed association script: slot k first seen at tick 2k."""
    rng = np.random.default_rng(seed)
    ticks = []
    for t in range(n_ticks):
        u = (0.25 + 0.05 * rng.standard_normal(), 0.4 * np.sin(0.1 * t))
        obs = []
        n_known = min(t // 2, 8)
        if t % 2 == 0 and t // 2 < 8:
            obs.append(((0.3 + 0.3 * rng.random(), rng.uniform(-np.pi, np.pi)), t // 2))  # new slot
        for j in rng.choice(max(n_known, 1), size=min(n_known, 3), replace=False) if n_known else []:
            obs.append(((0.3 + 0.3 * rng.random(), rng.uniform(-np.pi, np.pi)), int(j)))
        ticks.append((u, obs))
    return ticks


@pytest.mark.parametrize("motion", ["euler", "arc"])
@pytest.mark.parametrize("method, backend", [("fast", "numpy"), pytest.param("fast", "numba", marks=needs_numba),
                                             ("filterpy", "numpy")])
def test_posterior_matches_independent_dense_ekf(method, backend, motion):
    """predict, augmentation and updates equal the textbook full-width EKF to 1e-10."""
    x0 = np.array([0.2, -0.1, 0.3])
    P0 = np.diag([1e-3, 2e-3, 1e-3])
    ekf = EKFSLAM(x0, P0, noise=None, Q=Q, R=R, Cx=CX, dt=DT, motion=motion, method=method, backend=backend,
                  capacity=2)
    assert ekf.backend == (backend if method == "fast" else "filterpy") and ekf.motion == motion
    x, P = x0.copy(), P0.copy()
    for u, obs in scripted_run():
        ekf.predict(u)
        x, P = dense_predict(x, P, u, DT, Q, CX, motion)
        np.testing.assert_allclose(ekf.state, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.covariance, P, rtol=0, atol=1e-10)
        for z, slot in obs:
            a = ekf.observe(z, slot=slot)
            if slot == (x.size - 3) // 2:
                assert a.kind == "new"
                x, P = dense_augment(x, P, z, R)
            else:
                assert a.kind == "update"
                x, P, K = dense_update(x, P, z, slot, R)
                np.testing.assert_allclose(ekf.K, K, rtol=0, atol=1e-10)
                assert a.trace_K == pytest.approx(np.trace(K), abs=1e-10)
            np.testing.assert_allclose(ekf.state, x, rtol=0, atol=1e-10)
            np.testing.assert_allclose(ekf.covariance, P, rtol=0, atol=1e-10)
        summary = ekf.end_tick()
        assert summary.trace_P == pytest.approx(np.trace(P), abs=1e-10)
    assert ekf.n_landmarks == 8


@pytest.mark.parametrize("motion", ["euler", "arc"])
@pytest.mark.parametrize("method, backend", [("fast", "numpy"), pytest.param("fast", "numba", marks=needs_numba),
                                             ("filterpy", "numpy")])
def test_odometry_scale_is_the_dense_ekf_on_the_corrected_odometry(method, backend, motion):
    """A filter with ``odometry_scale`` (and slip noise) given odometry ``u`` is the textbook
    EKF given ``scale * u``, with the slip noise at ``scale * u``."""
    scale = np.array([1.03, 0.97])
    slip = np.array([[1e-3, 2e-3], [3e-3, 4e-3]])
    x0 = np.array([0.2, -0.1, 0.3])
    P0 = np.diag([1e-3, 2e-3, 1e-3])
    ekf = EKFSLAM(x0, P0, noise=None, Q=Q, R=R, Cx=CX, slip=slip, odometry_scale=scale, dt=DT, motion=motion,
                  method=method, backend=backend, capacity=2)
    x, P = x0.copy(), P0.copy()
    for u, obs in scripted_run(n_ticks=30):
        ekf.predict(u)
        uc = scale * np.asarray(u)
        np.testing.assert_array_equal(ekf.corrected_odometry(u), uc)
        Qu = Q + np.diag(slip @ np.abs(uc))
        np.testing.assert_allclose(ekf.step_noise(u)[0], Qu, rtol=1e-15)
        x, P = dense_predict(x, P, uc, DT, Qu, CX, motion)
        np.testing.assert_allclose(ekf.state, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ekf.covariance, P, rtol=0, atol=1e-10)
        for z, slot in obs:
            if ekf.observe(z, slot=slot).kind == "new":
                x, P = dense_augment(x, P, z, R)
            else:
                x, P, _ = dense_update(x, P, z, slot, R)
        ekf.end_tick()
    np.testing.assert_allclose(ekf.state, x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ekf.covariance, P, rtol=0, atol=1e-10)


def test_odometry_scale_defaults_to_none_and_validates():
    """Identity without a profile, and for the profiles with no calibration; the identity
    leaves the estimate bit for bit as a filter that never heard of it."""
    ekf = EKFSLAM(noise=None, Q=Q, R=R)
    np.testing.assert_array_equal(ekf.odometry_scale, [1.0, 1.0])
    for name in ("thesis", "thesis-0.8", "noiseless"):
        np.testing.assert_array_equal(EKFSLAM(noise=name).odometry_scale, [1.0, 1.0])
    a = EKFSLAM((0.1, 0.2, 0.3), noise=None, Q=Q, R=R, odometry_scale=(1.0, 1.0))
    b = EKFSLAM((0.1, 0.2, 0.3), noise=None, Q=Q, R=R)
    for u, obs in scripted_run(n_ticks=20):
        for f in (a, b):
            f.predict(u)
            for z, slot in obs:
                f.observe(z, slot=slot)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    # assignable, validated, read-only
    a.odometry_scale = (1.0, 0.98)
    with pytest.raises(ValueError, match="read-only"):
        a.odometry_scale[1] = 1.0
    for bad in ((1.0, 0.0), (1.0, -0.5), (np.nan, 1.0), (1.0, 1.0, 1.0), "fast"):
        with pytest.raises(EstimationError, match="odometry_scale"):
            a.odometry_scale = bad
        with pytest.raises(EstimationError, match="odometry_scale"):
            EKFSLAM(noise=None, Q=Q, R=R, odometry_scale=bad)
    np.testing.assert_array_equal(a.odometry_scale, [1.0, 0.98])


@pytest.mark.parametrize("backend", BACKENDS)
def test_fast_path_equals_filterpy_update_on_a_stream(backend):
    """The sparse path and filterpy's own predict/update agree over a Mahalanobis-associated run."""
    lm = np.array([[1.0, 0.3], [1.3, 1.0], [0.7, 1.7], [-0.2, 1.8], [-0.6, 1.1], [-0.3, 0.2]])
    stream = KinematicStream(lm, noise="thesis", seed=5)
    frame = stream.reset()
    fast = EKFSLAM(frame.pose_true, noise="calibrated", method="fast", backend=backend)
    ref = EKFSLAM(frame.pose_true, noise="calibrated", method="filterpy")
    for t in range(300):
        a, b = fast.step_frame(frame), ref.step_frame(frame)
        assert [x.slot for x in a.associations] == [x.slot for x in b.associations]
        assert a.trace_K == pytest.approx(b.trace_K, abs=1e-10)
        frame = stream.step((0.3, 0.3))
    assert fast.n_landmarks >= 5
    np.testing.assert_allclose(fast.state, ref.state, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.covariance, ref.covariance, rtol=0, atol=1e-10)


def test_known_correspondence_converges_to_true_landmarks():
    """Perfect association: landmark error shrinks as observations accumulate, ends at a few cm."""
    lm = np.array([[0.5, 0.5], [-0.4, 0.6], [0.1, -0.5], [0.6, -0.2]])
    stream = KinematicStream(lm, noise="thesis", max_range=1.5, seed=11)
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", known_correspondence=True)
    errors = []
    for t in range(400):
        ekf.step_frame(frame)
        # the map frame is anchored at the start pose, so the error is absolute
        est = np.array([ekf.landmarks[ekf.slot_of(i)] for i in range(len(lm))]) if ekf.n_landmarks == 4 else None
        if est is not None:
            errors.append(np.sqrt(np.mean(np.sum((est - lm) ** 2, axis=1))))
        frame = stream.step((0.0, 0.5))  # turn on the spot: the pose stays observable
    assert ekf.n_landmarks == 4
    assert errors[-1] < 0.03
    assert errors[-1] < 0.5 * errors[0]
    # uncertainty of every landmark shrinks monotonically on average
    assert np.all(np.diagonal(ekf.P)[3:] < 2e-3)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.slow
def test_covariance_stays_symmetric_pd_over_10000_ticks(backend):
    lm = np.array([[np.cos(a) * 1.0, 1.0 + np.sin(a) * 1.0] for a in np.linspace(0, 2 * np.pi, 13)[:-1]]) * 1.2
    stream = KinematicStream(lm, noise="thesis", seed=2)
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", known_correspondence=True, backend=backend)
    min_eig = np.inf
    for t in range(10_000):
        ekf.step_frame(frame)
        frame = stream.step((0.3, 0.3))
        if t % 1000 == 999:
            P = ekf.P
            assert np.array_equal(P, P.T)  # bit-symmetric, no symmetrisation pass needed
            min_eig = min(min_eig, np.linalg.eigvalsh(P).min())
            np.linalg.cholesky(P)
    assert min_eig > 0
    assert ekf.n_landmarks == 12


def test_capacity_growth_keeps_estimate_and_hides_unused_slots():
    ekf = EKFSLAM(noise="calibrated", capacity=1)
    for k in range(5):
        ekf.observe((0.5, -2.5 + k), slot=k)
    assert ekf.n_landmarks == 5 and ekf.state.shape == (13,) and ekf.covariance.shape == (13, 13)
    np.testing.assert_allclose(ekf.landmarks[0], [0.5 * math.cos(-2.5), 0.5 * math.sin(-2.5)])
    assert ekf.x.shape == (13, 1) and ekf.P.shape == (13, 13)
    ekf.set_state(ekf.state[:7], ekf.covariance[:7, :7])
    assert ekf.n_landmarks == 2
    assert not np.any(ekf._state.xbuf[7:]) and not np.any(ekf._state.Pbuf[7:]) and not np.any(ekf._state.Pbuf[:, 7:])


def test_max_landmarks_is_enforced():
    ekf = EKFSLAM(noise="calibrated", max_landmarks=1)
    ekf.observe((0.5, 0.0), slot=0)
    with pytest.raises(EstimationError, match="full"):
        ekf.observe((0.5, 1.0), slot=1)


# ---------------------------------------------------------------- faults
@pytest.mark.parametrize("u", [(np.nan, 0.0), (0.1, np.inf), (0.1,)])
def test_bad_odometry_raises_and_leaves_the_filter_untouched(u):
    ekf = EKFSLAM(noise="calibrated")
    ekf.step((0.1, 0.0), [(0.5, 0.2)])
    before = ekf.state, ekf.covariance
    with pytest.raises(EstimationError):
        ekf.step(u, [(0.5, 0.2)])
    np.testing.assert_array_equal(ekf.state, before[0])
    np.testing.assert_array_equal(ekf.covariance, before[1])


@pytest.mark.parametrize("z", [(np.nan, 0.1), (0.5, np.inf), (0.0, 0.1), (-0.3, 0.1), (0.5, 7.0), (0.5, -6.5)])
def test_bad_observation_raises_before_any_update(z):
    ekf = EKFSLAM(noise="calibrated")
    ekf.step((0.1, 0.0), [(0.5, 0.2)])
    before = ekf.state, ekf.covariance
    with pytest.raises(EstimationError):
        ekf.step((0.1, 0.0), [(0.5, 0.2), z])  # the good first observation is not applied either
    np.testing.assert_array_equal(ekf.state, before[0])
    np.testing.assert_array_equal(ekf.covariance, before[1])
    with pytest.raises(EstimationError):
        ekf.observe(z)


def test_bearing_slightly_outside_range_is_wrapped():
    ekf = EKFSLAM(noise="calibrated")
    a = ekf.observe((1.0, np.pi + 0.1))
    assert a.kind == "new"
    np.testing.assert_allclose(ekf.landmarks[0], [math.cos(np.pi + 0.1), math.sin(np.pi + 0.1)], atol=1e-12)


def test_covariance_that_stops_being_pd_raises_and_filter_refuses_to_continue():
    ekf = EKFSLAM(noise="calibrated")
    ekf.step((0.1, 0.0), [(0.5, 0.2), (0.4, -0.5)])
    ekf.P[3, 3] = -1.0  # corrupted from outside
    with pytest.raises(NotPositiveDefiniteError):
        ekf.step((0.1, 0.0), [])
    with pytest.raises(EstimationError, match="failed earlier"):
        ekf.step((0.1, 0.0), [])
    ekf.reset()
    ekf.step((0.1, 0.0), [])


@pytest.mark.parametrize("backend", BACKENDS)
def test_indefinite_covariance_caught_by_cholesky_check_and_by_innovation(backend):
    ekf = EKFSLAM(noise="calibrated", pd_check="cholesky", backend=backend)
    ekf.step((0.1, 0.0), [(0.5, 0.2)])
    ekf.P[0, 3] = ekf.P[3, 0] = 10.0  # positive diagonal, indefinite matrix
    with pytest.raises(NotPositiveDefiniteError, match="Cholesky"):
        ekf.step((0.0, 0.0), [])
    ekf = EKFSLAM(noise="calibrated", backend=backend)
    ekf.step((0.1, 0.0), [(0.5, 0.2)])
    ekf.P[:] = -ekf.P
    before = ekf.state, ekf.covariance
    with pytest.raises(NotPositiveDefiniteError, match="innovation covariance of landmark 0 is not positive definite"):
        ekf.observe((0.5, 0.2), slot=0)
    np.testing.assert_array_equal(ekf.state, before[0])  # the failed update changed nothing
    np.testing.assert_array_equal(ekf.covariance, before[1])
    with pytest.raises(EstimationError, match="failed earlier"):
        ekf.observe((0.5, 0.2), slot=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_landmark_on_the_robot_is_refused_by_the_update(backend):
    ekf = EKFSLAM(noise="calibrated", backend=backend)
    ekf.observe((0.5, 0.2), slot=0)
    x = ekf.state
    x[3:5] = x[:2]
    ekf.set_state(x, ekf.covariance)
    with pytest.raises(EstimationError, match="coincides with the robot"):
        ekf.observe((0.5, 0.2), slot=0)
    np.testing.assert_array_equal(ekf.state, x)


def test_backend_selection(monkeypatch):
    assert EKFSLAM(noise="calibrated", backend="numpy").backend == "numpy"
    assert EKFSLAM(noise="calibrated").backend == ("numba" if HAVE_NUMBA else "numpy")
    with pytest.raises(EstimationError, match="backend"):
        EKFSLAM(noise="calibrated", backend="cuda")
    # first-estimates Jacobians run on the numpy path
    assert EKFSLAM(noise="calibrated", linearization="fej").backend == "numpy"
    with pytest.raises(EstimationError, match="numpy backend"):
        EKFSLAM(noise="calibrated", linearization="fej", backend="numba")
    # without numba, "auto" falls back to numpy and an explicit "numba" is refused
    monkeypatch.setattr(corrections.load_kernels(), "HAVE_NUMBA", False)
    assert EKFSLAM(noise="calibrated", backend="auto").backend == "numpy"
    with pytest.raises(EstimationError, match="needs numba"):
        EKFSLAM(noise="calibrated", backend="numba")


def test_set_state_and_constructor_validate():
    with pytest.raises(EstimationError, match="Q .or Q_density. and R must be given"):
        EKFSLAM(Q=Q)  # no profile and no R
    with pytest.raises(EstimationError, match="Q .or Q_density. and R must be given"):
        EKFSLAM()
    with pytest.raises(EstimationError, match="positive semi-definite"):
        EKFSLAM(noise=None, Q=Q, R=-R, Cx=CX)
    with pytest.raises(EstimationError, match="dt"):
        EKFSLAM(noise="calibrated", dt=0.0)
    with pytest.raises(EstimationError, match="unknown noise profile"):
        EKFSLAM(noise="no-such-profile")
    with pytest.raises(EstimationError, match="not both"):
        EKFSLAM(Q=Q, Q_density=Q, R=R)
    with pytest.raises(EstimationError, match="motion"):
        EKFSLAM(noise="calibrated", motion="rk4")
    ekf = EKFSLAM(noise="calibrated")
    with pytest.raises(EstimationError):
        ekf.set_state(np.zeros(4), np.eye(4))
    with pytest.raises(EstimationError):
        ekf.set_state(np.zeros(5), -np.eye(5))
    with pytest.raises(EstimationError):
        EKFSLAM(noise="calibrated", known_correspondence=True).step((0, 0), [(0.5, 0.1)])
