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

import math
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np

__all__ = ["NoiseProfile", "get_profile", "register_profile", "profile_names", "THESIS", "CALIBRATED",
           "CALIBRATED_INVARIANT", "DEFAULT_NOISE", "DEFAULT_FILTER_NOISE", "CONSISTENCY_PROFILES", "LINEARIZATIONS",
           "ASSOCIATIONS", "DEFAULT_ASSOCIATION"]

THESIS = "thesis"
"""The profile of thesis Table 5.2."""
CALIBRATED = "calibrated"
"""The thesis's simulated noise with the filter's models measured on the MuJoCo base."""
CALIBRATED_INVARIANT = "calibrated-invariant"
"""``calibrated`` in the invariant EKF's error coordinates (:mod:`trajslam_bench.estimation.invariant`):
Jacobians at the current estimate, no information gained along the unobservable directions."""
DEFAULT_NOISE = THESIS
"""The noise profile of the simulated sensors unless an episode names another."""
DEFAULT_FILTER_NOISE = CALIBRATED_INVARIANT
"""The noise profile the filter assumes unless an episode names another (it matches the simulated
noise; from track version 3 the invariant filter, the most consistent of the calibrated ones)."""
CONSISTENCY_PROFILES = (THESIS, CALIBRATED, CALIBRATED_INVARIANT)
"""The filter profiles whose consistency (NEES, NIS) ``trajslam-bench consistency`` compares by default."""
LINEARIZATIONS = ("standard", "fej", "invariant")
"""Where a filter evaluates its Jacobians (see :class:`~trajslam_bench.estimation.EKFSLAM`)."""
ASSOCIATIONS = ("nn", "exclusive", "jcbb")
"""How a filter pairs observations with its landmarks (see :class:`~trajslam_bench.estimation.EKFSLAM`)."""
DEFAULT_ASSOCIATION = "exclusive"
"""The rule of the benchmark's episodes (track version 3 on) and of ``trajslam-bench filter``: a tick's
observations in one gated one-to-one assignment (one scan cannot see a landmark twice).
:class:`~trajslam_bench.estimation.EKFSLAM` on its own keeps the thesis's ``"nn"``."""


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
        linearization: where the filter evaluates its Jacobians: ``"standard"`` (the current
            estimate) or ``"fej"`` (first estimates, which keeps it from gaining information
            along the unobservable directions; see :class:`~trajslam_bench.estimation.EKFSLAM`).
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
    linearization: str = "standard"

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
        if self.linearization not in LINEARIZATIONS:
            raise ValueError(f"noise profile {self.name!r}: linearization must be one of {LINEARIZATIONS}, "
                             f"got {self.linearization!r}")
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

    def filter_noise(self, dt: float | None = None) -> FilterNoise:
        """The filter's noise of this profile, per step of ``dt`` (default: :attr:`dt`)."""
        return FilterNoise.create(self.dt if dt is None else dt, profile=self)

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


for _p in (_THESIS, _THESIS.scaled(0.6, "thesis-0.6"), _THESIS.scaled(0.8, "thesis-0.8")):
    register_profile(_p)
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
#: ``odometry_scale``): the odometry over-reads the turn rate by 2.2 %, so the filter takes
#: ``0.9789 w`` for the reported ``w``; ``s_v`` is not different from 1. Fitted on the
#: calibration seeds (:func:`trajslam_bench.bench.consistency.calibrate_odometry_noise`; the
#: README's "How the calibrated profile was measured" gives the fits and their errors).
MEASURED_ODOMETRY_SCALE = (1.0, 0.9789)
#: Odometry noise of the base after that correction, per 0.1 s tick, from the same runs:
#: ``var e_v`` is the injected 0.01; ``var e_w = 0.00253 + 0.00021 |w|``.
MEASURED_THESIS_Q = (0.01, 0.00253)
#: ``slip`` of the ``calibrated`` profile: variance of ``w`` per rad/s of turn rate (see above).
MEASURED_THESIS_SLIP = (0.0, 0.0, 0.0, 0.00021)

register_profile(calibrated_profile(THESIS, q=MEASURED_THESIS_Q, slip=MEASURED_THESIS_SLIP,
                                    odometry_scale=MEASURED_ODOMETRY_SCALE, name=CALIBRATED))
CALIBRATED_FEJ = "calibrated-fej"
"""``calibrated`` with first-estimates Jacobians and the exact-arc motion: a filter that gains
no information along the unobservable directions, for comparing consistency (its trade-offs
are measured in the README's "Consistency")."""
register_profile(replace(get_profile(CALIBRATED), name=CALIBRATED_FEJ, motion="arc", linearization="fej",
                         description=get_profile(CALIBRATED).description + "; first-estimates Jacobians, "
                                     "exact-arc motion"))
