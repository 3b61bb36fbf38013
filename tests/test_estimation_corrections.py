"""Every version of the filter's arithmetic on the same inputs: one set of fixtures.

Each :class:`~trajslam_bench.estimation.corrections.Correction` (the numba kernels, the numpy
sparse equations with standard and with first-estimates Jacobians, and the textbook dense EKF
on filterpy) is driven through the interface on one correlated state, and checked against
the independent dense EKF-SLAM of ``test_estimation_ekf`` and against each other. Right after
:meth:`~.Correction.rebase` the first estimates are the current ones, so the FEJ version then
linearises where the standard one does and must agree with it too.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from test_estimation_ekf import dense_augment, dense_predict, dense_update, scripted_run

from trajslam_bench.estimation import EstimationError, NotPositiveDefiniteError
from trajslam_bench.estimation.corrections import CORRECTIONS, make_correction
from trajslam_bench.estimation.kernels import HAVE_NUMBA
from trajslam_bench.estimation.state import SlamState
from trajslam_bench.noise import get_profile

PROFILE = get_profile("calibrated")
R = PROFILE.R
Q = PROFILE.Q
CX = np.diag([1e-4, 2e-4, 3e-4])
#: (method, backend, linearization) of every version
VERSIONS = {"numba": ("fast", "numba", "standard"), "numpy": ("fast", "numpy", "standard"),
            "numpy-fej": ("fast", "numpy", "fej"), "filterpy": ("filterpy", "auto", "standard")}


@pytest.fixture(params=[pytest.param(name, marks=pytest.mark.skipif(name == "numba" and not HAVE_NUMBA,
                                                                    reason="numba is not importable"))
                        for name in VERSIONS])
def version(request):
    """A fresh version of each kind (the same names the filter selects by)."""
    correction = make_correction(*VERSIONS[request.param])
    assert correction.name in CORRECTIONS and correction.name == request.param.split("-")[0]
    return correction


def correlated_state(n_landmarks: int = 12, seed: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A mapped state with a dense correlated covariance (no zero entries to hide a bug)."""
    rng = np.random.default_rng(seed)
    n = 3 + 2 * n_landmarks
    x = np.concatenate([[0.1, -0.2, 0.4], rng.uniform(-2.0, 2.0, 2 * n_landmarks)])
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    return x, 1e-3 * A @ A.T + 1e-4 * np.eye(n)


@pytest.fixture
def estimate(version):
    """The correlated state in a buffer larger than the map (a non-contiguous ``P``)."""
    x, P = correlated_state()
    state = SlamState.at_pose(x[:3], None, capacity=20)
    state.replace(x, P)
    version.rebase(state)
    return state


def test_predict_is_the_dense_textbook_predict(version, estimate):
    x, P = estimate.xv.copy(), estimate.P.copy()
    for motion in ("euler", "arc"):
        u, dt = np.array([0.3, -0.8]), 0.1
        version.predict(estimate, u, dt, Q, CX, motion)
        x, P = dense_predict(x, P, u, dt, Q, CX, motion)
        np.testing.assert_allclose(estimate.xv, x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimate.P, P, rtol=0, atol=1e-12)
        version.rebase(estimate)  # FEJ: the next predict starts from the estimate again


