"""Scoring a map without landmark ids: a rigid fit of the estimated landmarks to the true ones.

The filter's map frame is the start pose's; a start pose that is off by a little rotates and
shifts the whole map. :func:`map_scores` therefore first fits a rotation and a translation
(2-D Procrustes) of the estimated landmarks ("slots") to their true partners, then counts:

* partners: the one-to-one assignment of slots to true landmarks of least total distance
  (Hungarian); a true landmark is *owned* by its partner slot when that is within
  ``radius``; a slot left over (more slots than landmarks) takes its nearest true landmark
  as partner;
* a slot within ``radius`` of its partner that does not own it is a *duplicate*; a slot
  farther than ``radius`` from its partner is *unmatched*;
* the landmark RMSE is over the owning slots, after the fit.

The fit alternates between choosing partners and fitting them (an ICP): first with every
pair of the one-to-one assignment, then with the owners only; it starts from ``starts``
headings of the map and keeps the fit that owns the most true landmarks, then the one with
the least error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MapScores", "map_scores", "rigid_fit"]


def rigid_fit(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``Rot`` (2x2) and translation ``t`` minimising ``sum ||Rot s + t - target||^2``
    (Kabsch / 2-D Procrustes without scale); identity for fewer than two pairs."""
    source = np.asarray(source, float).reshape(-1, 2)
    target = np.asarray(target, float).reshape(-1, 2)
    if len(source) < 2:
        shift = (target - source).mean(axis=0) if len(source) else np.zeros(2)
        return np.eye(2), shift
    ms, mt = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((source - ms).T @ (target - mt))
    d = np.sign(np.linalg.det(U @ Vt))
    rot = (U @ np.diag([1.0, d]) @ Vt).T
    return rot, mt - rot @ ms


@dataclass(frozen=True)
class MapScores:
    """The outcome of :func:`map_scores`.

    Attributes:
        partner: ``(n,)`` index of each slot's true partner.
        owner: ``(L,)`` slot owning each true landmark, -1 where none does.
        slots_within: slots within the radius of their partner.
        owned: true landmarks owned.
        duplicates: slots within the radius whose partner another slot owns.
        unmatched: slots farther than the radius from every true landmark.
        rmse: landmark RMSE (m) over the owners after the fit (NaN: none).
        rotation: the fitted rotation angle (rad); ``translation`` (2,) the shift (m).
    """

    partner: np.ndarray
    owner: np.ndarray
    slots_within: int
    owned: int
    duplicates: int
    unmatched: int
    rmse: float
    rotation: float
    translation: np.ndarray

    @property
    def not_owning(self) -> np.ndarray:
        """Slots that own no true landmark (duplicates and unmatched)."""
        mask = np.ones(len(self.partner), bool)
        mask[self.owner[self.owner >= 0]] = False
        return np.flatnonzero(mask)


def _icp(est: np.ndarray, true: np.ndarray, radius: float, rot: np.ndarray, shift: np.ndarray,
         iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Alternate partners and fits: first with every pair of the one-to-one assignment (a
    map off by more than the radius everywhere still pulls in), then the owners only."""
    for within_only in (False, True):
        for _ in range(max(int(iterations), 1)):
            moved = est @ rot.T + shift
            _, owner, _ = _partners(moved, true, radius if within_only else np.inf)
            ok = owner >= 0
            if ok.sum() < 3:
                break
            new_rot, new_shift = rigid_fit(est[owner[ok]], true[ok])
            if np.allclose(new_rot, rot) and np.allclose(new_shift, shift):
                break
            rot, shift = new_rot, new_shift
    return rot, shift


def map_scores(estimated: np.ndarray, true: np.ndarray, radius: float = 0.3, iterations: int = 20,
               starts: int = 24) -> MapScores:
    """Score estimated landmarks ``(n, 2)`` against true ones ``(L, 2)`` (module docstring)."""
    est = np.asarray(estimated, float).reshape(-1, 2)
    true = np.asarray(true, float).reshape(-1, 2)
    best: tuple | None = None
    # an ICP finds the nearest local optimum only: start it from several headings of the
    # map (about its centroid onto the true centroid) and keep the fit owning the most
    # landmarks, then with the least error
    for start in np.linspace(-np.pi, np.pi, starts, endpoint=False):
        c, s = np.cos(start), np.sin(start)
        rot = np.array([[c, -s], [s, c]])
        shift = (true.mean(axis=0) - rot @ est.mean(axis=0)) if len(est) and len(true) else np.zeros(2)
        rot, shift = _icp(est, true, radius, rot, shift, iterations)
        moved = est @ rot.T + shift
        _, owner, _ = _partners(moved, true, radius)
        ok = owner >= 0
        err = float(np.sum((moved[owner[ok]] - true[ok]) ** 2))
        key = (-int(ok.sum()), err)
        if best is None or key < best[0]:
            best = (key, rot, shift)
    rot, shift = (np.eye(2), np.zeros(2)) if best is None else best[1:]
    moved = est @ rot.T + shift
    partner, owner, dist = _partners(moved, true, radius)
    within = dist <= radius
    owned = int((owner >= 0).sum())
    err = moved[owner[owner >= 0]] - true[owner >= 0]
    rmse = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) if owned else float("nan")
    return MapScores(partner, owner, int(within.sum()), owned, int(within.sum()) - owned, int((~within).sum()),
                     rmse, float(np.arctan2(rot[1, 0], rot[0, 0])), shift)


def _partners(moved: np.ndarray, true: np.ndarray, radius: float):
    """Partners: the one-to-one assignment of least total distance (an owner per true
    landmark, within ``radius``), then each slot left over with its nearest true landmark."""
    if len(moved) == 0 or len(true) == 0:
        return np.empty(0, np.int64), np.full(len(true), -1, np.int64), np.full(len(moved), np.inf)
    from scipy.optimize import linear_sum_assignment

    d = np.linalg.norm(moved[:, None, :] - true[None, :, :], axis=-1)
    partner = d.argmin(axis=1)
    owner = np.full(len(true), -1, np.int64)
    rows, cols = linear_sum_assignment(d)
    for slot, j in zip(rows.tolist(), cols.tolist(), strict=True):
        partner[slot] = j
        if d[slot, j] <= radius:
            owner[j] = slot
    dist = d[np.arange(len(moved)), partner]
    return partner, owner, dist