__all__.append("CALIBRATED_FEJ")
register_profile(replace(get_profile(CALIBRATED), name=CALIBRATED_INVARIANT, linearization="invariant",
                         description=get_profile(CALIBRATED).description + "; invariant EKF error coordinates"))


# ---------------------------------------------------------------- the filter's noise model
def _noise_matrix(value, n: int, name: str) -> np.ndarray:
    """A validated, read-only ``n x n`` noise matrix (a length-``n`` vector is its diagonal).

    Pure-Python checks: a planner's simulated rollouts replace the odometry noise once per
    predict.
    """
    m = np.array(value, dtype=float)
    if m.ndim == 1 and m.shape[0] == n:
        m = np.diag(m)
    if m.shape != (n, n):
        raise ValueError(f"{name} must have shape {(n, n)} (or be its diagonal), got {m.shape}")
    rows = m.tolist()
    flat = [v for row in rows for v in row]
    if not all(math.isfinite(v) for v in flat):
        raise ValueError(f"{name} must be finite, got {rows}")
    if any(abs(rows[i][j] - rows[j][i]) > 1e-12 for i in range(n) for j in range(i)):
        raise ValueError(f"{name} must be symmetric, got {rows}")
    if n == 2:
        (a, b), (_, d) = rows
        psd = a >= 0.0 and d >= 0.0 and a * d - b * b >= -1e-24
    else:
        psd = bool(np.linalg.eigvalsh(m).min() >= -1e-12)
    if not psd:
        raise ValueError(f"{name} must be positive semi-definite, got {rows}")
    m = 0.5 * (m + m.T)
    m.setflags(write=False)
    return m


def _slip_matrix(value) -> np.ndarray:
    m = np.array(value, dtype=float)
    if m.shape == (4,):
        m = m.reshape(2, 2)
    if m.shape != (2, 2):
        raise ValueError(f"slip must be 2x2 (or 4 numbers a_vv, a_vw, a_wv, a_ww), got shape {m.shape}")
    if not (np.all(np.isfinite(m)) and np.all(m >= 0)):
        raise ValueError(f"slip coefficients must be finite and >= 0, got {m.tolist()}")
    m.setflags(write=False)
    return m


def _scale_vector(value) -> np.ndarray:
    try:
        m = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"odometry_scale must be two numbers (s_v, s_w), got {value!r}") from None
    if m.shape != (2,) or not (np.all(np.isfinite(m)) and np.all(m > 0)):
        raise ValueError(f"odometry_scale must be two finite numbers > 0 (s_v, s_w), got {m.tolist()}")
    m.setflags(write=False)
    return m


