"""Noise profiles: the odometry calibration field, its validation, and who carries one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trajslam_bench.noise import (MEASURED_ODOMETRY_SCALE, NoiseProfile, calibrated_profile, get_profile,
                                  profile_names)


def test_only_the_calibrated_profiles_correct_the_odometry():
    for name in profile_names():
        expected = MEASURED_ODOMETRY_SCALE if name.startswith("calibrated") else (1.0, 1.0)
        assert get_profile(name).odometry_scale == expected, name
    # the base over-reads its turn rate: the calibration shrinks w and leaves v alone
    assert MEASURED_ODOMETRY_SCALE[0] == 1.0 and 0.95 < MEASURED_ODOMETRY_SCALE[1] < 1.0


def test_calibrated_profile_and_scaling_carry_the_calibration():
    prof = calibrated_profile("thesis-0.6", odometry_scale=(1.0, 0.98), name="x")
    assert prof.odometry_scale == (1.0, 0.98) and "odometry scaled" in prof.description
    assert calibrated_profile("thesis").odometry_scale == (1.0, 1.0)
    # scaling the variances does not touch the (dimensionless) calibration
    assert prof.scaled(0.5, "y").odometry_scale == (1.0, 0.98)


@pytest.mark.parametrize("bad", [(1.0, 0.0), (-1.0, 1.0), (1.0, np.inf), (1.0,), (1.0, 1.0, 1.0)])
def test_odometry_scale_is_validated(bad):
    with pytest.raises(ValueError, match="odometry_scale"):
        replace(get_profile("thesis"), odometry_scale=bad)
    with pytest.raises(ValueError, match="odometry_scale"):
        NoiseProfile("z", (0.01, 0.001), (0.001, 0.001), (0.01, 0.001), (0.001, 0.001), (0.0, 0.0, 0.0),
                     odometry_scale=bad)


# ---------------------------------------------------------------- the filter's noise value
def test_filter_noise_of_a_profile_is_the_filters_noise():
    """The profile's matrices at its own step, converted (same densities) at another."""
    from trajslam_bench.estimation import EKFSLAM

    prof = get_profile("calibrated")
    noise = prof.filter_noise()
    for name in ("Q", "R", "Cx"):
        np.testing.assert_array_equal(getattr(noise, name), getattr(prof, name))
    np.testing.assert_array_equal(noise.slip, prof.slip_matrix)
    np.testing.assert_array_equal(noise.odometry_scale, prof.odometry_scale)
    ekf = EKFSLAM(noise=prof, dt=0.02)
    fine = prof.filter_noise(0.02)
    for name in ("Q", "R", "Cx", "slip", "odometry_scale", "Q_density", "Cx_density"):
        np.testing.assert_array_equal(getattr(ekf, name), getattr(fine, name))
    np.testing.assert_allclose(fine.Q_density, noise.Q_density, rtol=1e-15)
    np.testing.assert_allclose(fine.Cx_density, noise.Cx_density, rtol=1e-15)
    np.testing.assert_allclose(noise.at_step(0.02).Q, fine.Q, rtol=1e-15)


def test_filter_noise_is_immutable_and_validated():
    import copy
    import pickle

    from trajslam_bench.noise import FilterNoise

    noise = FilterNoise.create(0.1, Q=np.diag([0.01, 0.002]), R=np.diag([0.002, 0.0002]))
    np.testing.assert_array_equal(noise.Cx, np.zeros((3, 3)))
    assert not noise.has_slip and not noise.has_scale
    for other in (noise, pickle.loads(pickle.dumps(noise)), copy.deepcopy(noise)):
        for name in ("Q", "R", "Cx", "slip", "odometry_scale", "Q_density", "Cx_density"):
            with pytest.raises(ValueError, match="read-only"):
                getattr(other, name)[0] = 1.0
    with pytest.raises(AttributeError):
        noise.Q = np.eye(2)  # type: ignore[misc]
    slipping = noise.replace(slip=[0, 0, 0, 0.01], Q_density=np.diag([0.002, 0.0004]))
    assert slipping.has_slip and slipping.R is noise.R  # untouched values are shared, not re-made
    np.testing.assert_allclose(slipping.Q, noise.Q * 2, rtol=1e-15)
    q, cx = slipping.step_noise(np.array([0.2, -0.5]), 0.05)
    np.testing.assert_allclose(q, 2 * (slipping.Q + np.diag([0.0, 0.005])), rtol=1e-15)
    # the noise of many predicts at once is each predict's, bit for bit
    u = np.random.default_rng(0).normal(0.0, 0.5, (50, 2))
    for model in (noise, slipping, slipping.replace(slip=[[0.001, 0.002], [0.003, 0.004]])):
        qs = model.step_noises(u)
        assert qs.shape == (50, 2, 2)
        for row, qk in zip(u, qs, strict=True):
            np.testing.assert_array_equal(qk, model.step_noise(row, model.dt)[0])
    for bad in ({"Q": -np.eye(2)}, {"Cx": np.ones((2, 2))}, {"slip": [-1, 0, 0, 0]}, {"odometry_scale": (1, 0)},
                {"dt": 0.2}):
        with pytest.raises(ValueError):
            noise.replace(**bad)
    with pytest.raises(ValueError, match="not both"):
        FilterNoise.create(0.1, Q=np.eye(2), Q_density=np.eye(2), R=np.eye(2))
    with pytest.raises(ValueError, match="must be given"):
        FilterNoise.create(0.1, Q=np.eye(2))
