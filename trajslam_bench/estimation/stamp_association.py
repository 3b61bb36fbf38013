"""Associating all the observations of one timestamp together.

Nearest neighbour (:func:`~.association.nearest_within_gate`) decides each observation on its
own, so two sightings taken at one instant can land on the same landmark, although one sensor
reading never sees one landmark twice. The two rules here decide a stamp's observations as a
set, from the state before any of them is applied:

* :func:`exclusive_nearest`: each landmark takes at most one observation of the stamp; among
  the assignments within the gate the one with the most pairings and, among those, the
  least total squared Mahalanobis distance (the Hungarian method,
  :func:`scipy.optimize.linear_sum_assignment`).
* :func:`jcbb`: joint compatibility branch and bound (Neira and Tardos, 2001): the pairings
  must also be *jointly* compatible, that is the stacked innovation of all of them, with the
  correlations the shared robot pose introduces, must pass a chi-square test with two degrees
  of freedom per pairing. Of the jointly compatible hypotheses it keeps one with the most
  pairings, and of those the least joint distance. :class:`JointInnovation` provides that
  test for the range-bearing EKF-SLAM state.

With either rule an observation left without a landmark is a new landmark when every
landmark that no other observation of the stamp took is at least ``new_landmark`` away, and
is rejected as ambiguous otherwise; landmarks taken by the stamp's other observations do not
count, since the observation cannot be of them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from trajslam_bench.noise import ASSOCIATIONS

from .models import observation_jacobians, observation_model, observation_residual

__all__ = ["ASSOCIATIONS", "StampDecision", "exclusive_nearest", "jcbb", "JointInnovation", "decide_unpaired",
           "decide_stamp", "filter_joint_innovation"]


@dataclass(frozen=True)
class StampDecision:
    """The outcome for one observation of a stamp.

    Attributes:
        kind: ``"update"``, ``"new"`` or ``"rejected"``.
        slot: the landmark updated (``"update"``), else -1; new landmarks get their slots
            when they are added, in observation order.
        d2: squared Mahalanobis distance to the landmark updated, or for the others the
            smallest distance to a landmark no other observation took (``inf``: none).
    """

    kind: str
    slot: int
    d2: float

    def applied(self, n_landmarks: int) -> tuple[str, int, float]:
        """``(kind, slot, d2)`` as the filter applies it: a new landmark takes slot ``n_landmarks``."""
        return self.kind, n_landmarks if self.kind == "new" else self.slot, self.d2


def decide_unpaired(d2: np.ndarray, pairing: Sequence[int], gate: float,
                    new_landmark: float | None) -> list[StampDecision]:
    """Turn a pairing (landmark per observation, -1: none) into decisions.

    Args:
        d2: ``(k, m)`` squared distances of the ``k`` observations to the ``m`` landmarks.
        pairing: ``(k,)`` landmark of each observation, -1 for unpaired.
        gate: the individual gate (used as ``new_landmark`` when that is ``None``).
        new_landmark: distance from which an unpaired observation is a new landmark.
    """
    threshold = gate if new_landmark is None else new_landmark
    taken = {j for j in pairing if j >= 0}
    free = np.array([j not in taken for j in range(d2.shape[1])], bool)
    out = []
    for i, j in enumerate(pairing):
        if j >= 0:
            out.append(StampDecision("update", int(j), float(d2[i, j])))
            continue
        rest = d2[i, free]
        nearest = float(rest.min()) if rest.size else float("inf")
        out.append(StampDecision("new" if nearest >= threshold else "rejected", -1, nearest))
    return out


def exclusive_nearest(d2: np.ndarray, gate: float, new_landmark: float | None = None) -> list[StampDecision]:
    """Gated one-to-one assignment of a stamp's observations to landmarks.

    Args:
        d2: ``(k, m)`` squared Mahalanobis distances (``inf`` allowed).
        gate: a pairing needs ``d2 < gate``.
        new_landmark: see the module docstring (``None``: the gate).

    Returns:
        One :class:`StampDecision` per observation, in order. With one observation this
        is :func:`~.association.nearest_within_gate`'s decision.
    """
    d2 = np.asarray(d2, float)
    k, m = d2.shape
    pairing = [-1] * k
    if k and m:
        ok = d2 < gate
        # a pairing outside the gate costs more than all gated ones together, so the
        # assignment first maximises the number of gated pairings, then minimises their sum
        big = gate * (k + 1)
        cost = np.where(ok, d2, big)
        from scipy.optimize import linear_sum_assignment  # here: only this rule needs scipy.optimize

        rows, cols = linear_sum_assignment(cost)
        for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
            if ok[i, j]:
                pairing[i] = j
    return decide_unpaired(d2, pairing, gate, new_landmark)


def jcbb(d2: np.ndarray, joint_d2: Callable[[Sequence[tuple[int, int]]], float], gate: float,
         new_landmark: float | None = None, confidence: float | None = None) -> list[StampDecision]:
    """Joint compatibility branch and bound over a stamp's observations.

    Args:
        d2: ``(k, m)`` individual squared Mahalanobis distances; only pairs with
            ``d2 < gate`` are candidates.
        joint_d2: squared Mahalanobis distance of the stacked innovation of a list of
            ``(observation, landmark)`` pairs (:class:`JointInnovation` for EKF-SLAM).
        gate: the individual gate.
        new_landmark: see the module docstring (``None``: the gate).
        confidence: probability of the joint test (default: that of ``gate`` for two
            degrees of freedom, 0.95 for 5.99); a hypothesis of ``p`` pairings passes when
            its joint distance is below the chi-square quantile for ``2 p`` degrees of freedom.

    Returns:
        One :class:`StampDecision` per observation, in order.
    """
    from scipy.stats import chi2  # here: scipy.stats is slow to import and most processes never call this

    d2 = np.asarray(d2, float)
    k, m = d2.shape
    level = float(chi2.cdf(gate, 2)) if confidence is None else float(confidence)
    limits = [0.0] + [float(chi2.ppf(level, 2 * p)) for p in range(1, k + 1)]
    # candidates of each observation, nearest first, so good hypotheses are met early and
    # the bound prunes more
    candidates = [[int(j) for j in np.argsort(d2[i], kind="stable") if d2[i, j] < gate] for i in range(k)]
    best: dict = {"pairs": [], "d2": float("inf")}
    cache: dict[tuple[tuple[int, int], ...], float] = {}

    def joint(pairs: list[tuple[int, int]]) -> float:
        key = tuple(pairs)
        if key not in cache:
            cache[key] = float(joint_d2(pairs))
        return cache[key]

    def search(i: int, pairs: list[tuple[int, int]], used: frozenset) -> None:
        if i == k:
            n_best = len(best["pairs"])
            value = joint(pairs) if pairs else 0.0
            if len(pairs) > n_best or (len(pairs) == n_best and pairs and value < best["d2"]):
                best["pairs"], best["d2"] = list(pairs), value
            return
        for j in candidates[i]:
            if j in used:
                continue
            trial = pairs + [(i, j)]
            if joint(trial) < limits[len(trial)]:
                search(i + 1, trial, used | {j})
        # leave observation i unpaired only while the rest could still tie the best
        if len(pairs) + (k - i - 1) >= len(best["pairs"]):
            search(i + 1, pairs, used)

    search(0, [], frozenset())
    pairing = [-1] * k
    for i, j in best["pairs"]:
        pairing[i] = j
    return decide_unpaired(d2, pairing, gate, new_landmark)


class JointInnovation:
    """Joint squared Mahalanobis distance of range-bearing pairings in an EKF-SLAM state.

    For pairs ``(i, j)`` the stacked innovation ``y = (z_i - h(x, l_j))`` and its covariance
    ``S = H P H^T + diag(R, ..., R)`` (``H`` stacks the rows of each pair's Jacobian, which
    has non-zero columns only at the pose and at landmark ``j``) give ``y^T S^-1 y``. Only
    the pose and the landmarks involved are taken from ``P``.

    Args:
        x: state ``(3 + 2 m,)``: pose, then landmarks.
        P: its covariance.
        R: ``(2, 2)`` observation noise.
        zs: ``(k, 2)`` ``(range, bearing)`` observations.
        jacobians: ``jacobians(j) -> (H_r, H_l)`` of landmark ``j``, where the filter
            linearises (its first estimates under FEJ), so that one pairing's joint distance is
            the filter's own individual distance; default: at the estimate ``x``. The innovation
            always uses the estimate, as the filter's does.
    """

    def __init__(self, x: np.ndarray, P: np.ndarray, R: np.ndarray, zs: np.ndarray,
                 jacobians: Callable[[int], tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        self.x = np.asarray(x, float).reshape(-1)
        self.P = P
        self.R = np.asarray(R, float)
        self.zs = np.asarray(zs, float).reshape(-1, 2)
        self._jacobians = jacobians
        self._parts: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _part(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if (i, j) not in self._parts:
            pose, lm = self.x[:3], self.x[3 + 2 * j:5 + 2 * j]
            y = observation_residual(self.zs[i], observation_model(pose, lm))
            Hr, Hl = observation_jacobians(pose, lm) if self._jacobians is None else self._jacobians(j)
            self._parts[(i, j)] = (y, Hr, Hl)
        return self._parts[(i, j)]

    def __call__(self, pairs: Sequence[tuple[int, int]]) -> float:
        """``y^T S^-1 y`` of the pairs (``inf`` where ``S`` is singular)."""
        p = len(pairs)
        if p == 0:
            return 0.0
        landmarks = sorted({j for _, j in pairs})
        column = {j: 3 + 2 * c for c, j in enumerate(landmarks)}
        index = np.concatenate([np.arange(3)] + [np.arange(3 + 2 * j, 5 + 2 * j) for j in landmarks])
        H = np.zeros((2 * p, index.size))
        y = np.empty(2 * p)
        for row, (i, j) in enumerate(pairs):
            yi, Hr, Hl = self._part(i, j)
            y[2 * row:2 * row + 2] = yi
            H[2 * row:2 * row + 2, :3] = Hr
            H[2 * row:2 * row + 2, column[j]:column[j] + 2] = Hl
        S = H @ self.P[np.ix_(index, index)] @ H.T
        S += np.kron(np.eye(p), self.R)
        try:
            return float(y @ np.linalg.solve(S, y))
        except np.linalg.LinAlgError:
            return float("inf")


def filter_joint_innovation(correction, state, R: np.ndarray, zs) -> JointInnovation:
    """The :class:`JointInnovation` of a filter's state with the filter's own Jacobians
    (``correction.jacobians``: under FEJ, at the first estimates)."""
    return JointInnovation(state.xv, state.P, R, np.asarray(zs, float), lambda j: correction.jacobians(state, j))


def decide_stamp(association: str, correction, state, R: np.ndarray, zs, gate: float,
                 new_landmark: float | None) -> list[StampDecision]:
    """A stamp's decisions by ``association`` (``"exclusive"`` or ``"jcbb"``), from the
    filter's state before any of the stamp's updates.

    Args:
        correction: the filter's :class:`~.corrections.Correction` (its Mahalanobis distances,
            and for JCBB its Jacobians, so a FEJ filter's joint test linearises where its
            individual distances and updates do).
        state: the filter's :class:`~.state.SlamState`; R: ``(2, 2)`` observation noise.
        zs: the stamp's ``(range, bearing)`` observations.
    """
    d2 = np.array([correction.distances(state, R, z) for z in zs]).reshape(len(zs), state.n_landmarks)
    if association == "jcbb":
        return jcbb(d2, filter_joint_innovation(correction, state, R, zs), gate, new_landmark)
    if association == "exclusive":
        return exclusive_nearest(d2, gate, new_landmark)
    raise ValueError(f"a stamp is decided by 'exclusive' or 'jcbb', not {association!r}")
