"""The log runner: a log written from the MuJoCo world with irregular timestamps, read back
from CSV and NPZ, run through the filter and the mapper, checked against the fixed-rate run
of the same data; replay of its trace; the picture; the CLI; bad logs."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from trajslam_bench.cli import main
from trajslam_bench.estimation import EKFSLAM, EstimationError, load_trace, replay
from trajslam_bench.logs import LogError, RobotLog, log_picture, read_log, run_log, write_log
from trajslam_bench.world import World

DT = 0.1


@pytest.fixture(scope="module")
def world_run():
    """200 ticks of the robot on wall-1 (thesis noise): the frames and the true landmarks."""
    world = World("wall-1")
    frames = [world.reset(seed=12)]
    for t in range(200):
        frames.append(world.step((0.2, 0.8 * np.sin(0.05 * t))))
        if frames[-1].collided:
            break
    return frames, world.arena.landmarks.copy()


def log_from_frames(frames, landmarks, seed=0) -> RobotLog:
    """The frames told as a robot's log: tick k's odometry (the mean velocity over the tick)
    stamped at the tick's start and repeated at 0-14 irregular stamps inside it (an encoder
    at about 100 Hz); every measurement of a tick, the scan and the truth at the tick's end."""
    rng = np.random.default_rng(seed)
    odometry, measurements, ids, scans, truth = [], [], [], [], []
    for k, f in enumerate(frames):
        t = DT * k
        truth.append((t, *f.pose_true))
        for r, b, i in zip(f.landmark_ranges, f.landmark_bearings, f.landmark_ids):
            measurements.append((t, r, b))
            ids.append(i)
        scans += [(t, a, r) for a, r in zip(f.scan_angles, f.scan_ranges)]
        if k + 1 < len(frames):
            for c in np.concatenate([[0.0], np.sort(rng.uniform(0.0, DT, rng.integers(0, 15)))]):
                odometry.append((t + c, *frames[k + 1].odometry))
    lm = np.column_stack([np.arange(len(landmarks)), landmarks])
    return RobotLog(np.array(odometry), np.array(measurements), np.array(ids), np.array(scans), np.array(truth), lm)


def fixed_rate(frames) -> EKFSLAM:
    ekf = EKFSLAM(frames[0].pose_true, noise="calibrated", motion="arc")
    ekf.step_frame(frames[0], dt=0.0)  # the log starts at tick 0's stamp: no prediction before it
    for f in frames[1:]:
        ekf.step_frame(f)
    return ekf


def test_irregular_log_gives_the_fixed_rate_estimate(world_run, tmp_path):
    frames, landmarks = world_run
    log = log_from_frames(frames, landmarks)
    assert len(log.odometry) > 4 * len(frames)  # far more odometry stamps than ticks
    assert np.max(np.bincount(np.unique(log.measurements[:, 0], return_inverse=True)[1])) >= 3  # shared stamps
    for path in (tmp_path / "csv", tmp_path / "log.npz"):
        write_log(log, path)
        again = read_log(path)
        for name in ("odometry", "measurements", "measurement_ids", "scans", "truth", "landmarks"):
            np.testing.assert_array_equal(getattr(again, name), getattr(log, name))
    # exact-arc motion: splitting a tick at the odometry stamps leaves the mean as it is
    run = run_log(read_log(tmp_path / "csv"), noise="calibrated", motion="arc")
    ref = fixed_rate(frames)
    assert run.ekf.slot_ids == ref.slot_ids and run.ekf.n_landmarks >= 4
    # the same data at other stamps: the estimate agrees to a tenth of a millimetre, the
    # covariance to a few tenths of a per cent (linearisation points inside the ticks)
    np.testing.assert_allclose(run.ekf.state, ref.state, rtol=0, atol=2e-4)
    np.testing.assert_allclose(run.ekf.covariance, ref.covariance, rtol=0, atol=5e-3 * np.abs(ref.covariance).max())
    m = run.metrics
    assert m["ticks"] > len(log.odometry) and m["scans"] == len(frames) and m["matched"] == run.ekf.n_landmarks
    assert m["rmse_position"] < 0.03 and m["rmse_orientation"] < 0.05 and m["rmse_landmarks"] < 0.05
    assert 0.3 < m["nees"] < 10
    np.testing.assert_allclose(run.truth_times, log.truth[:, 0])
    # the trace replays the variable-interval run exactly, from its file too
    run.recorder.save(tmp_path / "trace.npz")
    tr = load_trace(tmp_path / "trace.npz")
    again = replay(tr)
    np.testing.assert_array_equal(again["x_est"], tr["x_est"])
    np.testing.assert_array_equal(again["p_diag"], tr["p_diag"])
    np.testing.assert_allclose(tr["t"], run.times, rtol=0, atol=1e-9)
    # the map: free space and walls where the scans saw them
    grid = run.mapper.grid
    assert (grid == 255).mean() > 0.05 and (grid == 0).sum() > 100
    png = tmp_path / "map.png"
    log_picture(run).save(png)
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 200 and image.std() > 10


