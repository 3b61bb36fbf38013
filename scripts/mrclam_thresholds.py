"""Association thresholds fitted on other robots of a UTIAS MRCLAM dataset, then one scored run.

Usage::

    python scripts/mrclam_thresholds.py MRCLAM_Dataset7 [--robot 1] [--fit-robots 2,3,4,5]
        [--duration 600] [--gates 5.99,13.82,23.97] [--news 18.42,55.26,110.5]
        [--associations nn,exclusive,jcbb] [--results sweep.jsonl]

The README's selection on Dataset 7 was made in three calls on one results file, each
resuming the last: ``--gates 5.99 --news 18.42,55.26 --sweep-only`` (every rule), then ``--gates
23.97,13.82 --news 110.5,55.26 --associations exclusive,jcbb``, then ``--gates 13.82 --news
55.26 --associations nn``.

The robot scored (``--robot``) is never looked at before its one run. The selection runs on
the fit robots only, and mimics how the scored robot is treated: each fit robot runs (its
first ``--duration`` seconds, ids removed) with the noise fitted on the *other* fit robots
(pooled, as :func:`mrclam_association.pool`), at every gate / new-landmark pair of the grid
(pairs with ``new <= gate`` are skipped: nothing could become a landmark). The rule, per
association: the pair with the most ``sum(owned - duplicate or unmatched slots)`` over the fit
robots; ties go to the lower mean landmark RMSE. Then the scored robot runs once per
association, with the noise pooled over all fit robots and its rule's pair.

``--results`` keeps every run as one JSON line and is read back first, so an interrupted
sweep resumes where it stopped (the noise fits are kept beside it, ``RESULTS.fits.json``).
Pairs already run count in the selection whether or not they are in this call's grid, once
they have a run on every fit robot.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mrclam_association import fit_noise, pool, run_one  # noqa: E402

from trajslam_bench.logs.utias import read_utias  # noqa: E402


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v]


def _key(robot: int, association: str, gate: float, new: float) -> str:
    return f"{robot}/{association}/{gate:g}/{new:g}"


def _fits(dataset: str, robots: list[int], cache: Path) -> dict[int, dict]:
    """Each fit robot's noise (:func:`mrclam_association.fit_noise` on its whole log), kept in
    ``cache`` (JSON) since a fit takes longer than a run."""
    stored = json.loads(cache.read_text()) if cache.exists() else {}
    key = str(Path(dataset).resolve())
    out = {}
    for r in robots:
        if f"{key}/{r}" not in stored:
            fit = fit_noise(read_utias(dataset, r).log)
            stored[f"{key}/{r}"] = {k: np.asarray(v).tolist() for k, v in fit.items()}
            cache.write_text(json.dumps(stored))
        fit = stored[f"{key}/{r}"]
        out[r] = {**fit, "R": np.array(fit["R"]), "Q_density": np.array(fit["Q_density"]),
                  "odometry_scale": tuple(fit["odometry_scale"])}
    return out


def select(rows: list[dict], association: str, robots: list[int]) -> tuple[float, float, dict] | None:
    """The rule of the module docstring over the rows of one association: ``(gate, new, totals)``;
    ``None`` when no pair has a run on every fit robot."""
    by_pair: dict[tuple[float, float], dict[int, dict]] = {}
    for r in rows:
        if r["association"] == association and r["robot"] in robots:
            by_pair.setdefault((r["gate"], r["new"]), {})[r["robot"]] = r
    best = None
    for (gate, new), runs in by_pair.items():
        if len(runs) < len(robots):
            continue
        merit = sum(r["owned"] - r["dup_or_unmatched"] for r in runs.values())
        rmse = float(np.nanmean([r["rmse"] for r in runs.values()]))
        rank = (-merit, rmse)
        if best is None or rank < best[0]:
            best = (rank, gate, new, {"merit": merit, "mean_rmse": rmse})
    return None if best is None else (best[1], best[2], best[3])


def _row(text: str, r: dict) -> str:
    return (f"{text:<24} {r['slots']:>5} {r['owned']:>5} {r['dup_or_unmatched']:>7}  "
            f"{r['to_duplicate']:>5}/{r['sightings_used']:<5} {r['rmse']:>7.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dataset")
    parser.add_argument("--robot", type=int, default=1, help="the robot scored once at the end")
    parser.add_argument("--fit-robots", default="2,3,4,5")
    parser.add_argument("--duration", type=float, default=600.0)
    parser.add_argument("--gates", default="5.99,13.82,23.97")
    parser.add_argument("--news", default="18.42,55.26,110.5")
    parser.add_argument("--associations", default="nn,exclusive,jcbb")
    parser.add_argument("--radius", type=float, default=0.3)
    parser.add_argument("--results", default="mrclam-thresholds.jsonl")
    parser.add_argument("--sweep-only", action="store_true",
                        help="run the grid on the fit robots and stop: the scored robot is not run")
    args = parser.parse_args()
    robots = [int(r) for r in args.fit_robots.split(",")]
    if args.robot in robots:
        parser.error("the thresholds must be fitted on robots other than the one scored")
    associations = args.associations.split(",")
    pairs = [(g, n) for g in _floats(args.gates) for n in _floats(args.news) if n > g]

    done: dict[str, dict] = {}
    path = Path(args.results)
    if path.exists():
        for line in path.read_text().splitlines():
            row = json.loads(line)
            done[_key(row["robot"], row["association"], row["gate"], row["new"])] = row

    def record(row: dict) -> None:
        done[_key(row["robot"], row["association"], row["gate"], row["new"])] = row
        with path.open("a") as f:
            f.write(json.dumps(row) + "\n")

    fits = _fits(args.dataset, robots, path.with_suffix(".fits.json"))
    logs = {r: read_utias(args.dataset, r, args.duration, ids=False).log for r in robots}
    for gate, new in pairs:
        for r in robots:
            noise = pool([fits[o] for o in robots if o != r])
            for a in associations:
                if _key(r, a, gate, new) in done:
                    continue
                out = run_one(logs[r], None, a, noise, gate, new, args.radius)
                record({"robot": r, "association": a, "gate": gate, "new": new, "fitted_on": "others",
                        **{k: out[k] for k in ("slots", "owned", "dup_or_unmatched", "to_duplicate",
                                               "sightings_used", "rmse", "pose_error")}})
                print(_row(f"robot {r} {a} {gate:g}/{new:g}", done[_key(r, a, gate, new)]), flush=True)

    if args.sweep_only:
        return
    noise = pool(list(fits.values()))
    scored = read_utias(args.dataset, args.robot, args.duration, ids=False).log
    print(f"\nselection on robots {args.fit_robots}; robot {args.robot} scored once "
          f"(noise pooled over {args.fit_robots})")
    print(f"{'':<24} {'slots':>5} {'owned':>5} {'dup+unm':>7}  {'->dup/used':>11} {'RMSE':>7}")
    for a in associations:
        choice = select(list(done.values()), a, robots)
        if choice is None:
            print(f"{a}: the sweep is incomplete")
            continue
        gate, new, totals = choice
        for r in robots:
            print(_row(f"  robot {r} {a} {gate:g}/{new:g}", done[_key(r, a, gate, new)]))
        key = _key(args.robot, a, gate, new)
        if key not in done:
            out = run_one(scored, None, a, noise, gate, new, args.radius)
            record({"robot": args.robot, "association": a, "gate": gate, "new": new, "fitted_on": args.fit_robots,
                    **{k: out[k] for k in ("slots", "owned", "dup_or_unmatched", "to_duplicate",
                                           "sightings_used", "rmse", "pose_error")}})
        print(_row(f"robot {args.robot} {a} {gate:g}/{new:g}", done[key])
              + f"   (fit robots: owned - dup/unm {totals['merit']}, mean RMSE {totals['mean_rmse']:.3f})")


if __name__ == "__main__":
    main()