def _step(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a number of seconds, got {dt!r}") from None
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    return dt


#: the checks of :meth:`FilterNoise.replace`, by name: ``check(value, dt)``
_CHECKS = {"Q": lambda v, dt: _noise_matrix(v, 2, "Q"), "R": lambda v, dt: _noise_matrix(v, 2, "R"),
           "Cx": lambda v, dt: _noise_matrix(v, 3, "Cx"), "slip": lambda v, dt: _slip_matrix(v),
           "odometry_scale": lambda v, dt: _scale_vector(v),
           "Q_density": lambda v, dt: _noise_matrix(_noise_matrix(v, 2, "Q_density") / dt, 2, "Q"),
           "Cx_density": lambda v, dt: _noise_matrix(_noise_matrix(v, 3, "Cx_density") * dt, 3, "Cx")}

#: the field each name of :data:`_CHECKS` sets
_FIELD_OF = {name: name.replace("_density", "") for name in _CHECKS}


@dataclass(frozen=True, eq=False)
class FilterNoise:
    """The noise model of the filter, per step of ``dt``: one immutable, validated value.

    Build one with :meth:`create` (or :meth:`NoiseProfile.filter_noise`); the constructor
    takes the fields as they are, already validated. Every array is read-only, so changing
    one in place raises instead of doing nothing; :meth:`replace` gives a new value.

    Attributes:
        Q: odometry noise ``2x2`` on the corrected ``(v, w)``, per step of ``dt``: the
            covariance of the odometry's mean velocity over one step ((m/s)^2, (rad/s)^2).
        R: observation noise ``2x2`` on ``(range, bearing)`` (m^2, rad^2).
        Cx: additive pose noise ``3x3`` per step of ``dt`` (m^2, m^2, rad^2).
        slip: 2x2 ``A`` adding ``A @ (|v|, |w|)`` to the diagonal of ``Q`` (per step of ``dt``;
            see :attr:`NoiseProfile.slip`).
        odometry_scale: ``(s_v, s_w)``: a predict with odometry ``(v, w)`` moves by
            ``(s_v v, s_w w)``.
        dt: the step (s) the per-step values refer to.

    A prediction over an interval ``t`` uses ``Q dt / t`` and ``Cx t / dt`` (white noise:
    :attr:`Q_density` and :attr:`Cx_density` are the same noise per second).
    """

    Q: np.ndarray
    R: np.ndarray
    Cx: np.ndarray
    slip: np.ndarray
    odometry_scale: np.ndarray
    dt: float
    # plain-float copies for the per-predict slip noise (numpy's per-call overhead would
    # dominate 2x2 arithmetic)
    _q_entries: list[list[float]] = field(init=False, repr=False)
    _slip_entries: list[list[float]] = field(init=False, repr=False)
    has_slip: bool = field(init=False, repr=False)
    has_scale: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._derive(("Q", "slip", "odometry_scale"))

    def _derive(self, changed) -> None:
        """Recompute what is derived from the ``changed`` fields."""
        if "Q" in changed:
            object.__setattr__(self, "_q_entries", self.Q.tolist())
        if "slip" in changed:
            slip = self.slip.tolist()
            object.__setattr__(self, "_slip_entries", slip)
            object.__setattr__(self, "has_slip", any(v != 0.0 for row in slip for v in row))
        if "odometry_scale" in changed:
            object.__setattr__(self, "has_scale", any(v != 1.0 for v in self.odometry_scale.tolist()))

    def __setstate__(self, state: dict) -> None:
        # a copied or unpickled array is writable again; the value keeps its arrays read-only
        for key in ("Q", "R", "Cx", "slip", "odometry_scale"):
            state[key] = np.array(state[key], dtype=float)
            state[key].setflags(write=False)
        self.__dict__.update(state)

    @classmethod
    def create(cls, dt: float = 0.1, *, profile: NoiseProfile | str | None = None, Q=None, R=None, Cx=None,
               Q_density=None, Cx_density=None, slip=None, odometry_scale=None) -> FilterNoise:
        """Noise at step ``dt`` from a profile and explicit values, each of which overrides it.

        Without a profile ``Q`` (or ``Q_density``) and ``R`` are required, ``Cx`` and ``slip``
        default to zero and ``odometry_scale`` to ``(1, 1)``. A profile's per-step values
        refer to its own ``dt`` and are converted.

        Raises:
            ValueError: a missing, doubly given or invalid value.
            KeyError: an unknown profile name.
        """
        dt = _step(dt)
        prof = None if profile is None else get_profile(profile)
        if Q is not None and Q_density is not None:
            raise ValueError("give Q (per step of dt) or Q_density (per second), not both")
        if Cx is not None and Cx_density is not None:
            raise ValueError("give Cx (per step of dt) or Cx_density (per second), not both")
        if prof is None and ((Q is None and Q_density is None) or R is None):
            raise ValueError("without a noise profile (noise=...), Q (or Q_density) and R must be given; "
                             "Cx and slip then default to zero")
        # a profile's per-step values refer to its own step; the ratio is exactly 1.0 when the
        # steps agree, so the common case is bit-for-bit the profile's numbers
        to_step = 1.0 if prof is None else prof.dt / dt
        if Q_density is not None:
            q = _noise_matrix(_noise_matrix(Q_density, 2, "Q_density") / dt, 2, "Q")
        elif Q is not None:
            q = _noise_matrix(Q, 2, "Q")
        else:
            q = _noise_matrix(cast(NoiseProfile, prof).Q * to_step, 2, "Q")
        r = _noise_matrix(R if R is not None else cast(NoiseProfile, prof).R, 2, "R")
        if Cx_density is not None:
            cx = _noise_matrix(_noise_matrix(Cx_density, 3, "Cx_density") * dt, 3, "Cx")
        elif Cx is not None:
            cx = _noise_matrix(Cx, 3, "Cx")
        else:
            cx = _noise_matrix(np.zeros((3, 3)) if prof is None else prof.Cx / to_step, 3, "Cx")
        if slip is None:
            slip = np.zeros((2, 2)) if prof is None else prof.slip_matrix * to_step
        if odometry_scale is None:
            odometry_scale = (1.0, 1.0) if prof is None else prof.odometry_scale
        return cls(q, r, cx, _slip_matrix(slip), _scale_vector(odometry_scale), dt)

    @property
    def Q_density(self) -> np.ndarray:
        """:attr:`Q` per second, ``Q dt`` (read-only)."""
        m = self.Q * self.dt
        m.setflags(write=False)
        return m

    @property
    def Cx_density(self) -> np.ndarray:
        """:attr:`Cx` per second, ``Cx / dt`` (read-only)."""
        m = self.Cx / self.dt
        m.setflags(write=False)
        return m

    def replace(self, **values) -> FilterNoise:
        """A copy with some values replaced and validated: any field but ``dt`` (see
        :meth:`at_step`), or ``Q_density`` / ``Cx_density`` (per second, at this ``dt``).

        Raises:
            ValueError: an invalid value or an unknown name.
        """
        # a planner's rollouts replace Q once per simulated predict: the copy bypasses the
        # constructor, and only the replaced values are checked and their derivations redone
        state = self.__dict__.copy()
        for name, value in values.items():
            check = _CHECKS.get(name)
            if check is None:
                raise ValueError(f"unknown noise value {name!r}; known: {', '.join(_CHECKS)}")
            state[_FIELD_OF[name]] = check(value, self.dt)
        new = object.__new__(FilterNoise)
        object.__setattr__(new, "__dict__", state)
        new._derive([_FIELD_OF[name] for name in values])
        return new

    def at_step(self, dt: float) -> FilterNoise:
        """The same noise (the same densities) per step of another ``dt``."""
        dt = _step(dt)
        q_density, cx_density, slip_density = self.Q_density, self.Cx_density, self.slip * self.dt
        q = _noise_matrix(_noise_matrix(q_density, 2, "Q_density") / dt, 2, "Q")
        cx = _noise_matrix(_noise_matrix(cx_density, 3, "Cx_density") * dt, 3, "Cx")
        return FilterNoise(q, self.R, cx, _slip_matrix(slip_density / dt), self.odometry_scale, dt)

    def corrected(self, u: np.ndarray) -> np.ndarray:
        """The ``(v, w)`` a predict with odometry ``u`` moves by: ``u`` times :attr:`odometry_scale`."""
        return u * self.odometry_scale if self.has_scale else u

    def _slip_diagonal(self, v, w):
        """The diagonal of ``Q`` at the speeds ``|v|``, ``|w|`` (floats or arrays): the slip formula, once."""
        (a, b), (c, d) = self._slip_entries
        (q00, _), (_, q11) = self._q_entries
        return q00 + a * v + b * w, q11 + c * v + d * w

    def step_noise(self, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, Cx)`` of a predict with the corrected odometry ``u`` over ``dt`` seconds: the
        slip noise at ``u``, both scaled to the interval."""
        q, cx = self.Q, self.Cx
        if self.has_slip:
            v, w = u.tolist()
            d0, d1 = self._slip_diagonal(abs(v), abs(w))
            q = np.array([[d0, self._q_entries[0][1]], [self._q_entries[1][0], d1]])
        if dt != self.dt:
            ratio = dt / self.dt
            q, cx = q / ratio, cx * ratio
        return q, cx

    def step_noises(self, u: np.ndarray) -> np.ndarray:
        """The ``Q`` of :meth:`step_noise` for each row of the corrected odometry ``u`` ``(T, 2)``
        over one step :attr:`dt` (``Cx`` does not depend on ``u``): ``(T, 2, 2)``, the same numbers."""
        u = np.asarray(u, dtype=float).reshape(-1, 2)
        q = np.broadcast_to(self.Q, (len(u), 2, 2)).copy()
        if self.has_slip:
            q[:, 0, 0], q[:, 1, 1] = self._slip_diagonal(np.abs(u[:, 0]), np.abs(u[:, 1]))
        return q


class NoiseValue:
    """An attribute of an object holding a :class:`FilterNoise` in its ``noise`` attribute:
    reads one value of it and, when assigned, replaces the whole ``noise`` by a copy with
    that value (validated; an invalid one raises ``error``)."""

    def __init__(self, name: str, doc: str, error: type[Exception] = ValueError) -> None:
        self.name, self.__doc__, self.error = name, doc, error

    def __get__(self, owner_object, owner=None):
        return self if owner_object is None else getattr(owner_object.noise, self.name)

    def __set__(self, owner_object, value) -> None:
        try:
            noise = owner_object.noise.replace(**{self.name: value})
        except ValueError as exc:
            raise self.error(str(exc)) from None
        owner_object.noise = noise


__all__ += ["FilterNoise", "NoiseValue"]
