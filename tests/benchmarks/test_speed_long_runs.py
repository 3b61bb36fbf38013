"""Speed of long filter runs (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_long_runs.py --benchmark-enable --benchmark-only``.

``EKF 10,000 ticks``: the 10,000-tick stream of ``tests/test_estimation_ekf.py`` (12 known
landmarks on a ring, a kinematic unicycle on a circle, calibrated filter with known
correspondences), per fast-path backend. Goal: under 15 s per run; the tests check that the
covariance stays symmetric positive definite over the same run.
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM, KinematicStream
from trajslam_bench.estimation.kernels import HAVE_NUMBA

TICKS = 10_000
BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not importable"))]


def ring_landmarks() -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, 13)[:-1]
    return np.stack([np.cos(a), 1.0 + np.sin(a)], axis=1) * 1.2


def run_filter(backend: str) -> EKFSLAM:
    stream = KinematicStream(ring_landmarks(), noise="thesis", seed=2)
    frame = stream.reset()
    ekf = EKFSLAM(frame.pose_true, noise="calibrated", known_correspondence=True, backend=backend)
    for _ in range(TICKS):
        ekf.step_frame(frame)
        frame = stream.step((0.3, 0.3))
    return ekf


@pytest.mark.parametrize("backend", BACKENDS)
def test_ekf_10000_ticks(benchmark, backend):
    benchmark.group = f"EKF-SLAM, {TICKS} ticks, 12 landmarks"
    ekf = benchmark.pedantic(run_filter, args=(backend,), rounds=3, iterations=1)
    benchmark.extra_info.update({"ticks": TICKS, "landmarks": 12, "backend": backend,
                                 "us_per_tick": round(1e6 * benchmark.stats.stats.median / TICKS, 1)
                                 if benchmark.stats else None})
    assert ekf.n_landmarks == 12
    np.linalg.cholesky(ekf.P)