def test_log_without_ids_matches_landmarks_by_distance(world_run):
    frames, landmarks = world_run
    log = log_from_frames(frames[:80], landmarks, seed=1)
    log = RobotLog(log.odometry, log.measurements, None, np.empty((0, 3)), log.truth, log.landmarks)
    run = run_log(log, noise="calibrated")
    assert run.mapper is None and not log.has_ids and set(run.ekf.slot_ids) == {-1}
    assert run.metrics["matched"] == run.ekf.n_landmarks and run.metrics["rmse_landmarks"] < 0.05
    with pytest.raises(LogError, match="known_correspondence needs an id"):
        run_log(log, noise="calibrated", known_correspondence=True)
    with pytest.raises(EstimationError, match="Q .or Q_density. and R must be given"):
        run_log(log)


def test_cli_filter_prints_rmse_and_writes_outputs(world_run, tmp_path, capsys):
    frames, landmarks = world_run
    write_log(log_from_frames(frames[:60], landmarks), tmp_path / "log.npz")
    out_json, png, trace = tmp_path / "out.json", tmp_path / "map.png", tmp_path / "trace.npz"
    assert main(["filter", str(tmp_path / "log.npz"), "--q-density", "0.001,0.000245", "--r", "0.002,0.00017",
                 "--slip", "0,0,0,0.000119", "--json", str(out_json), "--png", str(png), "--trace", str(trace)]) == 0
    text = capsys.readouterr().out
    assert "position RMSE" in text and "thesis position error" in text and "orientation RMSE" in text
    assert f"of {len(landmarks)} true landmarks matched by id" in text
    payload = json.loads(out_json.read_text())
    assert payload["metrics"]["rmse_position"] < 0.05 and len(payload["slot_ids"]) == len(payload["landmarks"])
    assert payload["options"]["association"] == "exclusive"  # the command's default
    assert cv2.imread(str(png)) is not None
    assert load_trace(trace)["dt"].size == payload["metrics"]["ticks"]
    assert main(["filter", str(tmp_path / "log.npz")]) == 2
    assert "Q (or Q_density) and R must be given" in capsys.readouterr().err
    assert main(["filter", str(tmp_path / "missing.npz"), "--noise", "calibrated"]) == 2
    assert "no such log" in capsys.readouterr().err


# ---------------------------------------------------------------- bad logs
GOOD = {
    "odometry.csv": "t,v,w\n0.0,0.1,0.0\n0.01,0.1,0.1\n0.03,0.1,0.1\n",
    "measurements.csv": "t,range,bearing,id\n0.01,0.5,0.2,3\n0.01,0.4,-0.5,\n0.02,0.5,0.19,3\n",
}


def write_csv_log(folder, **files):
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in {**GOOD, **files}.items():
        if text is not None:
            (folder / name).write_text(text)
    return folder


def test_good_csv_log_reads(tmp_path):
    log = read_log(write_csv_log(tmp_path / "log"))
    assert log.odometry.shape == (3, 3) and log.measurement_ids.tolist() == [3, -1, 3] and log.truth is None
    run = run_log(log, noise="calibrated")
    assert run.ekf.n_landmarks == 2 and run.metrics["ticks"] == 4


