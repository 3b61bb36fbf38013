"""Time-stamped input: intervals of any length, zero intervals, noise densities, the noise
attributes, StampedFilter, and replay of variable-interval runs.

Streams come from ``trajslam_bench.estimation.synthetic.KinematicStream`` (a kinematic
unicycle with the profile's noise), not from the MuJoCo world.
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import (EKFSLAM, EstimationError, KinematicStream, StampedFilter, TraceRecorder,
                                       load_trace, replay)
from trajslam_bench.estimation.synthetic import two_rings
from trajslam_bench.noise import get_profile

Q = np.diag([0.01, 0.0017])
R = np.diag([0.002, 0.00017])


def make(**kwargs) -> EKFSLAM:
    return EKFSLAM((0.0, 0.0, 0.3), noise=None, Q=Q, R=R, **kwargs)


# ---------------------------------------------------------------- intervals and noise density
def test_process_noise_grows_with_time_not_with_the_number_of_predictions():
    """0.6 s in one predict, in 6 of 0.1 s or in 60 irregular ones: the same heading and
    along-track variance (exactly: white noise adds variance per second), the same mean
    (exact-arc motion at constant velocity), the cross-track variance to a few per cent."""
    u = (0.3, 0.0)
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.uniform(0, 0.6, 59))
    splits = {"one": [0.6], "six": [0.1] * 6, "irregular": np.diff(np.concatenate([[0.0], cuts, [0.6]]))}
    out = {}
    for name, dts in splits.items():
        ekf = make(motion="arc", Cx_density=np.diag([1e-4, 1e-4, 1e-5]))
        for dt in dts:
            ekf.predict(u, dt)
        out[name] = ekf
    P1 = out["one"].pose_covariance
    c, s = np.cos(0.3), np.sin(0.3)
    along = lambda P: np.array([c, s]) @ P[:2, :2] @ np.array([c, s])  # noqa: E731
    cross = lambda P: np.array([-s, c]) @ P[:2, :2] @ np.array([-s, c])  # noqa: E731
    for name in ("six", "irregular"):
        P = out[name].pose_covariance
        np.testing.assert_allclose(out[name].pose, out["one"].pose, rtol=0, atol=1e-12)
        assert P[2, 2] == pytest.approx(P1[2, 2], rel=1e-12)
        assert along(P) == pytest.approx(along(P1), rel=1e-12)
        # one arc step bends by its turn-rate noise at mid-interval (T^3 / 4), many steps integrate it (T^3 / 3)
        assert cross(P) == pytest.approx(cross(P1), rel=0.35)
    # the heading variance is the density times the elapsed time
    assert P1[2, 2] == pytest.approx(Q[1, 1] * 0.1 * 0.6 + 1e-5 * 0.6, rel=1e-12)
    # the per-step noise of a predict over dt is Q dt_nominal / dt and Cx dt / dt_nominal
    q, cx = out["one"].step_noise(u, 0.6)
    np.testing.assert_allclose(q, Q * 0.1 / 0.6, rtol=1e-15)
    np.testing.assert_allclose(cx, np.diag([1e-4, 1e-4, 1e-5]) * 0.6, rtol=1e-15)


def test_nominal_interval_keeps_the_per_step_numbers_bit_for_bit():
    a, b = make(Cx=np.diag([1e-6] * 3)), make(Cx=np.diag([1e-6] * 3))
    for _ in range(20):
        a.predict((0.2, 0.5))
        b.predict((0.2, 0.5), 0.1)
    assert np.array_equal(a.covariance, b.covariance) and np.array_equal(a.state, b.state)
    q, cx = a.step_noise((0.2, 0.5))
    assert q is a.Q and cx is a.Cx


def test_zero_interval_applies_measurements_without_prediction():
    ekf = make()
    ekf.step((0.2, 0.1), [(0.5, 0.2), (0.4, -1.0)])
    ref = make()
    ref.set_state(ekf.state, ekf.covariance)
    tick = ekf.step((5.0, 5.0), [(0.5, 0.21)], dt=0.0)  # the odometry is not used without an interval
    assert tick.dt == 0.0 and tick.predictions == 0 and tick.n_updates == 1
    ref.observe((0.5, 0.21))
    np.testing.assert_array_equal(ekf.state, ref.state)
    np.testing.assert_array_equal(ekf.covariance, ref.covariance)
    before = ekf.state, ekf.covariance
    ekf.predict((1.0, 1.0), 0.0)
    np.testing.assert_array_equal(ekf.state, before[0])
    np.testing.assert_array_equal(ekf.covariance, before[1])


@pytest.mark.parametrize("dt", [-0.1, -1e-12, np.nan, np.inf, "soon"])
def test_bad_interval_raises_and_leaves_the_estimate(dt):
    ekf = make()
    ekf.step((0.2, 0.1), [(0.5, 0.2)])
    before = ekf.state, ekf.covariance
    with pytest.raises(EstimationError, match="interval dt"):
        ekf.step((0.2, 0.1), [(0.5, 0.2)], dt=dt)
    with pytest.raises(EstimationError, match="interval dt"):
        ekf.predict((0.2, 0.1), dt)
    np.testing.assert_array_equal(ekf.state, before[0])
    np.testing.assert_array_equal(ekf.covariance, before[1])


@pytest.mark.parametrize("observations", [np.zeros((2, 3)), np.zeros((3,)), np.zeros((1, 2, 2)), (0.5, 0.2)])
def test_observations_of_the_wrong_shape_raise_naming_the_shape(observations):
    ekf = make()
    with pytest.raises(EstimationError, match=r"shape \(k, 2\)"):
        ekf.step((0.1, 0.0), observations)
    assert ekf.n_landmarks == 0 and np.all(ekf.covariance == 0)
    with pytest.raises(EstimationError, match=r"landmark_ids must have shape \(2,\)"):
        ekf.step((0.1, 0.0), [(0.5, 0.1), (0.6, 0.2)], landmark_ids=[1, 2, 3])
    assert ekf.step((0.1, 0.0), np.empty((0, 2))).n_landmarks == 0


# ---------------------------------------------------------------- noise parameters
def test_user_noise_gets_no_hidden_profile_values():
    ekf = EKFSLAM(Q=Q, R=R)
    assert np.all(ekf.Cx == 0) and np.all(ekf.slip == 0) and ekf.profile_name is None and ekf.motion == "arc"
    with pytest.raises(EstimationError, match="Q .or Q_density. and R must be given"):
        EKFSLAM(Q=Q)
    with pytest.raises(EstimationError, match="Q .or Q_density. and R must be given"):
        EKFSLAM(R=R, Cx=np.eye(3))
    # a named profile gives everything, each overridable
    prof = get_profile("calibrated")
    ekf = EKFSLAM(noise="calibrated", R=2 * R)
    np.testing.assert_array_equal(ekf.Q, prof.Q)
    np.testing.assert_array_equal(ekf.R, 2 * R)
    np.testing.assert_array_equal(ekf.Cx, prof.Cx)
    np.testing.assert_array_equal(ekf.slip, prof.slip_matrix)
    assert ekf.motion == prof.motion == "euler" and EKFSLAM(noise="calibrated", motion="arc").motion == "arc"


def test_densities_and_profiles_convert_between_intervals():
    a = EKFSLAM(Q_density=Q * 0.1, R=R, Cx_density=np.diag([1e-5, 1e-5, 1e-6]), dt=0.1)
    np.testing.assert_allclose(a.Q, Q, rtol=1e-15)
    np.testing.assert_allclose(a.Cx, np.diag([1e-6, 1e-6, 1e-7]), rtol=1e-15)
    b = EKFSLAM(noise="calibrated", dt=0.01)  # the profile's values are per 0.1 s
    c = EKFSLAM(noise="calibrated")
    np.testing.assert_allclose(b.Q_density, c.Q_density, rtol=1e-15)
    np.testing.assert_allclose(b.Cx_density, c.Cx_density, rtol=1e-15)
    np.testing.assert_allclose(b.slip * b.dt, c.slip * c.dt, rtol=1e-15)
    np.testing.assert_allclose(b.Q, 10 * c.Q, rtol=1e-15)
    # assigning dt keeps the densities
    c.dt = 0.01
    np.testing.assert_allclose(c.Q, b.Q, rtol=1e-15)
    with pytest.raises(EstimationError):
        c.dt = 0.0


def test_every_noise_attribute_is_applied_or_raises():
    def heading_variance(ekf):
        ekf.set_state(np.array([0.0, 0.0, 0.3]), np.zeros((3, 3)))
        ekf.predict((0.3, 0.5))
        return ekf.pose_covariance[2, 2]

    ekf = make()
    base = heading_variance(ekf)
    ekf.Q = np.diag([0.01, 0.0034])  # filterpy's own name: the filter's odometry noise
    assert heading_variance(ekf) == pytest.approx(2 * base, rel=1e-12)
    ekf.control_noise = Q
    assert heading_variance(ekf) == pytest.approx(base, rel=1e-12) and ekf.control_noise is ekf.Q
    ekf.Q_density = Q * 0.2
    assert heading_variance(ekf) == pytest.approx(2 * base, rel=1e-12)
    ekf.Q = Q
    ekf.Cx = np.diag([0.0, 0.0, 1e-3])
    assert heading_variance(ekf) == pytest.approx(base + 1e-3, rel=1e-12)
    assert ekf.state_noise is ekf.Cx
    ekf.Cx_density = np.diag([0.0, 0.0, 2e-2])
    assert heading_variance(ekf) == pytest.approx(base + 2e-3, rel=1e-12)
    ekf.Cx = np.zeros((3, 3))
    ekf.slip = [0, 0, 0, 0.0034]  # var w += 0.0034 |w| with |w| = 0.5: Q_ww doubles
    assert heading_variance(ekf) == pytest.approx(2 * base, rel=1e-12)
    ekf.R = 2 * R
    assert np.array_equal(ekf.R, 2 * R)
    # changing a returned matrix in place would do nothing, so it is refused
    for name in ("Q", "control_noise", "Q_density", "R", "Cx", "state_noise", "Cx_density", "slip"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(ekf, name)[0, 0] = 1.0
    # filterpy's full-state Q, or anything else that is not a valid 2x2 covariance, is refused
    for bad in (np.eye(3), -Q, [[0.01, 0.1], [0.1, 0.0017]], [[np.nan, 0], [0, 1]]):
        with pytest.raises(EstimationError, match="Q"):
            ekf.Q = bad
    with pytest.raises(EstimationError, match="slip"):
        ekf.slip = [-1, 0, 0, 0]


def test_slip_noise_follows_the_motion():
    ekf = make(slip=[[1e-3, 2e-3], [3e-3, 4e-3]])
    q, _ = ekf.step_noise((-0.2, 0.5))
    np.testing.assert_allclose(q, Q + np.diag([1e-3 * 0.2 + 2e-3 * 0.5, 3e-3 * 0.2 + 4e-3 * 0.5]), rtol=1e-15)
    q, _ = ekf.step_noise((-0.2, 0.5), 0.05)
    np.testing.assert_allclose(q, 2 * (Q + np.diag([1e-3 * 0.2 + 2e-3 * 0.5, 3e-3 * 0.2 + 4e-3 * 0.5])), rtol=1e-15)


# ---------------------------------------------------------------- StampedFilter
def irregular_stream(n_ticks=120, seed=3):
    """A kinematic run at 0.1 s ticks, told as a log: odometry at irregular stamps (about
    100 Hz within a tick, the tick's velocity), the tick's measurements sharing one stamp."""
    stream = KinematicStream(two_rings(30), noise="thesis", seed=seed, x0=(0.0, 0.3, 0.0))
    frames = [stream.reset()]
    rng = np.random.default_rng(seed)
    commands = [(0.25, 0.6 * np.sin(0.05 * k)) for k in range(n_ticks)]
    for u in commands:
        frames.append(stream.step(u))
    odometry = []
    for k in range(n_ticks):
        cuts = np.sort(rng.uniform(0.0, 0.1, rng.integers(0, 15)))
        for c in np.concatenate([[0.0], cuts]):
            odometry.append((0.1 * k + c, *frames[k + 1].odometry))
    return frames, odometry


def feed(stamped: StampedFilter, frames, odometry, dt=0.1):
    events = [(t, 0, (v, w)) for t, v, w in odometry]
    events += [(dt * k, 1, f) for k, f in enumerate(frames)]
    for t, kind, item in sorted(events, key=lambda e: (e[0], e[1])):
        if kind == 0:
            stamped.odometry(t, *item)
        else:
            stamped.measurements(t, item.observations, item.landmark_ids, pose_true=item.pose_true)


def test_stamped_filter_follows_the_fixed_rate_run():
    """Exact-arc motion: splitting a tick at the odometry stamps leaves the mean as it is."""
    frames, odometry = irregular_stream()
    ekf = EKFSLAM(frames[0].pose_true, noise="calibrated", motion="arc")
    stamped = StampedFilter(ekf, t0=0.0)
    feed(stamped, frames, odometry)
    ref = EKFSLAM(frames[0].pose_true, noise="calibrated", motion="arc")
    ref.step_frame(frames[0], dt=0.0)
    for f in frames[1:]:
        ref.step_frame(f)
    assert ekf.slot_ids == ref.slot_ids and ekf.n_landmarks >= 10
    np.testing.assert_allclose(ekf.state, ref.state, rtol=0, atol=1e-3)
    np.testing.assert_allclose(ekf.covariance, ref.covariance, rtol=0, atol=0.02 * np.abs(ref.covariance).max())
    assert stamped.time == pytest.approx(0.1 * (len(frames) - 1))


def test_replay_reproduces_irregular_intervals_and_shared_stamps_exactly(tmp_path):
    frames, odometry = irregular_stream()
    ekf = EKFSLAM(frames[0].pose_true, noise="calibrated")
    rec = TraceRecorder(ekf, two_rings(30))
    feed(StampedFilter(ekf, t0=0.0, recorder=rec), frames, odometry)
    tr = rec.to_arrays()
    assert len(np.unique(np.round(tr["dt"], 12))) > 20 and np.sum(tr["dt"] == 0.0) > 50  # irregular; shared stamps
    counts = np.bincount(tr["obs_tick"])
    assert counts.max() >= 3  # several measurements at one stamp
    np.testing.assert_allclose(tr["t"][-1], 0.1 * (len(frames) - 1), atol=1e-9)
    rec.save(tmp_path / "run.npz")
    again = replay(load_trace(tmp_path / "run.npz"))
    np.testing.assert_array_equal(again["x_est"], tr["x_est"])
    np.testing.assert_array_equal(again["p_diag"], tr["p_diag"])
    # a replay at the nominal interval (what a single recorded dt gave) is wrong
    fixed = dict(tr, dt=np.full_like(tr["dt"], 0.1))
    wrong = replay(fixed)["x_est"][-1, :2]
    assert np.linalg.norm(wrong - tr["x_est"][-1, :2]) > 0.1


@pytest.mark.parametrize("case", ["backwards", "measurement first", "nan stamp", "nan odometry", "inf range"])
def test_stamped_filter_rejects_bad_input_untouched(case):
    ekf = make()
    stamped = StampedFilter(ekf)
    if case == "measurement first":
        with pytest.raises(EstimationError, match="before the first odometry"):
            stamped.measurements(0.0, [(0.5, 0.1)])
        assert ekf.n_landmarks == 0
        return
    stamped.odometry(1.0, 0.2, 0.1)
    stamped.measurements(1.05, [(0.5, 0.1)])
    before = ekf.state, ekf.covariance, stamped.time
    with pytest.raises(EstimationError) as info:
        if case == "backwards":
            stamped.odometry(1.01, 0.2, 0.1)
        elif case == "nan stamp":
            stamped.measurements(np.nan, [(0.5, 0.1)])
        elif case == "nan odometry":
            stamped.odometry(1.2, np.nan, 0.1)
        else:
            stamped.measurements(1.2, [(np.inf, 0.1)])
    assert {"backwards": "backwards", "nan stamp": "finite", "nan odometry": "finite",
            "inf range": "finite"}[case] in str(info.value)
    np.testing.assert_array_equal(ekf.state, before[0])
    np.testing.assert_array_equal(ekf.covariance, before[1])
    assert stamped.time == before[2]


def test_old_traces_with_a_single_dt_still_replay(tmp_path):
    frames, _ = irregular_stream(n_ticks=40)
    ekf = EKFSLAM(frames[0].pose_true, noise="thesis", Cx=np.diag([1e-6] * 3))
    rec = TraceRecorder(ekf)
    for f in frames:
        rec.step_frame(f)
    tr = rec.to_arrays()
    old = {k: tr[k] for k in ("x_true", "odometry", "obs_tick", "obs_range", "obs_bearing", "obs_landmark", "x_est",
                              "p_diag", "landmarks_true", "Q", "R", "Cx", "association_threshold", "x0", "P0")}
    old["dt"] = np.float64(0.1)
    np.savez(tmp_path / "old.npz", **old)
    loaded = load_trace(tmp_path / "old.npz")
    assert loaded["dt"].shape == (len(frames),) and str(loaded["motion"]) == "euler"
    np.testing.assert_array_equal(replay(loaded)["x_est"], tr["x_est"])
