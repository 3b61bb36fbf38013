"""Trace recording, .npz round trip, offline replay; consistency diagnostics; noise calibration."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import (EKFSLAM, TRACE_KEYS, EstimationError, KinematicStream, TraceRecorder,
                                       chi2_interval, consistency_summary, estimate_control_noise, filter_from_trace,
                                       load_trace, nees, replay, rerun)
from trajslam_bench.estimation.kernels import HAVE_NUMBA
from trajslam_bench.metrics import trace_metrics
from trajslam_bench.noise import calibrated_profile, get_profile

LANDMARKS = np.array([[1.0, 0.3], [1.3, 1.0], [0.7, 1.7], [-0.2, 1.8], [-0.6, 1.1], [-0.3, 0.2]])


def record_run(n_ticks=250, seed=4, **kwargs):
    # a base with the odometry error the calibrated profile corrects
    stream = KinematicStream(LANDMARKS, noise="thesis", seed=seed,
                             odometry_gain=1.0 / np.asarray(get_profile("calibrated").odometry_scale))
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", **kwargs)
    rec = TraceRecorder(ekf, LANDMARKS)
    for t in range(n_ticks):
        rec.step_frame(frame)
        frame = stream.step((0.3, 0.3))
    return rec


def test_trace_has_exactly_the_documented_arrays_and_layout():
    rec = record_run()
    tr = rec.to_arrays()
    assert set(tr) == set(TRACE_KEYS)
    T, n = tr["x_est"].shape[0], rec.ekf.n_landmarks
    assert tr["x_true"].shape == (T, 3) and tr["odometry"].shape == (T, 2)
    np.testing.assert_array_equal(tr["dt"], np.full(T, 0.1))
    np.testing.assert_allclose(tr["t"], 0.1 * np.arange(1, T + 1))
    assert tr["P_pose"].shape == (T, 3, 3) and tr["slot_ids"].tolist() == rec.ekf.slot_ids
    assert str(tr["motion"]) == "euler" and str(tr["linearization"]) == "standard"
    np.testing.assert_array_equal(tr["slip"], get_profile("calibrated").slip_matrix)
    np.testing.assert_array_equal(tr["odometry_scale"], get_profile("calibrated").odometry_scale)
    assert tr["odometry_scale"][1] != 1.0  # the replays below exercise the calibration
    assert tr["x_est"].shape == tr["p_diag"].shape == (T, 3 + 2 * n)
    assert tr["landmarks_true"].shape == (n, 2)
    K = tr["obs_tick"].size
    assert K == tr["obs_range"].size == tr["obs_bearing"].size == tr["obs_landmark"].size == tr["obs_id"].size > 0
    assert np.all(tr["obs_id"] >= 0)  # step_frame passes the stream's landmark ids
    assert np.all(np.diff(tr["obs_tick"]) >= 0)
    # NaN exactly where a landmark was not yet in the state
    first = {}
    for t, s in zip(tr["obs_tick"], tr["obs_landmark"]):
        first.setdefault(int(s), int(t))
    for s in range(n):
        col = 3 + 2 * s
        assert np.all(np.isnan(tr["x_est"][:first[s], col])) and np.all(np.isfinite(tr["x_est"][first[s]:, col]))
    np.testing.assert_array_equal(tr["x_est"][-1], rec.ekf.state)
    np.testing.assert_allclose(tr["landmarks_true"], LANDMARKS[rec.ekf.slot_ids])
    assert tr["x0"].shape == (3,) and np.all(tr["P0"] == 0)
    np.testing.assert_allclose(tr["Q"], get_profile("calibrated").Q)


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not HAVE_NUMBA, reason="numba is not importable"))])
def test_round_trip_and_replay_reproduce_the_estimate(tmp_path, backend):
    rec = record_run(backend=backend)
    path = tmp_path / "run.npz"
    rec.save(path)
    tr = load_trace(path)
    for k, v in rec.to_arrays().items():
        np.testing.assert_array_equal(tr[k], v)
    again = replay(tr, backend=backend)
    np.testing.assert_array_equal(again["x_est"], tr["x_est"])
    np.testing.assert_array_equal(again["p_diag"], tr["p_diag"])
    cross = replay(tr, method="filterpy")
    np.testing.assert_allclose(cross["x_est"], tr["x_est"], rtol=0, atol=1e-10)
    if HAVE_NUMBA:
        other = replay(tr, backend="numpy" if backend == "numba" else "numba")
        # relative to the state's magnitude: a coordinate near zero has no relative accuracy
        np.testing.assert_allclose(other["x_est"], tr["x_est"], rtol=0, atol=1e-12 * np.nanmax(np.abs(tr["x_est"])))
        np.testing.assert_allclose(other["p_diag"], tr["p_diag"], rtol=1e-12, atol=0)
    m = trace_metrics(tr, trajectory_length=25)
    assert len(m["trajectories"]) == 10 and m["rmse_landmarks"] < 0.1 and m["rmse_position"] < 0.1


def test_traces_without_an_odometry_calibration_replay_uncorrected(tmp_path):
    """A trace written before ``odometry_scale`` existed replays as the filter of the time
    ran it (identity); with its recorded calibration a replay uses that one."""
    rec = record_run(n_ticks=60, odometry_scale=(1.0, 1.0))
    tr = rec.to_arrays()
    old = {k: v for k, v in tr.items() if k != "odometry_scale"}
    np.savez(tmp_path / "old.npz", **old)
    loaded = load_trace(tmp_path / "old.npz")
    np.testing.assert_array_equal(loaded["odometry_scale"], [1.0, 1.0])
    np.testing.assert_array_equal(replay(loaded)["x_est"], tr["x_est"])
    corrected = replay({**tr, "odometry_scale": np.array([1.0, 0.97])})
    assert not np.allclose(corrected["x_est"][-1, :3], tr["x_est"][-1, :3])


def test_a_trace_keeps_its_association_rule_and_a_rerun_uses_it(tmp_path):
    """Tight thresholds, so the rules decide differently: a rerun of a JCBB trace is that run
    again, not a nearest-neighbour one; a trace from before the rule was recorded reruns nn."""
    rec = record_run(association="jcbb", association_threshold=2.0, new_landmark_threshold=9.0)
    rec.save(tmp_path / "jcbb.npz")
    tr = load_trace(tmp_path / "jcbb.npz")
    assert str(tr["association"]) == "jcbb" and filter_from_trace(tr).association == "jcbb"
    again = rerun(tr).to_arrays()
    np.testing.assert_array_equal(again["obs_landmark"], tr["obs_landmark"])
    np.testing.assert_array_equal(again["x_est"], tr["x_est"])
    nn = rerun(tr, association="nn").to_arrays()
    assert not np.array_equal(nn["obs_landmark"], tr["obs_landmark"])
    np.savez(tmp_path / "old.npz", **{k: v for k, v in tr.items() if k != "association"})
    old = load_trace(tmp_path / "old.npz")
    assert str(old["association"]) == "nn"
    np.testing.assert_array_equal(rerun(old).to_arrays()["obs_landmark"], nn["obs_landmark"])


def test_load_trace_rejects_other_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(EstimationError, match="missing"):
        load_trace(tmp_path / "x.npz")


def test_nees_nis_of_a_calibrated_filter_are_near_their_dof():
    """Known correspondence, 250 ticks: NIS mean near 2 and NEES mean within a factor of 2 of 3
    (EKF-SLAM slowly becomes overconfident, the Euler model has a small error on arcs)."""
    rec = record_run(known_correspondence=True)
    tr = rec.to_arrays()
    e = nees(tr["x_true"], tr["x_est"][:, :3], np.array(rec.pose_covariances))
    s = consistency_summary(e, rec.nis)
    assert 1.5 < s["nees"]["mean"] < 6.0
    assert 1.6 < s["nis"]["mean"] < 2.5
    assert s["nis"]["fraction_within"] > 0.9
    assert s["nis"]["n"] == len(rec.nis) > 200


def test_nees_hand_computed_and_chi2_interval():
    e = nees(np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 0.0, 3.0 - 2 * np.pi + 0.5]]),
             np.diag([1.0, 4.0, 0.25])[None])
    assert e[0] == pytest.approx(1.0 + 1.0 + 1.0)
    lo, hi = chi2_interval(2)
    assert lo == pytest.approx(0.0506356, abs=1e-6) and hi == pytest.approx(7.377759, abs=1e-5)


def test_estimate_control_noise_recovers_simulated_q():
    stream = KinematicStream(LANDMARKS, noise="thesis", seed=9)
    poses, odo = [stream.reset().pose_true], [np.zeros(2)]
    rng = np.random.default_rng(1)
    for t in range(4000):
        f = stream.step((0.2 + 0.1 * rng.random(), rng.uniform(-0.5, 0.5)))
        poses.append(f.pose_true)
        odo.append(f.odometry)
    Qhat = estimate_control_noise(np.array(poses), np.array(odo), 0.1)
    np.testing.assert_allclose(np.diag(Qhat), get_profile("thesis").sim_q, rtol=0.1)
    assert abs(Qhat[0, 1]) < 1e-3
    prof = calibrated_profile("thesis-0.6", q=np.diag(Qhat))
    assert prof.q == tuple(np.diag(Qhat)) and prof.r == get_profile("thesis-0.6").sim_r
    # the registered profile adds the base's measured wheel slip to the injected noise
    calibrated = get_profile("calibrated")
    assert calibrated.q[0] >= get_profile("thesis").sim_q[0] and calibrated.q[1] > get_profile("thesis").sim_q[1]
    assert calibrated.r == get_profile("thesis").sim_r
    assert calibrated.slip[3] > 0 and calibrated.motion == "euler"