@pytest.mark.parametrize("files, message", [
    ({"odometry.csv": "t,v,w\n0.0,0.1,0.0\n0.02,0.1,0.1\n0.01,0.1,0.1\n"},
     r"odometry.csv line 4, field 't': timestamp 0.01 goes backwards"),
    ({"odometry.csv": "t,v,w\n0.0,0.1,0.0\n0.0,0.1,0.1\n"}, r"odometry.csv line 3, field 't': timestamp 0.0 repeats"),
    ({"measurements.csv": "t,range,bearing\n0.02,0.5,0.2\n0.01,0.5,0.2\n"},
     r"measurements.csv line 3, field 't': timestamp 0.01 goes backwards"),
    ({"measurements.csv": "t,range,bearing\n-0.5,0.5,0.2\n"},
     r"measurements.csv line 2, field 't': measurement at t=-0.5 comes before the first odometry"),
    ({"scans.csv": "t,angle,range\n-1,0.0,0.3\n"}, r"scans.csv line 2, field 't': scan at t=-1.0 comes before"),
    ({"odometry.csv": "t,v,w\n0.0,nan,0.0\n"}, r"odometry.csv line 2, field 'v': nan is not a finite number"),
    ({"measurements.csv": "t,range,bearing\n0.01,inf,0.2\n"},
     r"measurements.csv line 2, field 'range': inf is not a finite number"),
    ({"truth.csv": "t,x,y,theta\n0.0,0,0,-inf\n"}, r"truth.csv line 2, field 'theta': -inf is not a finite"),
    ({"measurements.csv": "t,range,bearing,colour\n0.01,0.5,0.2,red\n"},
     r"measurements.csv line 1: unknown column 'colour'"),
    ({"measurements.csv": "t,range\n0.01,0.5\n"}, r"measurements.csv line 1: missing column\(s\) bearing"),
    ({"odometry.csv": "t,v,w\n0.0,fast,0.0\n"}, r"odometry.csv line 2, field 'v': 'fast' is not a number"),
    ({"measurements.csv": "t,range,bearing,id\n0.01,0.5,0.2,2.5\n"}, r"line 2, field 'id': 2.5 is not a landmark id"),
    ({"measurements.csv": "t,range,bearing\n0.01,-0.5,0.2\n"}, r"line 2, field 'range': -0.5 must be > 0"),
    ({"measurements.csv": "t,range,bearing\n0.01,0.5,0.2,9\n"}, r"line 2: 4 fields where the header has 3"),
    ({"landmarks.csv": "id,x,y\n1,0,0\n1,1,1\n"}, r"landmarks.csv line 3, field 'id': landmark id 1 appears more"),
    ({"odom.csv": "t,v,w\n0,0,0\n"}, r"odom.csv: unknown file in the log"),
    ({"odometry.csv": None}, r"the log has no odometry.csv"),
    ({"odometry.csv": "t,v,w\n"}, r"odometry.csv: no odometry rows"),
])
def test_bad_csv_logs_name_the_row_and_field(tmp_path, files, message):
    folder = write_csv_log(tmp_path / "log", **files)
    with pytest.raises(LogError, match=message):
        read_log(folder)


def test_bad_npz_logs_name_the_array(tmp_path):
    good = {"odometry.t": np.array([0.0, 0.1]), "odometry.v": np.zeros(2), "odometry.w": np.zeros(2)}
    cases = [({"odometry.speed": np.zeros(2)}, "unknown column 'speed' of table 'odometry'"),
             ({"odometry_t": np.zeros(2)}, "unknown array 'odometry_t'"),
             ({"measurements.t": np.zeros(1), "measurements.range": np.ones(1)}, "lacks the column.s. bearing"),
             ({"odometry.w": np.array([0.0, np.nan])}, r"odometry row 1, field 'w': nan is not a finite"),
             ({"odometry.t": np.array([0.1, 0.0])}, r"odometry row 1, field 't': timestamp 0.0 goes backwards"),
             ({"odometry.v": np.zeros(3)}, "differ in length")]
    for extra, message in cases:
        path = tmp_path / "bad.npz"
        np.savez(path, **{**good, **extra})
        with pytest.raises(LogError, match=message):
            read_log(path)
    np.savez(tmp_path / "ok.npz", **good)
    assert read_log(tmp_path / "ok.npz").odometry.shape == (2, 3)
    shutil.copy(tmp_path / "ok.npz", tmp_path / "ok.txt")
    with pytest.raises(LogError, match="a folder of CSV files or an .npz"):
        read_log(tmp_path / "ok.txt")


