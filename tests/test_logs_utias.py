"""The UTIAS MRCLAM reader on a tiny dataset folder written here, and the map scoring."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.logs import LogError, read_log, run_log
from trajslam_bench.logs.scoring import map_scores, rigid_fit
from trajslam_bench.logs.utias import main, read_utias

HEADER = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# Format: ...\n"
T0 = 1248446188.0
LANDMARKS = {6: (2.0, 0.0), 7: (2.0, 1.0), 8: (0.0, 2.0)}
BARCODES = {1: 5, 2: 14, 6: 63, 7: 81, 8: 7}  # subject -> barcode (robots 1, 2; landmarks 6-8)


def write(path, rows):
    path.write_text(HEADER + "".join(" \t ".join(f"{v:.6f}" if isinstance(v, float) else str(v) for v in r) + " \n"
                                     for r in rows))


def pose_at(t):
    """The robot drives along x at 0.1 m/s from (0, 0, 0)."""
    return np.array([0.1 * t, 0.0, 0.0])


def sight(t, subject):
    p = pose_at(t)
    dx, dy = LANDMARKS[subject][0] - p[0], LANDMARKS[subject][1] - p[1]
    return np.hypot(dx, dy), np.arctan2(dy, dx) - p[2]


@pytest.fixture
def dataset(tmp_path):
    folder = tmp_path / "MRCLAM_Dataset0"
    folder.mkdir()
    write(folder / "Barcodes.dat", list(BARCODES.items()))
    write(folder / "Landmark_Groundtruth.dat", [(s, x, y, 1e-4, 1e-4) for s, (x, y) in LANDMARKS.items()])
    ts = np.arange(0.0, 10.0, 0.05)
    write(folder / "Robot1_Odometry.dat", [(T0 + t, 0.1, 0.0) for t in ts])
    # the truth starts a little before the odometry, as in the datasets
    write(folder / "Robot1_Groundtruth.dat", [(T0 + t, *pose_at(t)) for t in np.arange(-0.03, 10.0, 0.02)])
    rows = []
    for t in np.arange(0.5, 9.5, 0.5):
        for subject in (6, 7):  # two landmarks in one stamp
            rows.append((T0 + t, BARCODES[subject], *sight(t, subject)))
    rows.append((T0 + 1.0, BARCODES[2], 1.5, 0.3))  # robot 2: not a landmark
    rows.append((T0 + 1.2, 99, 1.5, 0.3))  # a barcode of no subject
    rows.append((T0 - 0.5, BARCODES[8], 2.0, 1.5))  # before the first odometry
    rows.append((T0 + 9.7, BARCODES[8], *sight(9.7, 8)))  # outside a 9 s window
    rows.sort()
    write(folder / "Robot1_Measurement.dat", rows)
    return folder


def test_read_utias_maps_barcodes_to_landmarks_and_drops_the_rest(dataset):
    conv = read_utias(dataset, robot=1)
    log = conv.log
    assert conv.robot_sightings == 1 and conv.unknown_barcodes == {99: 1} and conv.outside_window == 1
    assert log.odometry[0, 0] == 0.0 and log.odometry.shape == (200, 3)
    assert set(log.ids.tolist()) == {6, 7, 8} and len(log.measurements) == 2 * 18 + 1
    assert log.landmarks[:, 0].tolist() == [6, 7, 8]
    assert log.truth[0, 0] < 0.0 <= log.truth[1, 0]  # one row before the first odometry
    t, r, b = log.measurements[0]
    assert t == pytest.approx(0.5, abs=1e-6) and (r, b) == pytest.approx(sight(0.5, 6), abs=1e-6)
    short = read_utias(dataset, robot=1, duration=9.0, ids=False).log
    assert not short.has_ids and short.odometry[-1, 0] <= 9.0 and len(short.measurements) == 2 * 18
    assert read_utias(dataset, robot=1, duration=9.0).outside_window == 2


def test_converted_log_runs_and_scores(dataset, tmp_path):
    assert main([str(dataset), str(tmp_path / "log.npz"), "--no-ids"]) == 0
    log = read_log(tmp_path / "log.npz")
    run = run_log(log, Q_density=np.diag([1e-4, 1e-4]), R=np.diag([1e-4, 1e-5]), association="exclusive")
    assert run.ekf.n_landmarks == 3 and run.metrics["matched"] == 3 and run.metrics["rmse_landmarks"] < 0.02
    assert run.metrics["position_rmse"] < 0.02
    scores = map_scores(run.ekf.landmarks, log.landmarks[:, 1:])
    assert (scores.owned, scores.duplicates, scores.unmatched) == (3, 0, 0) and scores.rmse < 0.02


def test_missing_utias_file_is_named(dataset, capsys):
    (dataset / "Barcodes.dat").unlink()
    with pytest.raises(LogError, match="Barcodes.dat: missing"):
        read_utias(dataset)
    assert main([str(dataset), str(dataset / "out")]) == 2
    assert "Barcodes.dat: missing" in capsys.readouterr().err


def test_map_scores_undo_a_rigid_motion_and_count_duplicates():
    rng = np.random.default_rng(0)
    true = rng.uniform(-4, 4, (10, 2))
    angle, shift = 0.3, np.array([0.8, -0.5])
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    noise = rng.normal(0, 0.02, true.shape)
    # the estimated map is the true one turned by -0.3 rad and shifted, a duplicate of
    # landmark 2 and a slot far from everything added
    est = (true + noise - shift) @ rot
    est = np.vstack([est, est[2] + [0.1, 0.0], [[30.0, 30.0]]])
    fit_rot, fit_shift = rigid_fit(est[:10], true)
    np.testing.assert_allclose(fit_rot, rot, atol=0.02)
    s = map_scores(est, true, radius=0.3)
    assert (s.owned, s.duplicates, s.unmatched, s.slots_within) == (10, 1, 1, 11)
    assert s.rotation == pytest.approx(angle, abs=0.02) and s.rmse == pytest.approx(np.sqrt(np.mean(
        np.sum(noise ** 2, axis=1))), rel=0.3)
    assert sorted(s.not_owning.tolist()) == [10, 11] or sorted(s.not_owning.tolist()) == [2, 11]
