"""Association of a whole stamp: exclusive assignment and joint compatibility (JCBB)."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import (CHI2_2DOF_95, CHI2_2DOF_9999, EKFSLAM, EstimationError, JointInnovation,
                                       exclusive_nearest, jcbb, nearest_within_gate)
from trajslam_bench.estimation.models import observation_model
from trajslam_bench.estimation.stamp_association import filter_joint_innovation

R = np.diag([0.01 ** 2, 0.005 ** 2])
Q = np.diag([1e-6, 1e-6])


def sighting(pose, landmark):
    return observation_model(pose, landmark)


def filter_with_map(landmarks, pose=(0.0, 0.0, 0.0), pose_sigma=(0.0, 0.0, 0.0), lm_sigma=0.02, **options):
    """A filter whose state holds ``landmarks`` with independent covariance ``lm_sigma^2``."""
    landmarks = np.asarray(landmarks, float)
    n = 3 + 2 * len(landmarks)
    x = np.concatenate([np.asarray(pose, float), landmarks.reshape(-1)])
    P = np.zeros((n, n))
    P[:3, :3] = np.diag(np.square(pose_sigma))
    P[3:, 3:] = np.eye(n - 3) * lm_sigma ** 2
    ekf = EKFSLAM(pose, Q=Q, R=R, **options)
    ekf.set_state(x, P)
    return ekf


def test_exclusive_with_one_observation_is_nearest_neighbour():
    rows = [np.array([9.0, 2.0, 3.0]), np.array([9.0, 7.0]), np.array([19.0, 27.0]), np.empty(0)]
    for d2 in rows:
        kind, slot, best = nearest_within_gate(d2, CHI2_2DOF_95, CHI2_2DOF_9999)
        (decision,) = exclusive_nearest(d2[None, :], CHI2_2DOF_95, CHI2_2DOF_9999)
        assert decision.kind == kind and decision.d2 == best
        assert decision.slot == (slot if kind == "update" else -1)


def test_exclusive_gives_each_landmark_at_most_one_observation():
    # both observations nearest to landmark 0; nearest neighbour would update it twice
    d2 = np.array([[0.5, 4.0], [1.0, 30.0]])
    a, b = exclusive_nearest(d2, CHI2_2DOF_95, CHI2_2DOF_9999)
    # the assignment with the most pairings: obs 1 can only go to 0, so obs 0 takes 1
    assert (a.kind, a.slot, b.kind, b.slot) == ("update", 1, "update", 0)
    # a second observation of a landmark taken by another is new when no free one is near
    a, b = exclusive_nearest(np.array([[0.5], [1.0]]), CHI2_2DOF_95, CHI2_2DOF_9999)
    assert (a.kind, a.slot) == ("update", 0) and b.kind == "new" and b.d2 == np.inf


def test_exclusive_rejects_an_observation_near_a_free_landmark_outside_the_gate():
    a, b = exclusive_nearest(np.array([[0.5, 9.0], [1.0, 10.0]]), CHI2_2DOF_95, CHI2_2DOF_9999)
    assert (a.kind, a.slot) == ("update", 0)
    assert (b.kind, b.slot, b.d2) == ("rejected", -1, 10.0)


def two_close_landmarks_case():
    """Two landmarks 0.18 m apart 3 m ahead; the robot's heading is uncertain, so both
    observations fall in the gates of both landmarks."""
    true = np.array([[3.0, -0.09], [3.0, 0.09]])
    ekf = filter_with_map(true, pose_sigma=(0.01, 0.01, 0.05), lm_sigma=0.01)
    # the robot is really turned by 0.04 rad: both sightings shift towards landmark 1
    true_pose = (0.0, 0.0, -0.04)
    zs = np.array([sighting(true_pose, true[0]), sighting(true_pose, true[1])])
    return ekf, zs


def test_nearest_neighbour_mixes_up_two_close_landmarks():
    ekf, zs = two_close_landmarks_case()
    d2 = np.array([ekf.correction.distances(ekf._state, ekf._R, tuple(z)) for z in zs])
    assert d2.argmin(axis=1).tolist() == [1, 1]  # both sightings nearest to landmark 1
    tick = ekf.step((0.0, 0.0), zs, dt=0.0)
    # the first takes landmark 1; after that update the second gates with neither and
    # becomes a duplicate of landmark 1
    assert [(a.kind, a.slot) for a in tick.associations] == [("update", 1), ("new", 2)]


@pytest.mark.parametrize("association", ["exclusive", "jcbb"])
def test_stamp_association_keeps_two_close_landmarks_apart(association):
    ekf, zs = two_close_landmarks_case()
    ekf = filter_with_map(ekf.landmarks, pose_sigma=(0.01, 0.01, 0.05), lm_sigma=0.01, association=association)
    tick = ekf.step((0.0, 0.0), zs, dt=0.0)
    assert [(a.kind, a.slot) for a in tick.associations] == [("update", 0), ("update", 1)]
    assert ekf.pose[2] == pytest.approx(-0.04, abs=0.01)  # the joint update recovers the heading
    assert ekf.n_landmarks == 2


def test_jcbb_rejects_a_pairing_that_is_individually_but_not_jointly_compatible():
    """Three landmarks in a row; the robot's heading is uncertain. The true sightings of
    landmarks 0 and 1 plus a clutter return next to landmark 2 that disagrees with the
    heading the other two imply: individually every sighting gates, jointly the clutter
    does not."""
    true = np.array([[2.0, -1.0], [2.0, 0.0], [2.0, 1.0]])
    pose_sigma = (0.005, 0.005, 0.05)
    ekf = filter_with_map(true, pose_sigma=pose_sigma, lm_sigma=0.005, association="jcbb")
    true_pose = (0.0, 0.0, 0.06)  # the robot is turned 0.06 rad left: bearings are 0.06 smaller
    clutter = sighting((0.0, 0.0, -0.06), true[2])  # as if turned the other way
    zs = np.array([sighting(true_pose, true[0]), sighting(true_pose, true[1]), clutter])
    d2 = np.array([ekf.correction.distances(ekf._state, ekf._R, tuple(z)) for z in zs])
    assert (d2.min(axis=1) < CHI2_2DOF_95).all()  # each is individually compatible
    nn = exclusive_nearest(d2, CHI2_2DOF_95, CHI2_2DOF_9999)
    assert [(d.kind, d.slot) for d in nn] == [("update", 0), ("update", 1), ("update", 2)]
    joint = JointInnovation(ekf.state, ekf.covariance, R, zs)
    assert joint([(0, 0), (1, 1), (2, 2)]) > 11.07  # beyond the 95 % quantile for 6 dof
    decisions = jcbb(d2, joint, CHI2_2DOF_95, CHI2_2DOF_9999)
    assert [(d.kind, d.slot) for d in decisions[:2]] == [("update", 0), ("update", 1)]
    assert decisions[2].kind in ("rejected", "new") and decisions[2].slot == -1
    tick = ekf.step((0.0, 0.0), zs, dt=0.0)
    assert [a.slot for a in tick.associations][:2] == [0, 1]
    assert tick.associations[2].kind != "update"


def test_joint_innovation_of_one_pair_is_the_individual_distance():
    rng = np.random.default_rng(3)
    true = rng.uniform(-3, 3, (4, 2)) + [5.0, 0.0]
    ekf = filter_with_map(true + rng.normal(0, 0.02, true.shape), pose_sigma=(0.02, 0.03, 0.02))
    z = sighting((0.01, -0.02, 0.01), true[2])
    joint = JointInnovation(ekf.state, ekf.covariance, R, z[None, :])
    d2 = ekf.correction.distances(ekf._state, ekf._R, tuple(z))
    for j in range(4):
        assert joint([(0, j)]) == pytest.approx(d2[j], rel=1e-9)


@pytest.mark.parametrize("linearization", ["standard", "fej"])
def test_jcbb_linearises_where_the_filter_does(linearization):
    """A FEJ filter's distances use its first estimates; the joint test of one pairing must
    give the same number, which Jacobians at the current estimate do not."""
    rng = np.random.default_rng(5)
    true = rng.uniform(-1, 1, (4, 2)) + [1.2, 0.0]
    ekf = filter_with_map(true + rng.normal(0, 0.05, true.shape), pose_sigma=(0.02, 0.03, 0.02), lm_sigma=0.05,
                          backend="numpy", linearization=linearization)
    pose = np.zeros(3)
    for _ in range(15):  # updates move the estimate away from the first estimates
        ekf.predict((0.1, 0.2), 0.1)
        pose = pose + 0.1 * np.array([0.1 * np.cos(pose[2]), 0.1 * np.sin(pose[2]), 0.2])
        for j in range(4):
            ekf.observe(tuple(sighting(pose, true[j])), slot=j)
        ekf.end_tick()
    zs = np.array([sighting(pose, true[1]), sighting(pose, true[3])])
    joint = filter_joint_innovation(ekf.correction, ekf._state, ekf._R, zs)
    at_estimate = JointInnovation(ekf.state, ekf.covariance, R, zs)
    for i in range(2):
        d2 = ekf.correction.distances(ekf._state, ekf._R, tuple(zs[i]))
        for j in range(4):
            assert joint([(i, j)]) == pytest.approx(d2[j], rel=1e-9)
            if linearization == "standard":
                assert at_estimate([(i, j)]) == pytest.approx(d2[j], rel=1e-9)
    if linearization == "fej":
        assert not np.allclose([at_estimate([(0, j)]) for j in range(4)],
                               [joint([(0, j)]) for j in range(4)], rtol=1e-6)


def test_jcbb_prefers_more_pairings_then_the_smaller_joint_distance():
    d2 = np.array([[1.0, 2.0], [1.5, 0.1]])

    def joint(pairs):  # independent pairings: the joint distance is the sum
        return sum(d2[i, j] for i, j in pairs)

    decisions = jcbb(d2, joint, CHI2_2DOF_95)
    assert [(d.kind, d.slot) for d in decisions] == [("update", 0), ("update", 1)]
    assert jcbb(np.empty((0, 3)), joint, CHI2_2DOF_95) == []
    (only,) = jcbb(np.empty((1, 0)), joint, CHI2_2DOF_95, CHI2_2DOF_9999)
    assert only.kind == "new"


def test_stamp_association_leaves_known_correspondence_and_single_observations_alone():
    true = np.array([[3.0, -0.09], [3.0, 0.09]])
    zs = np.array([sighting((0, 0, -0.04), true[0]), sighting((0, 0, -0.04), true[1])])
    runs = []
    for association in ("nn", "exclusive", "jcbb"):
        ekf = filter_with_map(true, pose_sigma=(0.01, 0.01, 0.05), known_correspondence=True,
                              association=association)
        ekf._id_to_slot.update({7: 0, 8: 1})
        ekf.step((0.1, 0.0), zs, landmark_ids=[7, 8], dt=0.1)
        ekf.step((0.1, 0.0), zs[:1], landmark_ids=[7], dt=0.1)
        runs.append(ekf.state)
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])
    with pytest.raises(EstimationError, match="association"):
        EKFSLAM(Q=Q, R=R, association="greedy")