def test_a_log_built_in_python_is_validated_too():
    with pytest.raises(LogError, match=r"odometry row 2, field 't': timestamp 0.05 goes backwards"):
        RobotLog(np.array([[0.0, 0, 0], [0.1, 0, 0], [0.05, 0, 0]]))
    with pytest.raises(LogError, match=r"measurements row 0, field 'bearing': nan"):
        RobotLog(np.array([[0.0, 0, 0]]), np.array([[0.0, 0.5, np.nan]]))
    with pytest.raises(LogError, match=r"must have shape \(n, 3\)"):
        RobotLog(np.zeros((2, 4)))


# ---------------------------------------------------------------- metrics, trace, start covariance
def test_position_metrics_are_the_rmse_and_the_thesis_mean(world_run):
    frames, landmarks = world_run
    run = run_log(log_from_frames(frames[:80], landmarks), noise="calibrated")
    m = run.metrics
    d = run.truth_poses[:, :2] - run.estimated_at_truth[:, :2]
    assert m["position_rmse"] == pytest.approx(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)), rel=1e-12)
    assert m["position_error_thesis"] == pytest.approx(np.mean(np.hypot(d[:, 0], d[:, 1]) / np.sqrt(2)), rel=1e-12)
    assert m["rmse_position"] == m["position_error_thesis"]  # the former name
    # a mean of per-row errors is below the RMSE (Jensen) unless the error is constant
    assert m["position_error_thesis"] * np.sqrt(2) < m["position_rmse"]
    assert m["orientation_error_mean"] <= m["orientation_rmse"] and m["match_radius"] is None


@pytest.mark.parametrize("ids", [True, False])
def test_trace_written_from_a_log_keeps_the_truth(world_run, tmp_path, ids):
    frames, landmarks = world_run
    log = log_from_frames(frames[:80], landmarks, seed=2)
    if not ids:
        log = RobotLog(log.odometry, log.measurements, None, np.empty((0, 3)), log.truth, log.landmarks)
    run = run_log(log, noise="calibrated")
    run.save_trace(tmp_path / "trace.npz")
    tr = load_trace(tmp_path / "trace.npz")
    covered = (tr["t"] >= log.truth[0, 0]) & (tr["t"] <= log.truth[-1, 0])
    assert covered.sum() > 0.9 * covered.size
    assert np.isfinite(tr["x_true"][covered]).all() and np.isnan(tr["x_true"][~covered]).all()
    # at a truth stamp the recorded truth is that row
    rows = np.searchsorted(log.truth[:, 0], tr["t"])
    exact = (rows < len(log.truth)) & (log.truth[np.minimum(rows, len(log.truth) - 1), 0] == tr["t"])
    assert exact.sum() > 10
    np.testing.assert_allclose(tr["x_true"][exact, :2], log.truth[rows[exact], 1:3], atol=1e-12)
    # every slot's true landmark is the one it was matched to
    ok = run.matches >= 0
    assert ok.sum() == run.ekf.n_landmarks >= 3
    np.testing.assert_array_equal(tr["landmarks_true"][:run.ekf.n_landmarks][ok], log.landmarks[run.matches[ok], 1:])
    assert np.abs(tr["landmarks_true"][:run.ekf.n_landmarks] - run.ekf.landmarks).max() < 0.1


