"""Scoring metrics on small hand-computed examples."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from trajslam_bench.metrics import (average_metrics, collision_free_trajectories, coverage, landmark_rmse_per_step,
                                    orientation_errors, position_errors, trace_metrics, trajectory_rmse)

POSE_TRUE = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 3.1], [2.0, 0.0, -1.0]])
POSE_EST = np.array([[0.3, 0.4, 0.1], [1.0, 2.0, -3.1], [2.0, 0.0, -1.0]])
# landmark slots 0 and 1 are matched, slot 2 is not in the state until step 2 and unmatched
LM_TRUE = np.array([[1.0, 0.0], [0.0, 1.0], [np.nan, np.nan]])
LM_EST = np.array([
    [[np.nan, np.nan], [np.nan, np.nan], [np.nan, np.nan]],   # nothing observed yet
    [[1.3, 0.4], [np.nan, np.nan], [np.nan, np.nan]],         # one landmark, error 0.5
    [[1.0, 0.0], [0.0, 2.0], [5.0, 5.0]],                     # errors 0 and 1, slot 2 unmatched
])


def test_per_step_errors_hand_computed():
    np.testing.assert_allclose(position_errors(POSE_TRUE, POSE_EST), [math.sqrt(0.25 / 2), math.sqrt(0.5), 0.0])
    # 3.1 - (-3.1) = 6.2 wraps to 6.2 - 2 pi
    np.testing.assert_allclose(orientation_errors(POSE_TRUE, POSE_EST), [0.1, 2 * math.pi - 6.2, 0.0], atol=1e-12)
    lm = landmark_rmse_per_step(LM_TRUE, LM_EST)
    assert math.isnan(lm[0])
    np.testing.assert_allclose(lm[1:], [0.5, math.sqrt((0.0 + 1.0) / 2)])


def test_trajectory_average_eq_4_21_and_json_ready():
    m = trajectory_rmse(POSE_TRUE, POSE_EST, LM_TRUE, LM_EST)
    assert m["rmse_position"] == pytest.approx((math.sqrt(0.125) + math.sqrt(0.5)) / 3)
    assert m["rmse_orientation"] == pytest.approx((0.1 + 2 * math.pi - 6.2) / 3)
    assert m["rmse_landmarks"] == pytest.approx((0.5 + math.sqrt(0.5)) / 2)  # steps with a landmark
    assert m["steps"] == 3
    assert all(type(v) in (float, int) for v in m.values())
    json.dumps(m)


def test_average_over_trajectories_and_episodes():
    a = {"rmse_position": 1.0, "rmse_landmarks": float("nan")}
    b = {"rmse_position": 3.0, "rmse_landmarks": 2.0}
    assert average_metrics([a, b]) == {"rmse_landmarks": 2.0, "rmse_position": 2.0}
    episodes = [average_metrics([a, b]), {"rmse_position": 4.0, "rmse_landmarks": 4.0}]
    assert average_metrics(episodes) == {"rmse_landmarks": 3.0, "rmse_position": 3.0}


def test_coverage_and_collision_free():
    assert coverage([0, 3, 3, 7, 99, -1], 15) == pytest.approx(100 * 3 / 15)
    assert coverage(15, 15) == 100.0
    with pytest.raises(ValueError):
        coverage(16, 15)
    assert collision_free_trajectories([False, True, np.array([0, 0, 1]), np.zeros(25, bool), []]) == 3


def test_trace_metrics_splits_into_trajectories():
    x_est = np.concatenate([POSE_EST, LM_EST.reshape(3, -1)], axis=1)
    trace = {"x_true": np.concatenate([POSE_TRUE, POSE_TRUE]), "x_est": np.concatenate([x_est, x_est]),
             "landmarks_true": LM_TRUE}
    m = trace_metrics(trace, trajectory_length=3)
    one = trajectory_rmse(POSE_TRUE, POSE_EST, LM_TRUE, LM_EST)
    assert len(m["trajectories"]) == 2 and m["steps"] == 6
    for k in ("rmse_position", "rmse_orientation", "rmse_landmarks"):
        assert m[k] == pytest.approx(one[k])
