"""Data association: Mahalanobis gating, two-threshold rule, known correspondence."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import (CHI2_2DOF_95, EKFSLAM, KinematicStream, mahalanobis_to_landmarks,
                                       nearest_within_gate)
from trajslam_bench.estimation import kernels

needs_numba = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not importable")
BACKENDS = ["numpy", pytest.param("numba", marks=needs_numba)]
DISTANCES = {"numpy": mahalanobis_to_landmarks, "numba": kernels.mahalanobis_to_landmarks}


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("backend", BACKENDS)
def test_vectorised_distance_equals_dense_innovation_covariance(backend):
    rng = np.random.default_rng(0)
    n = 3 + 2 * 6
    A = rng.standard_normal((n, n))
    P = A @ A.T * 0.01 + 1e-3 * np.eye(n)
    x = rng.standard_normal(n)
    R = np.diag([0.002, 0.00017])
    z = np.array([0.7, 0.4])
    d2 = DISTANCES[backend](x[:3], x[3:].reshape(-1, 2), P, R, z)
    for j in range(6):
        i = 3 + 2 * j
        dx, dy = x[i] - x[0], x[i + 1] - x[1]
        q = dx * dx + dy * dy
        H = np.zeros((2, n))
        H[:, :3] = [[-dx / np.sqrt(q), -dy / np.sqrt(q), 0], [dy / q, -dx / q, -1]]
        H[:, i:i + 2] = [[dx / np.sqrt(q), dy / np.sqrt(q)], [-dy / q, dx / q]]
        S = H @ P @ H.T + R
        y = np.array([z[0] - np.sqrt(q), wrap(z[1] - np.arctan2(dy, dx) + x[2])])
        assert d2[j] == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-10)


def test_nearest_within_gate_rules():
    assert nearest_within_gate(np.empty(0), 5.99) == ("new", 0, float("inf"))
    assert nearest_within_gate(np.array([9.0, 2.0, 3.0]), 5.99) == ("update", 1, 2.0)
    assert nearest_within_gate(np.array([9.0, 7.0]), 5.99) == ("new", 2, 7.0)  # single threshold
    assert nearest_within_gate(np.array([9.0, 7.0]), 5.99, 18.4) == ("rejected", -1, 7.0)
    assert nearest_within_gate(np.array([19.0, 27.0]), 5.99, 18.4) == ("new", 2, 19.0)


def ring_of_landmarks(n=8, radius=1.3, centre=(0.0, 1.0)):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False) - np.pi / 2 + np.pi / n
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_merge_no_duplicate_under_thesis_noise(seed, backend):
    """Regime: simulated odometry and sensor noise of the ``thesis`` profile (Table 5.2), the
    filter on the ``calibrated`` profile (the same Q and R, a 1e-6 state-noise floor), gate
    5.99 and new-landmark threshold 18.42. Eight landmarks on a ring, neighbours 0.99 m apart
    and seen together (range 0.6 m) from the midpoint; the robot drives a 1 m circle inside
    the ring twice (420 ticks), so every landmark is re-observed after a full loop.
    """
    lm = ring_of_landmarks()
    assert np.allclose(np.linalg.norm(lm - np.roll(lm, 1, axis=0), axis=1), 0.995, atol=0.01)
    stream = KinematicStream(lm, noise="thesis", seed=seed)
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", backend=backend)
    both_seen = 0
    for t in range(420):
        # ids are passed only to record which true landmark created each slot
        summary = ekf.step_frame(frame)
        both_seen += len(frame.landmark_ids) >= 2
        assert summary.n_new == 0 or t < 220  # nothing new once the first loop is done
        frame = stream.step((0.3, 0.3))
    assert both_seen > 20
    assert ekf.n_landmarks == len(lm)
    assert sorted(ekf.slot_ids) == list(range(len(lm)))  # one slot per landmark: no merge, no duplicate
    err = np.linalg.norm(ekf.landmarks - lm[ekf.slot_ids], axis=1)
    assert err.max() < 0.1


@pytest.mark.parametrize("backend", BACKENDS)
def test_single_threshold_rule_is_available(backend):
    ekf = EKFSLAM(noise="calibrated", new_landmark_threshold=None, backend=backend)
    assert ekf.new_landmark_threshold is None and ekf.association_threshold == CHI2_2DOF_95
    ekf.step((0.0, 0.0), [(0.5, 0.0)])
    # 0.5 m further along the same ray: far outside the gate, a new landmark straight away
    assert ekf.step((0.0, 0.0), [(1.0, 0.0)]).n_new == 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_known_correspondence_maps_ids_to_slots(backend):
    ekf = EKFSLAM(noise="calibrated", known_correspondence=True, backend=backend)
    s = ekf.step((0.0, 0.0), [(0.5, 0.1), (0.5, 1.0)], landmark_ids=[17, 4])
    assert [a.kind for a in s.associations] == ["new", "new"]
    # same range/bearing as id 17 but labelled 4: known mode trusts the label
    s = ekf.step((0.0, 0.0), [(0.5, 0.1)], landmark_ids=[4])
    assert s.associations[0].kind == "update" and s.associations[0].slot == 1
    assert ekf.slot_of(17) == 0 and ekf.slot_of(4) == 1 and ekf.slot_of(3) is None
    # np.trace of the (n x 2) gain: K[0, 0] + K[1, 1], may have either sign
    assert s.trace_K == pytest.approx(ekf.K[0, 0] + ekf.K[1, 1]) and s.trace_K != 0.0
    assert s.associations[0].nis > 100  # the mislabelled observation is 0.45 m off