def test_cli_filter_p0_association_and_match_radius(world_run, tmp_path, capsys):
    frames, landmarks = world_run
    log = log_from_frames(frames[:60], landmarks, seed=3)
    log = RobotLog(log.odometry, log.measurements, None, np.empty((0, 3)), log.truth, log.landmarks)
    write_log(log, tmp_path / "log.npz")
    base = ["filter", str(tmp_path / "log.npz"), "--noise", "calibrated"]
    assert main(base + ["--p0", "0.05,0.05,0.02", "--association", "jcbb", "--trace", str(tmp_path / "t.npz"),
                        "--json", str(tmp_path / "o.json")]) == 0
    text = capsys.readouterr().out
    assert "true landmarks matched within 0.5 m" in text
    tr = load_trace(tmp_path / "t.npz")
    np.testing.assert_allclose(tr["P0"][:3, :3], np.diag([0.05 ** 2, 0.05 ** 2, 0.02 ** 2]))
    np.testing.assert_array_equal(replay(tr)["x_est"], tr["x_est"])  # a JCBB run replays exactly
    assert main(base + ["--gate", "9.21", "--new-landmark", "30", "--odometry-scale", "0.9,1.1",
                        "--trace", str(tmp_path / "t2.npz")]) == 0
    tr = load_trace(tmp_path / "t2.npz")
    assert (float(tr["association_threshold"]), float(tr["new_landmark_threshold"])) == (9.21, 30.0)
    np.testing.assert_array_equal(tr["odometry_scale"], [0.9, 1.1])
    capsys.readouterr()
    payload = json.loads((tmp_path / "o.json").read_text())
    assert payload["p0_sigma"] == [0.05, 0.05, 0.02] and payload["options"]["association"] == "jcbb"
    matched = payload["metrics"]["matched"]
    assert matched >= 3
    assert main(base + ["--match-radius", "1e-6"]) == 0
    text = capsys.readouterr().out
    assert "landmark RMSE n/a over 0 of" in text and "matched within 1e-06 m" in text
    assert main(base + ["--match-radius", "0"]) == 2
    assert "match_radius must be > 0" in capsys.readouterr().err


# ---------------------------------------------------------------- bad inputs, one line each
def test_empty_npz_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(LogError, match=r"empty.npz: empty file \(0 bytes\)"):
        read_log(tmp_path / "empty.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(LogError, match=r"junk.npz: not a readable .npz file"):
        read_log(tmp_path / "junk.npz")
    assert main(["filter", str(tmp_path / "empty.npz"), "--noise", "calibrated"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "empty.npz: empty file" in err


def test_header_only_odometry_names_the_odometry_file(tmp_path):
    folder = write_csv_log(tmp_path / "log", **{"odometry.csv": "t,v,w\n", "landmarks.csv": "id,x,y\n3,1,1\n"})
    with pytest.raises(LogError, match=r"odometry.csv: no odometry rows") as info:
        read_log(folder)
    assert "landmarks.csv" not in str(info.value)


def test_measurement_ids_missing_from_landmarks_are_named(tmp_path):
    folder = write_csv_log(tmp_path / "log", **{
        "measurements.csv": "t,range,bearing,id\n0.01,0.5,0.2,3\n0.01,0.4,-0.5,7\n0.02,0.5,0.19,9\n",
        "landmarks.csv": "id,x,y\n3,1,1\n"})
    with pytest.raises(LogError, match=r"measurements.csv line 3, field 'id': landmark id\(s\) \[7, 9\] of 2 "
                                       r"measurement\(s\) are not in .*landmarks.csv"):
        read_log(folder)
    with pytest.raises(LogError, match=r"landmark id\(s\) \[5\]"):
        RobotLog(np.array([[0.0, 0, 0]]), np.array([[0.0, 0.5, 0.1]]), np.array([5]), landmarks=np.array([[3, 1, 1]]))


@pytest.mark.parametrize("separator, word", [(" ", "whitespace"), ("\t", "whitespace"), (";", "semicolons")])
def test_whitespace_separated_csv_gets_a_separator_hint(tmp_path, separator, word):
    text = separator.join(["t", "v", "w"]) + "\n" + separator.join(["0.0", "0.1", "0.0"]) + "\n"
    folder = write_csv_log(tmp_path / "log", **{"odometry.csv": text})
    with pytest.raises(LogError, match=rf"odometry.csv line 1: .* looks separated by {word}; .* comma-separated"):
        read_log(folder)