def test_update_is_the_dense_textbook_update(version, estimate):
    x, P = estimate.xv.copy(), estimate.P.copy()
    i = 3 + 2 * 5
    d = x[i:i + 2] - x[:2]
    z = (float(np.hypot(*d)) + 0.02, float(np.arctan2(d[1], d[0]) - x[2]) - 0.03)
    trace_k, nis = version.update(estimate, np.array(R, order="C"), 5, z)
    x_ref, P_ref, K_ref = dense_update(x, P, z, 5, R)
    np.testing.assert_allclose(estimate.xv, x_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(estimate.P, P_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(version.K, K_ref, rtol=0, atol=1e-12)
    assert trace_k == pytest.approx(np.trace(K_ref), abs=1e-12)
    y = np.asarray(version.y, float).reshape(-1)
    assert nis == pytest.approx(y @ np.linalg.solve(version.S, y), rel=1e-9) and nis > 0.0
    assert np.array_equal(estimate.P, estimate.P.T)  # no symmetrisation pass needed after a tick


def test_new_landmark_is_the_dense_textbook_initialisation(version, estimate):
    x, P = estimate.xv.copy(), estimate.P.copy()
    z = (0.8, -2.5)
    version.add_landmark(estimate, np.array(R, order="C"), z)
    x_ref, P_ref = dense_augment(x, P, z, R)
    assert estimate.n_landmarks == 13
    np.testing.assert_allclose(estimate.xv, x_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(estimate.P, P_ref, rtol=0, atol=1e-12)
    assert np.array_equal(estimate.P, estimate.P.T)


def test_distances_are_the_dense_mahalanobis_distances(version, estimate):
    x, P = estimate.xv.copy(), estimate.P.copy()
    z = (1.1, 0.7)
    got = version.distances(estimate, np.array(R, order="C"), z)
    expected = []
    for j in range(estimate.n_landmarks):
        i = 3 + 2 * j
        dx, dy = x[i] - x[0], x[i + 1] - x[1]
        q = dx * dx + dy * dy
        H = np.zeros((2, x.size))
        H[:, :3] = [[-dx / np.sqrt(q), -dy / np.sqrt(q), 0.0], [dy / q, -dx / q, -1.0]]
        H[:, i:i + 2] = [[dx / np.sqrt(q), dy / np.sqrt(q)], [-dy / q, dx / q]]
        y = np.array([z[0] - np.sqrt(q), (z[1] - np.arctan2(dy, dx) + x[2] + np.pi) % (2 * np.pi) - np.pi])
        expected.append(y @ np.linalg.solve(H @ P @ H.T + R, y))
    np.testing.assert_allclose(got, expected, rtol=1e-9)


def test_a_failed_update_changes_nothing_and_says_why(version, estimate):
    R_c = np.array(R, order="C")
    estimate.P[...] = -estimate.P
    before = estimate.xv.copy(), estimate.P.copy()
    with pytest.raises(NotPositiveDefiniteError, match="innovation covariance of landmark 2"):
        version.update(estimate, R_c, 2, (1.0, 0.2))
    np.testing.assert_array_equal(estimate.xv, before[0])
    np.testing.assert_array_equal(estimate.P, before[1])
    estimate.P[...] = -estimate.P
    x = estimate.xv.copy()
    x[3 + 2 * 4:5 + 2 * 4] = x[:2]
    estimate.replace(x, estimate.P.copy())
    with pytest.raises(EstimationError, match="landmark 4 estimate coincides with the robot"):
        version.update(estimate, R_c, 4, (1.0, 0.2))
    np.testing.assert_array_equal(estimate.xv, x)


def test_every_version_follows_the_same_scripted_run():
    """predict, new landmarks and updates through the interface: all versions (FEJ aside,
    which linearises elsewhere once the robot moves) stay with the first to 1e-10."""
    names = [n for n in VERSIONS if n != "numpy-fej" and (HAVE_NUMBA or n != "numba")]
    versions = {n: make_correction(*VERSIONS[n]) for n in names}
    states = {n: SlamState.at_pose((0.2, -0.1, 0.3), np.diag([1e-3, 2e-3, 1e-3]), capacity=2) for n in names}
    R_c = np.array(R, order="C")
    for u, obs in scripted_run():
        for n in names:
            versions[n].predict(states[n], np.asarray(u), 0.1, Q, CX, "arc")
            for z, slot in obs:
                if slot == states[n].n_landmarks:
                    versions[n].add_landmark(states[n], R_c, z)
                else:
                    versions[n].update(states[n], R_c, slot, z)
        first = states[names[0]]
        for n in names[1:]:
            np.testing.assert_allclose(states[n].xv, first.xv, rtol=0, atol=1e-10, err_msg=n)
            np.testing.assert_allclose(states[n].P, first.P, rtol=0, atol=1e-10, err_msg=n)
    assert first.n_landmarks == 8


def test_a_copied_version_continues_as_the_original(version, estimate):
    R_c = np.array(R, order="C")
    clones = [pickle.loads(pickle.dumps((version, estimate))), copy.deepcopy((version, estimate))]
    for v, s in [(version, estimate)] + clones:
        assert v.name == version.name and np.shares_memory(s.P, s.Pbuf)
        v.predict(s, np.array([0.2, 0.4]), 0.1, Q, CX, "euler")
        v.update(s, R_c, 3, (1.0, 0.3))
    for v, s in clones:
        np.testing.assert_array_equal(s.xv, estimate.xv)
        np.testing.assert_array_equal(s.P, estimate.P)
