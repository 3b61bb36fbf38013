"""The filter sub-commands: ``consistency`` (NEES / NIS per noise profile) and ``filter`` (a recorded log)."""

from __future__ import annotations

import argparse

from trajslam_bench.cli.options import _floats, _noise_matrix, _positive, _seeds
from trajslam_bench import MAX_EPISODE_STEPS
from trajslam_bench.noise import ASSOCIATIONS, CONSISTENCY_PROFILES, DEFAULT_ASSOCIATION, LINEARIZATIONS
from trajslam_bench.seeding import CONSISTENCY_SEEDS


def _cmd_consistency(args: argparse.Namespace) -> int:
    import json

    from trajslam_bench.bench.consistency import format_consistency, profile_consistency
    from trajslam_bench.io import atomic_write_text, check_output

    if args.json:
        check_output(args.json, "--json", (".json",))
    rows = profile_consistency(args.scenario, [p for p in args.profiles.split(",") if p], args.seeds,
                               n_trajectories=args.trajectories, progress=not args.quiet)
    print(format_consistency(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1))
        print(f"wrote {args.json}")
    return 0


def _cmd_filter(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from trajslam_bench.io import IMAGE_SUFFIXES, atomic_write_text, check_output
    from trajslam_bench.logs import log_picture, read_log, run_log

    for option, path, suffixes in (("--png", args.png, IMAGE_SUFFIXES), ("--json", args.json, (".json",)),
                                   ("--trace", args.trace, (".npz",))):
        if path is not None:
            check_output(path, option, suffixes)
    options = {k: v for k, v in {"noise": args.noise, "Q": args.q, "Q_density": args.q_density, "R": args.r,
                                 "Cx": args.cx, "slip": args.slip, "dt": args.dt, "motion": args.motion,
                                 "linearization": args.linearization,
                                 "known_correspondence": args.known_correspondence,
                                 "association": args.association, "odometry_scale": args.odometry_scale,
                                 "association_threshold": args.gate,
                                 "new_landmark_threshold": args.new_landmark}.items() if v is not None}
    p0 = None if args.p0 is None else np.diag(np.square(args.p0))
    run = run_log(read_log(args.log), x0=args.x0, P0=p0, max_range=args.max_range, resolution=args.resolution,
                  match_radius=args.match_radius, **options)
    print(run.summary())
    if args.png is not None:
        print(f"wrote {log_picture(run).save(args.png)}")
    if args.trace is not None:
        run.save_trace(args.trace)
        print(f"wrote {args.trace}")
    if args.json is not None:
        plain = {k: v.tolist() if hasattr(v, "tolist") else v for k, v in options.items()}
        payload = {"log": str(args.log), "options": plain, "p0_sigma": args.p0, **run.as_dict()}
        atomic_write_text(args.json, json.dumps(payload, indent=1, allow_nan=False))
        print(f"wrote {args.json}")
    return 0


def add_consistency(sub: argparse._SubParsersAction) -> None:
    """The ``consistency`` sub-command."""
    p = sub.add_parser("consistency", help="filter consistency (pose NEES, innovation NIS) per noise profile")
    p.add_argument("scenario", nargs="?", default="landmarks-15", help="scenario (default landmarks-15)")
    p.add_argument("--profiles", default=",".join(CONSISTENCY_PROFILES),
                   help=f"comma-separated noise profiles (default {','.join(CONSISTENCY_PROFILES)})")
    p.add_argument("--seeds", type=_seeds, default=list(CONSISTENCY_SEEDS),
                   help=f"protocol seeds, one episode each (default: the {len(CONSISTENCY_SEEDS)} consistency seeds "
                        f"{CONSISTENCY_SEEDS[0]}..{CONSISTENCY_SEEDS[-1]}: no test seed and none the noise was "
                        "fitted on)")
    p.add_argument("--trajectories", type=_positive, default=MAX_EPISODE_STEPS,
                   help=f"trajectories per episode (default {MAX_EPISODE_STEPS})")
    p.add_argument("--json", help="write the rows here (.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_consistency)


def add_filter(sub: argparse._SubParsersAction) -> None:
    """The ``filter`` sub-command."""
    p = sub.add_parser("filter", help="run the filter (and the mapper, if the log has scans) on a recorded log",
                       description="Run EKF-SLAM on a log (a folder of odometry.csv, measurements.csv, scans.csv, "
                                   "truth.csv, landmarks.csv, or an .npz; see trajslam_bench.logs) and print the "
                                   "pose and landmark errors against the log's truth: position RMSE "
                                   "sqrt(mean(dx^2 + dy^2)) over the truth rows, beside the thesis's position "
                                   "error mean(sqrt((dx^2 + dy^2) / 2)); orientation RMSE and mean |dtheta|; "
                                   "landmark RMSE over the landmarks matched (by id, or within --match-radius). "
                                   "Noise: --noise PROFILE, or "
                                   "--q / --q-density and --r (then --cx and --slip default to zero).")
    p.add_argument("log", help="the log: a folder of CSV files or an .npz file")
    p.add_argument("--noise", help="noise profile of the filter (e.g. calibrated; see trajslam_bench.noise)")
    p.add_argument("--q", type=_noise_matrix,
                   help="odometry noise per step of --dt: var_v,var_w[,cov_vw] in (m/s)^2, (rad/s)^2")
    p.add_argument("--q-density", type=_noise_matrix,
                   help="odometry noise per second: var_v,var_w[,cov_vw] in m^2/s, rad^2/s")
    p.add_argument("--r", type=_noise_matrix, help="measurement noise: var_range,var_bearing[,cov] in m^2, rad^2")
    p.add_argument("--cx", type=_floats(3),
                   help="additive pose noise per step of --dt: var_x,var_y,var_theta in m^2, m^2, rad^2")
    p.add_argument("--slip", type=_floats(4),
                   help="odometry noise growing with the motion, per step of --dt: a_vv,a_vw,a_wv,a_ww "
                        "(var_v += a_vv |v| + a_vw |w|, var_w += a_wv |v| + a_ww |w|)")
    p.add_argument("--dt", type=float, default=0.1, help="the step --q, --cx and --slip refer to, in s (default 0.1)")
    p.add_argument("--motion", choices=("euler", "midpoint", "arc"),
                   help="unicycle integration (default: the profile's, arc without one)")
    p.add_argument("--linearization", choices=LINEARIZATIONS,
                   help="standard EKF, first-estimates Jacobians or the invariant EKF's error coordinates "
                        "(default: the --noise profile's, else standard)")
    p.add_argument("--known-correspondence", action="store_true",
                   help="associate by the measurements' id column instead of by Mahalanobis distance")
    p.add_argument("--association", choices=ASSOCIATIONS, default=DEFAULT_ASSOCIATION,
                   help="without --known-correspondence: exclusive (default: one gated one-to-one assignment of a "
                        "stamp's measurements, so one reading never puts two on one landmark), nn (each measurement "
                        "on its own, nearest within the gate: the thesis's rule) or jcbb (joint "
                        "compatibility branch and bound over a stamp's measurements)")
    p.add_argument("--gate", type=float, metavar="D2",
                   help="association gate on the squared Mahalanobis distance (default 5.99, chi-square 95 %% "
                        "for 2 degrees of freedom)")
    p.add_argument("--new-landmark", type=float, metavar="D2",
                   help="squared distance from which an unassociated measurement becomes a new landmark "
                        "(default 18.42, chi-square 99.99 %%); between --gate and it, it is rejected")
    p.add_argument("--odometry-scale", type=_floats(2), metavar="SV,SW",
                   help="the odometry's calibration: true speed per reported speed, for v and w (default 1,1)")
    p.add_argument("--x0", type=_floats(3),
                   help="start pose x,y,theta (default: the truth at the first odometry stamp, else 0,0,0)")
    p.add_argument("--p0", type=_floats(3), metavar="SX,SY,STHETA",
                   help="start pose standard deviations in m, m, rad: P0 = diag(SX^2, SY^2, STHETA^2) "
                        "(default 0: the start pose defines the map frame)")
    p.add_argument("--match-radius", type=float, default=0.5, metavar="M",
                   help="without ids, a mapped landmark counts in the landmark RMSE when its one-to-one partner "
                        "among the true landmarks is within M metres (default 0.5)")
    p.add_argument("--max-range", type=float, help="LIDAR range in m (default: the longest ray in the log)")
    p.add_argument("--resolution", type=float, default=0.005, help="occupancy grid cell size in m (default 0.005)")
    p.add_argument("--png", help="draw the map, paths and landmarks with 95%% covariance ellipses here")
    p.add_argument("--json", help="write the metrics, final pose, landmarks and slot_ids here")
    p.add_argument("--trace", help="write the filter's trace (.npz) here (trajslam_bench.estimation.replay reads it)")
    p.set_defaults(func=_cmd_filter)
