"""Noise profiles: the variances of the simulated sensors and of the filter's models.

A profile holds two sets of the same quantities: what the *simulator* injects into the
odometry and the landmark observations, and what the *filter* assumes (Q, R, and the
additive state noise Cx). The ``thesis`` profile uses thesis Table 5.2 for both;
``thesis-0.6`` and ``thesis-0.8`` scale every variance as in thesis Appendix A.6.

Units: the odometry variances are those of the mean ``(v, w)`` over one step of
:attr:`NoiseProfile.dt` seconds ((m/s)^2, (rad/s)^2, m rad / s^2 for the covariance), the
observation variances m^2 and rad^2, the state noise m^2, m^2, rad^2 added per step of
``dt``; the odometry calibration :attr:`NoiseProfile.odometry_scale` is dimensionless
(identity in every profile but ``calibrated``). A filter running at another interval
converts the variances through their densities (see :class:`~trajslam_bench.estimation.EKFSLAM`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import cast

import numpy as np

__all__ = ["NoiseProfile", "get_profile", "register_profile", "profile_names", "THESIS", "CALIBRATED",
           "DEFAULT_NOISE", "DEFAULT_FILTER_NOISE", "CONSISTENCY_PROFILES"]

THESIS = "thesis"
"""The profile of thesis Table 5.2."""
CALIBRATED = "calibrated"
"""The thesis's simulated noise with the filter's models measured on the MuJoCo base."""
DEFAULT_NOISE = THESIS
"""The noise profile of the simulated sensors unless an episode names another."""
DEFAULT_FILTER_NOISE = CALIBRATED
"""The noise profile the filter assumes unless an episode names another (it matches the simulated noise)."""
CONSISTENCY_PROFILES = (THESIS, "thesis-0.8", "thesis-0.6", CALIBRATED)
"""The filter profiles whose consistency (NEES, NIS) ``trajslam-bench consistency`` compares by default."""


@dataclass(frozen=True)
class NoiseProfile:
    """Variances (not standard deviations) of one noise configuration.

    Attributes:
        name: registry name.
        sim_q: simulated odometry noise variances ``(sigma_v^2, sigma_w^2)``, added to the
            wheel-encoder velocities every control tick.
        sim_r: simulated landmark noise variances ``(sigma_range^2, sigma_bearing^2)``.
        q: filter process-noise variances on ``(v, w)``, per step of ``dt``.
        r: filter measurement-noise variances on ``(range, bearing)``.
        cx: filter state-noise variances ``(x, y, theta)`` (thesis ``Cx``), per step of ``dt``.
        description: one line for listings.
        q_cov: filter covariance of the ``v`` and ``w`` noise, per step of ``dt``.
        slip: filter odometry noise that grows with the motion (wheel slip), the
            coefficients ``(a_vv, a_vw, a_wv, a_ww)`` of ``var v += a_vv |v| + a_vw |w|`` and
            ``var w += a_wv |v| + a_ww |w|`` (variance per metre and per radian travelled,
            the odometry error model of Chong and Kleeman 1997), per step of ``dt``.
        dt: the step (s) the per-step variances refer to: the world's control tick.
        motion: the unicycle integration the filter assumes (``"euler"``, ``"midpoint"``,
            ``"arc"``; see :data:`trajslam_bench.estimation.models.MOTION_MODELS`).
        odometry_scale: the filter's calibration of the odometry, ``(s_v, s_w)``
            (dimensionless): it predicts with ``(s_v v, s_w w)``, the true speed per unit of
            reported speed, instead of the reported ``(v, w)``. A base whose odometry
            over-reads its turn rate (its wheels slip on turns: it turns as if they stood
            farther apart than they do) has ``s_w < 1``; for a differential drive ``s_w`` is
            the effective-track correction ``b / b_eff``. ``q``, ``q_cov`` and ``slip`` are
            the noise of the corrected odometry. ``(1, 1)``: the odometry is taken as it is.
    """

    name: str
    sim_q: tuple[float, float]
    sim_r: tuple[float, float]
    q: tuple[float, float]
    r: tuple[float, float]
    cx: tuple[float, float, float]
    description: str = ""
    q_cov: float = 0.0
    slip: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    dt: float = 0.1
    motion: str = "euler"
    odometry_scale: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        for key in ("sim_q", "sim_r", "q", "r", "cx", "slip"):
            values = np.asarray(getattr(self, key), dtype=float)
            if not np.all(np.isfinite(values)) or np.any(values < 0):
                raise ValueError(f"noise profile {self.name!r}: {key} must be finite and >= 0, got {values}")
        if not (np.isfinite(self.q_cov) and self.q_cov ** 2 <= self.q[0] * self.q[1]):
            raise ValueError(f"noise profile {self.name!r}: q_cov must satisfy q_cov^2 <= q_v q_w, got {self.q_cov}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"noise profile {self.name!r}: dt must be finite and > 0, got {self.dt}")
        if self.motion not in ("euler", "midpoint", "arc"):
            raise ValueError(f"noise profile {self.name!r}: motion must be 'euler', 'midpoint' or 'arc', "
                             f"got {self.motion!r}")
        scale = np.asarray(self.odometry_scale, dtype=float)
        if scale.shape != (2,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise ValueError(f"noise profile {self.name!r}: odometry_scale must be two finite numbers > 0, "
                             f"got {self.odometry_scale!r}")

    @property
    def Q(self) -> np.ndarray:
        """Filter process noise as a 2x2 matrix (per step of :attr:`dt`)."""
        return np.array([[self.q[0], self.q_cov], [self.q_cov, self.q[1]]], dtype=float)

    @property
    def slip_matrix(self) -> np.ndarray:
        """:attr:`slip` as the 2x2 matrix ``A`` of ``diag(Q) += A @ (|v|, |w|)``."""
        return np.asarray(self.slip, dtype=float).reshape(2, 2)

    @property
    def R(self) -> np.ndarray:
        """Filter measurement noise as a 2x2 matrix."""
        return np.diag(self.r).astype(float)

    @property
    def Cx(self) -> np.ndarray:
        """Filter state noise as a 3x3 matrix (per step of :attr:`dt`)."""
        return np.diag(self.cx).astype(float)

    def scaled(self, factor: float, name: str) -> NoiseProfile:
        """Every variance (simulated and assumed) multiplied by ``factor``."""
        s = lambda v: tuple(float(factor) * np.asarray(v, dtype=float))  # noqa: E731
        return replace(self, name=name, sim_q=s(self.sim_q), sim_r=s(self.sim_r), q=s(self.q),
                       r=s(self.r), cx=s(self.cx), q_cov=float(factor) * self.q_cov, slip=s(self.slip))


_THESIS = NoiseProfile(
    name=THESIS,
    sim_q=(0.01, 0.0017),
    sim_r=(0.002, 0.00017),
    q=(0.01, 0.0017),
    r=(0.002, 0.00017),
    cx=(0.25, 0.25, 0.27),
    description="thesis Table 5.2 for the simulated sensors and the filter alike, Euler motion (eq. 2.15)",
)

_PROFILES: dict[str, NoiseProfile] = {}


def register_profile(profile: NoiseProfile, *, overwrite: bool = False) -> NoiseProfile:
    """Add a profile to the registry so it can be loaded by name."""
    if profile.name in _PROFILES and not overwrite:
        raise ValueError(f"noise profile {profile.name!r} is already registered")
    _PROFILES[profile.name] = profile
    return profile


def get_profile(name: str | NoiseProfile) -> NoiseProfile:
    """Look a profile up by name (a :class:`NoiseProfile` passes through)."""
    if isinstance(name, NoiseProfile):
        return name
    try:
        return _PROFILES[name]
    except KeyError:
        raise KeyError(f"unknown noise profile {name!r}; known: {', '.join(sorted(_PROFILES))}") from None


def profile_names() -> list[str]:
    """Names of the registered profiles."""
    return sorted(_PROFILES)


register_profile(_THESIS)
register_profile(_THESIS.scaled(0.6, "thesis-0.6"))
register_profile(_THESIS.scaled(0.8, "thesis-0.8"))
register_profile(NoiseProfile(name="noiseless", sim_q=(0.0, 0.0), sim_r=(0.0, 0.0), q=(1e-6, 1e-6),
                              r=(1e-6, 1e-6), cx=(0.25, 0.25, 0.27),
                              description="no simulated noise; tiny filter noise (for tests)"))


def calibrated_profile(base: str | NoiseProfile = THESIS, *, q=None, slip=None, q_cov: float = 0.0,
                       odometry_scale=(1.0, 1.0), motion: str = "euler", name: str | None = None,
                       cx_floor: float = 1e-6) -> NoiseProfile:
    """A profile whose filter noise matches what the simulator injects.

    The filter's ``q`` and ``r`` are set to ``base``'s ``sim_q`` and ``sim_r`` (or ``q``, e.g.
    an estimate from a log of true against odometry motion, with ``slip`` and ``q_cov``), its
    odometry calibration to ``odometry_scale`` (see :class:`NoiseProfile`; ``q`` and ``slip``
    are then the noise of the corrected odometry), its additive state noise ``cx`` to a small
    floor (the simulator adds no noise to the pose itself; the floor keeps the pose covariance
    positive definite), and its motion model to ``motion`` (by default the thesis's Euler step).
    """
    base = get_profile(base)
    q = base.sim_q if q is None else tuple(float(v) for v in q)
    slip = (0.0, 0.0, 0.0, 0.0) if slip is None else tuple(float(v) for v in np.asarray(slip, float).reshape(4))
    scale = cast("tuple[float, float]", tuple(float(v) for v in np.asarray(odometry_scale, float).reshape(2)))
    corrected = "" if scale == (1.0, 1.0) else f", odometry scaled by {scale}"
    r = cast("tuple[float, float]", tuple(base.sim_r))
    return replace(base, name=name or f"{base.name}-calibrated", q=tuple(q), r=r,
                   cx=(float(cx_floor),) * 3, q_cov=float(q_cov), slip=slip, motion=motion, odometry_scale=scale,
                   description=f"filter noise = simulated noise of {base.name!r} plus the measured wheel slip"
                               f"{corrected}, {motion} motion, state noise floor {cx_floor}")


__all__.append("calibrated_profile")

#: Odometry calibration of the MuJoCo base, ``(s_v, s_w)`` (the ``calibrated`` profile's
#: ``odometry_scale``): the odometry over-reads the turn rate by 2.2 % (the wheels slip on
#: turns: the base turns as if they stood 2.2 % farther apart than they do), so the filter takes
#: ``0.9789 w`` for the reported ``w``. Measured with ``estimation.fit_odometry_scale`` (slope
#: of the reported on the true velocity, true motion against odometry) over landmarks-30
#: seeds 1..6 with frontier sensing locations, shortest-path and random Bezier trajectories
#: (3335 ticks, driven by the filter before this correction;
#: ``trajslam_bench.bench.consistency.calibrate_odometry_noise``): ``s_w = 0.9789 +- 0.0008``
#: (standard error over the 12 runs), the same within 1 % from 0.05 to 5 rad/s;
#: ``s_v = 0.994 +- 0.009``, not different from 1, so left at 1. Run again with the corrected
#: filter (other trajectories): ``s_w = 0.9784 +- 0.0006``, ``s_v = 0.997``.
MEASURED_ODOMETRY_SCALE = (1.0, 0.9789)
#: Odometry noise of the MuJoCo base under the ``thesis`` profile after that correction, per
#: 0.1 s tick, measured with ``estimation.fit_odometry_noise`` on the same runs (the w
#: residuals do not depend on the motion model, the v residuals of the Euler and exact-arc
#: inversions agree to 1 %): ``var e_v`` 0.0093 +- 0.0004 with no significant dependence on
#: speed or turn rate, so the injected 0.01 is kept; ``var e_w = 0.00253 + 0.00021 |w|``
#: (+- 0.00014 and 0.00011). Before the correction the scale error read as turn-rate noise,
#: ``0.00245 + 0.00119 |w|``. The v-w correlation is 0.01, left out. (The rerun with the
#: corrected filter: ``var e_v = 0.0091 + 0.0049 |v|``, 0.0100 at the usual 0.2 m/s, and
#: ``var e_w = 0.00264`` with no significant slip: the same noise within its errors.) On 20
#: landmarks-15 episodes of other non-test seeds (1..21 without 12, frontier + shortest-path,
#: 5393 ticks) the same fits give ``s_w = 0.9768 +- 0.0006`` and ``var e_w = 0.00226 + 0.00020 |w|``, and
#: ``var e_v`` 0.0099: the scale and the slip carry over, the base yaw noise is 10 % lower.
MEASURED_THESIS_Q = (0.01, 0.00253)
#: ``slip`` of the ``calibrated`` profile: variance of ``w`` per rad/s of turn rate (see above).
MEASURED_THESIS_SLIP = (0.0, 0.0, 0.0, 0.00021)

register_profile(calibrated_profile(THESIS, q=MEASURED_THESIS_Q, slip=MEASURED_THESIS_SLIP,
                                    odometry_scale=MEASURED_ODOMETRY_SCALE, name=CALIBRATED))
