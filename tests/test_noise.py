"""Noise profiles: the odometry calibration field, its validation, and who carries one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trajslam_bench.noise import (MEASURED_ODOMETRY_SCALE, NoiseProfile, calibrated_profile, get_profile,
                                  profile_names)


def test_only_the_calibrated_profile_corrects_the_odometry():
    for name in profile_names():
        expected = MEASURED_ODOMETRY_SCALE if name == "calibrated" else (1.0, 1.0)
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
