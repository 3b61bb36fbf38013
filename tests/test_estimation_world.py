"""The filter on the real MuJoCo world stream (``trajslam_bench.world.World``)."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM, TraceRecorder, replay
from trajslam_bench.metrics import trace_metrics

world_mod = pytest.importorskip("trajslam_bench.world")


def run_world(known_correspondence: bool, ticks: int = 200):
    world = world_mod.World("landmarks-15")  # thesis noise in the simulator
    frame = world.reset(seed=12)
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", dt=world.dt, known_correspondence=known_correspondence)
    rec = TraceRecorder(ekf, world.arena.landmarks)
    rec.step_frame(frame)
    for t in range(ticks):
        frame = world.step((0.2, 0.4 * np.sin(0.02 * t)))
        rec.step_frame(frame)
        if frame.collided:
            break
    return ekf, rec


@pytest.mark.parametrize("known", [False, True])
def test_world_stream_maps_each_seen_landmark_once_and_accurately(known):
    """Seed 12, landmarks-15, thesis simulated noise, calibrated filter, a gentle S-curve."""
    ekf, rec = run_world(known)
    assert ekf.n_landmarks >= 5
    assert len(set(ekf.slot_ids)) == ekf.n_landmarks  # no duplicate, every slot matched
    m = trace_metrics(rec.to_arrays())
    assert m["rmse_landmarks"] < 0.1 and m["rmse_position"] < 0.1 and m["rmse_orientation"] < 0.1


def test_world_trace_replays():
    _, rec = run_world(False, ticks=120)
    tr = rec.to_arrays()
    np.testing.assert_array_equal(replay(tr)["x_est"], tr["x_est"])
