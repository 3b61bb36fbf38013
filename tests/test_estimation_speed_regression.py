"""The closed-form Mahalanobis distances agree with the batched ``H P H^T`` form to round-off.

``mahalanobis_to_landmarks`` is written for few numpy calls; ``_mahalanobis_batched`` is the
direct batched-matmul form of the same quantity. Over a Mahalanobis-associated stream the two
must give the same distances to 1e-12 (relative) and the same association at every observation.
The numba kernel (``kernels.mahalanobis_to_landmarks``) is held to the same forms on the
random and degenerate states.
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM, KinematicStream, corrections, mahalanobis_to_landmarks, nearest_within_gate
from trajslam_bench.estimation import kernels
from trajslam_bench.estimation.synthetic import two_rings
from trajslam_bench.estimation.association import _mahalanobis_batched

CLOSED_FORMS = [pytest.param(mahalanobis_to_landmarks, id="numpy"),
                pytest.param(kernels.mahalanobis_to_landmarks, id="numba",
                             marks=pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not importable"))]


@pytest.mark.slow
def test_distances_and_associations_match_batched_form_along_a_stream(monkeypatch):
    """30 landmarks on two rings around a 1 m circle, ~4 observations per tick, 400 ticks."""
    checked = []

    def both(pose, landmarks, P, R, z):
        fast = mahalanobis_to_landmarks(pose, landmarks, P, R, z)
        ref = _mahalanobis_batched(pose, landmarks, P, R, np.asarray(z, dtype=float))
        if ref.size:
            finite = np.isfinite(ref)
            assert np.array_equal(np.isfinite(fast), finite)
            np.testing.assert_allclose(fast[finite], ref[finite], rtol=1e-12, atol=0)
            assert nearest_within_gate(fast, ekf.association_threshold, ekf.new_landmark_threshold)[:2] == \
                nearest_within_gate(ref, ekf.association_threshold, ekf.new_landmark_threshold)[:2]
        checked.append(ref.size)
        return fast

    monkeypatch.setattr(corrections, "mahalanobis_to_landmarks", both)
    stream = KinematicStream(two_rings(), noise="thesis", seed=0)
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", backend="numpy")
    kinds = set()
    for _ in range(400):
        kinds.update(a.kind for a in ekf.step_frame(frame).associations)
        frame = stream.step((0.3, 0.3))
    assert len(checked) > 1500 and max(checked) >= 25
    assert kinds == {"update", "new", "rejected"}


def random_case(rng, m):
    n = 3 + 2 * m
    A = rng.standard_normal((n, n))
    P = A @ A.T * 1e-3 + 1e-6 * np.eye(n)
    x = rng.uniform(-3, 3, n)
    return x, P


@pytest.mark.parametrize("closed_form", CLOSED_FORMS)
@pytest.mark.parametrize("m", [1, 2, 15, 100])
def test_closed_form_matches_batched_form_on_random_states(m, closed_form):
    rng = np.random.default_rng(m)
    R = np.array([[0.002, 1e-5], [1e-5, 0.00017]])
    for _ in range(20):
        x, P = random_case(rng, m)
        z = np.array([rng.uniform(0.1, 2.0), rng.uniform(-np.pi, np.pi)])
        ref = _mahalanobis_batched(x[:3], x[3:].reshape(-1, 2), P, R, z)
        np.testing.assert_allclose(closed_form(x[:3], x[3:].reshape(-1, 2), P, R, z), ref, rtol=1e-12)
        # a state inside a larger buffer, a non-contiguous landmark array, z as a tuple
        big = np.zeros((P.shape[0] + 8, P.shape[0] + 8))
        big[:P.shape[0], :P.shape[0]] = P
        lm = np.asfortranarray(x[3:].reshape(-1, 2))
        got = closed_form(x[:3], lm, big[:P.shape[0] + 4, :P.shape[0] + 4], R, tuple(z))
        np.testing.assert_allclose(got, ref, rtol=1e-12)


@pytest.mark.parametrize("closed_form", CLOSED_FORMS)
def test_asymmetric_p_is_read_as_documented(closed_form):
    """Robot and landmark blocks enter through their symmetric part, the cross block through P[:3]."""
    rng = np.random.default_rng(3)
    x, P = random_case(rng, 6)
    R = np.diag([0.002, 0.00017])
    z = np.array([0.8, 0.2])
    lm = x[3:].reshape(-1, 2)
    skew = 1e-4 * rng.standard_normal(P.shape)
    skew -= skew.T
    skew[:3, 3:] = skew[3:, :3] = 0.0
    lower = np.zeros_like(P)
    lower[3:, :3] = 1e-4 * rng.standard_normal((P.shape[0] - 3, 3))
    base = closed_form(x[:3], lm, P, R, z)
    for Q in (P + skew, P + lower, P + skew + lower):
        got = closed_form(x[:3], lm, Q, R, z)
        np.testing.assert_allclose(got, base, rtol=1e-12)
        np.testing.assert_allclose(got, _mahalanobis_batched(x[:3], lm, Q, R, z), rtol=1e-12)


@pytest.mark.parametrize("closed_form", CLOSED_FORMS)
def test_degenerate_geometry_and_covariance_match_batched_form(closed_form):
    R = np.diag([0.002, 0.00017])
    z = np.array([0.5, 0.1])
    pose = np.array([0.2, -0.1, 0.3])
    # a landmark exactly at the robot: the distance is still defined (q floored)
    lm = np.array([[0.2, -0.1], [1.0, 0.5]])
    P = 1e-3 * np.eye(7)
    np.testing.assert_allclose(closed_form(pose, lm, P, R, z),
                               _mahalanobis_batched(pose, lm, P, R, z), rtol=1e-12)
    # singular S (no uncertainty at all) and an indefinite P give inf, without warnings
    with np.errstate(all="raise"):
        assert np.all(np.isinf(closed_form(pose, lm[1:], np.zeros((5, 5)), np.zeros((2, 2)), z)))
        bad = -np.eye(5)
        got = closed_form(pose, lm[1:], bad, R, z)
    assert np.array_equal(got, _mahalanobis_batched(pose, lm[1:], bad, R, z))
    assert closed_form(pose, np.empty((0, 2)), np.zeros((3, 3)), R, z).shape == (0,)
