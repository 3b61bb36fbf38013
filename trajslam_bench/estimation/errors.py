"""What the filter raises, and what one of its ticks returns."""

from __future__ import annotations

from dataclasses import dataclass

from .association import Association

__all__ = ["EstimationError", "NotPositiveDefiniteError", "TickSummary"]


class EstimationError(ValueError):
    """Invalid input to the filter, or a filter that can no longer give a valid estimate."""


class NotPositiveDefiniteError(EstimationError):
    """The covariance (or an innovation covariance) stopped being positive definite."""


@dataclass(frozen=True)
class TickSummary:
    """What one control tick did to the filter.

    Attributes:
        associations: one :class:`Association` per observation, in application order.
        trace_K: sum of ``np.trace(K)`` over the tick's updates (``R_c1 = -sum trace_K``).
        trace_P: ``trace(P)`` after the tick (``R_c2 = -sum trace_P``).
        n_landmarks: landmarks in the state after the tick.
        dt: seconds predicted in the tick (0: the observations were applied without a
            prediction).
        predictions: number of predicts in the tick (a recorded tick has at most one).
    """

    associations: tuple[Association, ...]
    trace_K: float
    trace_P: float
    n_landmarks: int
    dt: float = 0.0
    predictions: int = 0

    @property
    def n_updates(self) -> int:
        """Observations that updated a landmark."""
        return sum(a.kind == "update" for a in self.associations)

    @property
    def n_new(self) -> int:
        """Observations that added a landmark."""
        return sum(a.kind == "new" for a in self.associations)


def not_positive_definite(slot: int, S) -> NotPositiveDefiniteError:
    """The error of an update whose innovation covariance ``S`` is not positive definite."""
    return NotPositiveDefiniteError(f"innovation covariance of landmark {slot} is not positive definite: {S}")


def coincident(slot: int, what: str = "estimate") -> EstimationError:
    """The error of an update of a landmark on the robot (where the bearing is undefined)."""
    return EstimationError(f"landmark {slot} {what} coincides with the robot position")
