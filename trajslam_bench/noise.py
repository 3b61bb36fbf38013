"""Noise profiles: the variances of the simulated sensors and of the filter's models.

A profile holds two sets of the same quantities: what the *simulator* injects into the
odometry and the landmark observations, and what the *filter* assumes (Q, R, and the
initial landmark / state noise Cx). The ``thesis`` profile uses thesis Table 5.2 for both;
``thesis-0.6`` and ``thesis-0.8`` scale every variance as in thesis Appendix A.6.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["NoiseProfile", "get_profile", "register_profile", "profile_names"]


@dataclass(frozen=True)
class NoiseProfile:
    """Variances (not standard deviations) of one noise configuration.

    Attributes:
        name: registry name.
        sim_q: simulated odometry noise variances ``(sigma_v^2, sigma_w^2)``, added to the
            wheel-encoder velocities every control tick.
        sim_r: simulated landmark noise variances ``(sigma_range^2, sigma_bearing^2)``.
        q: filter process-noise variances on ``(v, w)``.
        r: filter measurement-noise variances on ``(range, bearing)``.
        cx: filter state-noise variances ``(x, y, theta)`` (thesis ``Cx``).
    """

    name: str
    sim_q: tuple[float, float]
    sim_r: tuple[float, float]
    q: tuple[float, float]
    r: tuple[float, float]
    cx: tuple[float, float, float]
    description: str = ""

    def __post_init__(self) -> None:
        for key in ("sim_q", "sim_r", "q", "r", "cx"):
            values = np.asarray(getattr(self, key), dtype=float)
            if not np.all(np.isfinite(values)) or np.any(values < 0):
                raise ValueError(f"noise profile {self.name!r}: {key} must be finite and >= 0, got {values}")

    @property
    def Q(self) -> np.ndarray:
        """Filter process noise as a 2x2 matrix."""
        return np.diag(self.q).astype(float)

    @property
    def R(self) -> np.ndarray:
        """Filter measurement noise as a 2x2 matrix."""
        return np.diag(self.r).astype(float)

    @property
    def Cx(self) -> np.ndarray:
        """Filter state noise as a 3x3 matrix."""
        return np.diag(self.cx).astype(float)

    def scaled(self, factor: float, name: str) -> "NoiseProfile":
        """Every variance (simulated and assumed) multiplied by ``factor``."""
        s = lambda v: tuple(float(factor) * np.asarray(v, dtype=float))  # noqa: E731
        return replace(self, name=name, sim_q=s(self.sim_q), sim_r=s(self.sim_r), q=s(self.q),
                       r=s(self.r), cx=s(self.cx))


_THESIS = NoiseProfile(
    name="thesis",
    sim_q=(0.01, 0.0017),
    sim_r=(0.002, 0.00017),
    q=(0.01, 0.0017),
    r=(0.002, 0.00017),
    cx=(0.25, 0.25, 0.27),
    description="thesis Table 5.2 for the simulated sensors and the filter alike",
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


def calibrated_profile(base: str | NoiseProfile = "thesis", *, q=None, name: str | None = None,
                       cx_floor: float = 1e-6) -> NoiseProfile:
    """A profile whose filter noise matches what the simulator injects.

    The filter's ``q`` and ``r`` are set to ``base``'s ``sim_q`` and ``sim_r`` (or ``q``, e.g.
    an estimate from a log of true against odometry motion), and its additive state noise
    ``cx`` to a small floor: the simulator adds no noise to the pose itself, and the floor only
    keeps the pose covariance positive definite (and absorbs the unicycle model's
    discretisation error).
    """
    base = get_profile(base)
    q = base.sim_q if q is None else tuple(float(v) for v in q)
    return replace(base, name=name or f"{base.name}-calibrated", q=tuple(q), r=tuple(base.sim_r),
                   cx=(float(cx_floor),) * 3,
                   description=f"filter noise = simulated noise of {base.name!r}, state noise floor {cx_floor}")


__all__.append("calibrated_profile")

#: Odometry noise of the MuJoCo base under the ``thesis`` profile, measured with
#: ``estimation.estimate_control_noise`` (true motion against odometry) over landmarks-30
#: seeds 1..6: (0.0101, 0.0030) driving straight to sensing locations, (0.0100, 0.0063)
#: on random Bezier loops. The wheels' slip on turns adds to the injected sigma_w^2 = 0.0017;
#: the filter assumes a value between the two.
MEASURED_THESIS_Q = (0.0101, 0.004)

register_profile(calibrated_profile("thesis", q=MEASURED_THESIS_Q, name="calibrated"))
