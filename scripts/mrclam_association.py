"""Id-less association on a UTIAS MRCLAM robot: nearest neighbour, exclusive, JCBB.

Usage::

    python scripts/mrclam_association.py MRCLAM_Dataset7 [--robot 1] [--duration 600]
        [--fit-robot 2] [--associations nn,exclusive,jcbb] [--gate 5.99] [--new 18.42]

The filter's noise is fitted on another robot of the dataset (``--fit-robot``), never on the
one scored: ``R`` from the measurements of landmarks against the ground truth (robust
spreads: 1.4826 times the median absolute deviation, so misread barcodes do not inflate it),
the odometry noise density ``Q_density`` from one-second windows of odometry against the
motion of the ground truth. The scored robot runs from its true start pose with the
measurements' ids removed; the map is scored by :func:`trajslam_bench.logs.scoring.map_scores`
(a rigid fit of the slots to the true landmarks, then owners, duplicates and unmatched slots
within ``--radius``). The time per update is the median wall time of the filter's ticks that
carry measurements.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from trajslam_bench.estimation import CHI2_2DOF_95, CHI2_2DOF_9999, EKFSLAM
from trajslam_bench.geometry import wrap_angle
from trajslam_bench.logs.runner import _truth_at, run_log
from trajslam_bench.logs.scoring import map_scores
from trajslam_bench.logs.utias import read_utias


def fit_noise(log, window: float = 1.0) -> dict:
    """``R`` and ``Q_density`` of a log with ids and truth (module docstring)."""
    truth, lm = log.truth, {int(i): (x, y) for i, x, y in log.landmarks}
    res = []
    for (t, r, b), lid in zip(log.measurements, log.ids, strict=True):
        if lid in lm and truth[0, 0] <= t <= truth[-1, 0]:
            p = _truth_at(truth, t)
            dx, dy = lm[lid][0] - p[0], lm[lid][1] - p[1]
            res.append((r - np.hypot(dx, dy), wrap_angle(b - (np.arctan2(dy, dx) - p[2]))))
    res = np.asarray(res)
    sd = 1.4826 * np.median(np.abs(res - np.median(res, axis=0)), axis=0)
    odo = log.odometry
    edges = np.arange(max(odo[0, 0], truth[0, 0]), min(odo[-1, 0], truth[-1, 0]), window)
    ev, ew = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        pa, pb = _truth_at(truth, a), _truth_at(truth, b)
        dth = wrap_angle(pb[2] - pa[2])
        heading = pa[2] + 0.5 * dth
        v_true = ((pb[0] - pa[0]) * np.cos(heading) + (pb[1] - pa[1]) * np.sin(heading)) / window
        # the odometry held over the window (zero-order hold between rows)
        ts = np.concatenate([[a], odo[(odo[:, 0] > a) & (odo[:, 0] < b), 0], [b]])
        idx = np.searchsorted(odo[:, 0], ts[:-1], side="right") - 1
        u = np.sum(odo[idx, 1:] * np.diff(ts)[:, None], axis=0) / window
        ev.append((u[0], v_true))
        ew.append((u[1], dth / window))
    # the odometry's scale (true speed per reported speed), then the noise of the scaled odometry
    scale, density = [], []
    for pairs in (np.asarray(ev), np.asarray(ew)):
        s = float(pairs[:, 0] @ pairs[:, 1] / (pairs[:, 0] @ pairs[:, 0]))
        scale.append(s)
        density.append(np.var(s * pairs[:, 0] - pairs[:, 1]) * window)
    return {"R": np.diag(sd ** 2), "Q_density": np.diag(density), "odometry_scale": tuple(scale),
            "range_sd": sd[0], "bearing_sd": sd[1], "sightings": len(res), "windows": len(ev)}


def pool(fits: list[dict]) -> dict:
    """Noise fits of several robots pooled: variances and scales weighted by their counts."""
    ws = np.array([f["sightings"] for f in fits], float)
    wo = np.array([f["windows"] for f in fits], float)
    R = sum(w * f["R"] for w, f in zip(ws, fits, strict=True)) / ws.sum()
    Q = sum(w * f["Q_density"] for w, f in zip(wo, fits, strict=True)) / wo.sum()
    scale = tuple(np.average([f["odometry_scale"] for f in fits], axis=0, weights=wo).tolist())
    return {"R": R, "Q_density": Q, "odometry_scale": scale, "range_sd": float(np.sqrt(R[0, 0])),
            "bearing_sd": float(np.sqrt(R[1, 1])), "sightings": int(ws.sum()), "windows": int(wo.sum())}


def run_one(log, log_with_ids, association: str, noise: dict, gate: float, new: float, radius: float,
            save: str | None = None) -> dict:
    """Run the filter with one association rule and score the map."""
    durations: list[float] = []
    original = EKFSLAM.step

    def timed(self, u, observations=(), landmark_ids=None, dt=None):
        if len(observations) == 0:
            return original(self, u, observations, landmark_ids, dt)
        start = time.perf_counter()
        out = original(self, u, observations, landmark_ids, dt)
        durations.append(time.perf_counter() - start)
        return out

    EKFSLAM.step = timed  # type: ignore[method-assign]
    try:
        # "ids": the known-correspondence reference (the log's ids are used)
        extra = {"known_correspondence": True} if association == "ids" else {"association": association}
        run = run_log(log_with_ids if association == "ids" else log, R=noise["R"], Q_density=noise["Q_density"],
                      odometry_scale=noise["odometry_scale"], **extra,
                      association_threshold=gate, new_landmark_threshold=new)
    finally:
        EKFSLAM.step = original  # type: ignore[method-assign]
    if save is not None:
        np.savez(f"{save}-{association}.npz", landmarks=run.ekf.landmarks, obs_landmark=run.recorder.to_arrays()[
            "obs_landmark"], true=log.landmarks[:, 1:])
    scores = map_scores(run.ekf.landmarks, log.landmarks[:, 1:], radius)
    slots = run.recorder.to_arrays()["obs_landmark"]
    used = slots[slots >= 0]
    to_duplicate = int(np.isin(used, scores.not_owning).sum())
    return {"association": association, "slots": run.ekf.n_landmarks, "within": scores.slots_within,
            "owned": scores.owned, "dup_or_unmatched": scores.duplicates + scores.unmatched,
            "duplicates": scores.duplicates, "unmatched": scores.unmatched,
            "sightings_used": int(used.size), "to_duplicate": to_duplicate, "rmse": scores.rmse,
            "pose_error": run.metrics["rmse_position"], "update_ms": 1e3 * float(np.median(durations)),
            "rotation": scores.rotation}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset")
    parser.add_argument("--robot", type=int, default=1)
    parser.add_argument("--duration", type=float, default=600.0)
    parser.add_argument("--fit-robot", default="2",
                        help="robot(s) the noise is fitted on, comma-separated (pooled); never the scored one")
    parser.add_argument("--associations", default="ids,nn,exclusive,jcbb",
                        help="comma-separated; ids: the known-correspondence reference")
    parser.add_argument("--gate", type=float, default=CHI2_2DOF_95)
    parser.add_argument("--new", type=float, default=CHI2_2DOF_9999)
    parser.add_argument("--radius", type=float, default=0.3)
    parser.add_argument("--r-scale", type=float, default=1.0, help="multiply the fitted R by this")
    parser.add_argument("--q-scale", type=float, default=1.0, help="multiply the fitted Q_density by this")
    parser.add_argument("--save", help="write each run's map to SAVE-<association>.npz")
    parser.add_argument("--window", type=float, default=1.0, help="odometry-noise fit window in s (default 1)")
    args = parser.parse_args()
    if args.robot in [int(r) for r in args.fit_robot.split(",")]:
        parser.error("the noise must be fitted on robots other than the one scored")
    fits = [fit_noise(read_utias(args.dataset, int(r)).log, args.window) for r in args.fit_robot.split(",")]
    noise = pool(fits)
    noise["R"] = noise["R"] * args.r_scale
    noise["Q_density"] = noise["Q_density"] * args.q_scale
    print(f"noise fitted on robot {args.fit_robot} ({noise['sightings']} sightings, {noise['windows']} windows): "
          f"range sd {noise['range_sd']:.4f} m, bearing sd {noise['bearing_sd']:.4f} rad, Q_density diag "
          f"{np.diag(noise['Q_density'])}, odometry scale {noise['odometry_scale']}; "
          f"R x {args.r_scale}, Q x {args.q_scale}")
    log_with_ids = read_utias(args.dataset, args.robot, args.duration).log
    log = read_utias(args.dataset, args.robot, args.duration, ids=False).log
    print(f"robot {args.robot}, first {args.duration:g} s: {len(log.measurements)} sightings, "
          f"{len(log.landmarks)} true landmarks; gate {args.gate:.3f}, new-landmark threshold {args.new:.3f}")
    print("association  slots  within  owned  dup+unm (dup, unm)  sightings->dup/used  RMSE[m]  pose err[m]  ms/upd")
    for association in args.associations.split(","):
        r = run_one(log, log_with_ids, association, noise, args.gate, args.new, args.radius, args.save)
        print(f"{r['association']:<11}  {r['slots']:>5}  {r['within']:>6}  {r['owned']:>5}  "
              f"{r['dup_or_unmatched']:>7} ({r['duplicates']}, {r['unmatched']})  "
              f"{r['to_duplicate']:>9}/{r['sightings_used']:<9} {r['rmse']:>7.3f}  {r['pose_error']:>11.3f}  "
              f"{r['update_ms']:.3f}")


if __name__ == "__main__":
    main()
