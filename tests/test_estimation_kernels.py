"""The numba backend against the numpy reference over a long Mahalanobis-associated stream.

30 landmarks on two rings around the 1 m circle the robot drives, simulated and filtered on
the ``calibrated`` profile, 2000 ticks (~4 observations a tick, every kind of association).
Both backends must make the same association at every observation and keep state and
covariance equal to 1e-12 (relative to their magnitudes) throughout. Distances and NIS are
compared more loosely where they are small: the innovation is then a difference of nearly
equal numbers, and numpy's vectorised ``arctan2`` differs from libm's (which the kernels use)
by an ulp now and then, so a 1e-16 bearing difference can be a 1e-11 relative one in ``d^2``.
"""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.estimation import EKFSLAM, KinematicStream, kernels
from trajslam_bench.estimation.synthetic import two_rings

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not importable")


@pytest.mark.slow
def test_numba_backend_equals_numpy_backend_over_2000_ticks():
    stream = KinematicStream(two_rings(), noise="calibrated", seed=0)
    frame = stream.reset()
    fast = EKFSLAM(frame.pose_true, noise="calibrated", backend="numba")
    ref = EKFSLAM(frame.pose_true, noise="calibrated", backend="numpy")
    kinds = {}
    for t in range(2000):
        a, b = fast.step_frame(frame), ref.step_frame(frame)
        assert [(x.kind, x.slot) for x in a.associations] == [(x.kind, x.slot) for x in b.associations], t
        for x, y in zip(a.associations, b.associations):
            kinds[x.kind] = kinds.get(x.kind, 0) + 1
            assert x.d2 == pytest.approx(y.d2, rel=1e-10, abs=1e-12)
            if x.kind == "update":
                assert x.nis == pytest.approx(y.nis, rel=1e-10, abs=1e-12)
                assert x.trace_K == pytest.approx(y.trace_K, rel=1e-10, abs=1e-12)
        assert a.trace_P == pytest.approx(b.trace_P, rel=1e-12)
        x_ref, P_ref = ref.state, ref.P
        assert np.max(np.abs(fast.state - x_ref)) <= 1e-12 * np.max(np.abs(x_ref))
        # each covariance entry against the scale of its row and column
        scale = np.sqrt(np.outer(np.diagonal(P_ref), np.diagonal(P_ref)))
        assert np.all(np.abs(fast.P - P_ref) <= 1e-12 * scale)
        if t % 250 == 0:
            assert np.array_equal(fast.P, fast.P.T)
        frame = stream.step((0.3, 0.3))
    # 30 landmarks; at 1e-4 per observation beyond the new-landmark threshold, ~9000
    # observations may make a duplicate or two (the same in both backends)
    assert fast.n_landmarks == ref.n_landmarks and 30 <= fast.n_landmarks <= 32
    assert kinds["update"] > 7000 and kinds["rejected"] > 100 and kinds["new"] == fast.n_landmarks
    np.testing.assert_array_equal(fast.slot_ids, ref.slot_ids)


def test_update_kernel_outputs_match_the_numpy_update():
    """Gain, innovation covariance and its inverse, innovation: same values as the numpy path,
    for a map inside a larger buffer (non-contiguous P) and for a full one."""
    rng = np.random.default_rng(7)
    for n_lm, capacity in ((6, 6), (6, 20)):
        n = 3 + 2 * n_lm
        A = rng.standard_normal((n, n)) / np.sqrt(n)
        P = 1e-3 * A @ A.T + 1e-5 * np.eye(n)
        x = np.concatenate([[0.1, -0.2, 0.4], rng.uniform(-2, 2, 2 * n_lm)])
        filters = {}
        for backend in ("numba", "numpy"):
            ekf = EKFSLAM(noise="calibrated", backend=backend, capacity=capacity)
            ekf.set_state(x, P)
            a = ekf.observe((1.0, 0.3), slot=2)
            filters[backend] = (ekf, a)
        (f, a), (g, b) = filters["numba"], filters["numpy"]
        assert f.P.flags.c_contiguous == (capacity == n_lm)
        for name in ("K", "S", "SI", "y"):
            np.testing.assert_allclose(getattr(f, name), getattr(g, name), rtol=1e-12, atol=1e-15, err_msg=name)
        assert a.trace_K == pytest.approx(b.trace_K, rel=1e-12)
        assert a.nis == pytest.approx(b.nis, rel=1e-12)
        np.testing.assert_allclose(f.state, g.state, rtol=1e-12)
        np.testing.assert_allclose(f.P, g.P, rtol=0, atol=1e-12 * np.abs(P).max())
        assert np.array_equal(f.P, f.P.T)


def test_kernels_are_compiled_at_import():
    """Every kernel has its signatures compiled before its first call, so no filter call pays
    for compilation."""
    for kernel in (kernels.mahalanobis_state, kernels.sparse_update):
        assert len(kernel.signatures) == 2  # C-contiguous and strided P
        assert not kernel._can_compile
    assert kernels.COMPILE_SECONDS > 0.0
