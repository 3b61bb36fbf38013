"""The ``trajslam-bench`` command line.

Sub-commands:

* ``scenarios``: list the registered scenarios;
* ``arena SCENARIO --seed N [-o arena.xml] [--png top.png]``: write the standalone MJCF of
  one arena and/or its top-down picture;
* ``run SCENARIO --high AGENT --low AGENT --seeds 12,1111 --episodes K [--json out.json]
  [--trace DIR] [--render out.gif]``: run the closed loop and score it;
* ``consistency SCENARIO --profiles thesis,calibrated``: the filter's NEES / NIS per profile;
* ``filter LOG [--noise PROFILE | --q-density ... --r ...] [--png map.png] [--json out.json]``:
  the filter (and the mapper) on a recorded log.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["main", "build_parser"]


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from trajslam_bench.world.scenarios import get_scenario, scenario_names

    rows = [get_scenario(n) for n in scenario_names()]
    width = max(len(s.name) for s in rows)
    for s in rows:
        kind = "random" if s.randomized else "fixed "
        print(f"{s.name:<{width}}  v{s.version}  {kind}  {s.description}")
    return 0


def _cmd_arena(args: argparse.Namespace) -> int:
    from trajslam_bench.render import arena_picture
    from trajslam_bench.world import World
    from trajslam_bench.world.sensors import LidarConfig

    if args.output is None and args.png is None:
        raise SystemExit("trajslam-bench arena: nothing to do; give -o FILE.xml and/or --png FILE.png")
    import numpy as np

    lidar = LidarConfig(n_rays=args.rays, resolution=float(np.radians(args.resolution)), max_range=args.range)
    world = World(args.scenario, lidar=lidar)
    frame = world.reset(seed=args.seed)
    arena = world.arena
    if args.output is not None:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(world.xml)
        print(f"wrote {args.output}")
    if args.png is not None:
        arena_picture(world).save(args.png)
        print(f"wrote {args.png}")
    print(f"{arena.name} v{arena.version} seed {args.seed}: {len(arena.obstacles)} walls/obstacles, "
          f"{len(arena.landmarks)} landmarks, start {np.round(arena.start_pose, 3).tolist()}, "
          f"{len(frame.landmark_ids)} landmarks in view")
    return 0


def _parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError("give at least one seed")
    return seeds


def _summary_table(results: list[dict]) -> str:
    import numpy as np

    keys = [("coverage", "coverage %", "{:.1f}"), ("rmse_position", "pos m", "{:.4f}"),
            ("rmse_orientation", "orient rad", "{:.4f}"), ("rmse_landmarks", "lmk m", "{:.4f}"),
            ("collision_free", "coll-free", "{:.1f}"), ("trajectories", "traj", "{:.1f}")]
    header = f"{'seed':>6} {'eps':>4} " + " ".join(f"{label:>11}" for _, label, _ in keys) + f" {'collided':>9}"
    lines = [header, "-" * len(header)]
    groups: dict = {}
    for r in results:
        groups.setdefault(r["seed"], []).append(r)
    groups["all"] = results
    for seed, rows in groups.items():
        cells = []
        for key, _, fmt in keys:
            vals = np.array([r[key] for r in rows], float)
            vals = vals[np.isfinite(vals)]
            cells.append(f"{fmt.format(vals.mean()) if vals.size else 'nan':>11}")
        collided = sum(bool(r["collided"]) for r in rows)
        lines.append(f"{seed!s:>6} {len(rows):>4} " + " ".join(cells) + f" {collided:>9}")
    return "\n".join(lines)


def _cmd_run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from trajslam_bench.agents.base import agent_names
    from trajslam_bench.envs.episode import Episode, EpisodeConfig
    from trajslam_bench.envs.runner import FIXED, run_protocol
    from trajslam_bench.world.scenarios import get_scenario

    scenario = get_scenario(args.scenario)
    fixed = len(scenario.make(args.seeds[0]).sensing_locations) > 0
    high = args.high or (FIXED if fixed else "frontier")
    if high != FIXED and high not in agent_names("high"):
        raise KeyError(f"unknown high-level agent {high!r}; known: {', '.join([FIXED] + agent_names('high'))}")
    if args.low not in agent_names("low"):
        raise KeyError(f"unknown low-level agent {args.low!r}; known: {', '.join(agent_names('low'))}")
    if args.render is not None:
        suffix = Path(args.render).suffix.lower()
        if suffix not in (".gif", ".mp4", ".png"):
            raise ValueError(f"--render must end in .gif, .mp4 or .png, got {args.render!r}")
        if suffix == ".mp4":
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise ValueError("--render .mp4 needs imageio-ffmpeg (pip install 'trajslam-bench[video]'); "
                                 "or use .gif") from None
    config = EpisodeConfig(scenario=scenario, noise=args.noise, filter_noise=args.filter_noise,
                           n_trajectories=args.trajectories, trajectory=args.trajectory,
                           known_correspondence=args.known_correspondence)
    episode = Episode(config, record_trace=args.trace is not None)
    video = None

    def start(seed: int, k: int):
        nonlocal video
        if args.render is None or video is not None:
            return None  # only the first episode is animated
        from trajslam_bench.render.episode_video import EpisodeVideo

        video = EpisodeVideo(episode)
        return video.on_tick

    results: list[dict] = []

    def end(result: dict, ep: Episode) -> None:
        results.append(result)
        if args.trace is not None:
            path = Path(args.trace) / f"{scenario.name}_seed{result['seed']}_ep{result['episode']}.npz"
            path.parent.mkdir(parents=True, exist_ok=True)
            ep.save_trace(path)
        if video is not None and len(results) == 1:
            video.save(args.render)
        bar.set_postfix(coverage=f"{result['coverage']:.0f}%", rmse=f"{result['rmse_position']:.3f}")
        bar.update(1)
        if args.json is not None:  # after every episode, so an interrupted run keeps what it did
            _write_json(args, scenario, high, results)

    bar = tqdm(total=len(args.seeds) * args.episodes, desc=f"{scenario.name} {high}/{args.low}", unit="ep",
               disable=args.quiet)
    run_protocol(episode, high, args.low, args.seeds, args.episodes, on_episode_start=start, on_episode_end=end)
    bar.close()
    print(_summary_table(results))
    if args.render is not None:
        print(f"wrote {args.render}")
    if args.json is not None:
        print(f"wrote {args.json}")
    return 0


def _write_json(args: argparse.Namespace, scenario, high: str, results: list[dict]) -> None:
    import json

    payload = {"scenario": scenario.name, "scenario_version": scenario.version, "high": high, "low": args.low,
               "seeds": args.seeds, "episodes_per_seed": args.episodes, "config": {
                   "noise": args.noise, "filter_noise": args.filter_noise, "n_trajectories": args.trajectories,
                   "trajectory": args.trajectory, "known_correspondence": args.known_correspondence},
               "episodes": results}
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(json.dumps(payload, indent=1, allow_nan=True))
    tmp.replace(path)


def _cmd_consistency(args: argparse.Namespace) -> int:
    import json

    from trajslam_bench.bench.consistency import format_consistency, profile_consistency

    rows = profile_consistency(args.scenario, [p for p in args.profiles.split(",") if p], args.seeds,
                               n_trajectories=args.trajectories, progress=not args.quiet)
    print(format_consistency(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")
    return 0


def _cmd_filter(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from trajslam_bench.logs import log_picture, read_log, run_log

    def numbers(text, name, sizes):
        if text is None:
            return None
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise ValueError(f"--{name} must be comma-separated numbers, got {text!r}") from None
        if len(values) not in sizes:
            raise ValueError(f"--{name} takes {' or '.join(map(str, sizes))} numbers, got {len(values)}")
        return values

    def noise_matrix(text, name):
        v = numbers(text, name, (2, 3))
        return None if v is None else np.array([[v[0], v[2] if len(v) == 3 else 0.0],
                                                [v[2] if len(v) == 3 else 0.0, v[1]]])

    options = {"noise": args.noise, "Q": noise_matrix(args.q, "q"), "Q_density": noise_matrix(args.q_density, "q-density"),
               "R": noise_matrix(args.r, "r"), "Cx": numbers(args.cx, "cx", (3,)), "slip": numbers(args.slip, "slip", (4,)),
               "dt": args.dt, "motion": args.motion, "linearization": args.linearization,
               "known_correspondence": args.known_correspondence}
    options = {k: v for k, v in options.items() if v is not None}
    run = run_log(read_log(args.log), x0=numbers(args.x0, "x0", (3,)), max_range=args.max_range,
                  resolution=args.resolution, **options)
    print(run.summary())
    if args.png is not None:
        print(f"wrote {log_picture(run).save(args.png)}")
    if args.trace is not None:
        Path(args.trace).parent.mkdir(parents=True, exist_ok=True)
        run.recorder.save(args.trace)
        print(f"wrote {args.trace}")
    if args.json is not None:
        payload = {"log": str(args.log), "options": {k: np.asarray(v).tolist() for k, v in options.items()},
                   "metrics": run.metrics, "pose": run.ekf.pose.tolist(), "landmarks": run.ekf.landmarks.tolist(),
                   "slot_ids": list(run.ekf.slot_ids), "pose_covariance": run.ekf.pose_covariance.tolist()}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(payload, indent=1, allow_nan=True))
        print(f"wrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``trajslam-bench``."""
    parser = argparse.ArgumentParser(prog="trajslam-bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenarios", help="list the registered scenarios")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("arena", help="write an arena's MJCF and/or a top-down picture")
    p.add_argument("scenario", help="scenario name or path to an MJCF arena file")
    p.add_argument("--seed", type=int, default=12, help="arena seed (default 12)")
    p.add_argument("-o", "--output", help="write the standalone MJCF here")
    p.add_argument("--png", help="write a top-down picture here")
    p.add_argument("--rays", type=int, default=120, help="LIDAR rays (default 120)")
    p.add_argument("--resolution", type=float, default=3.0, help="LIDAR ray spacing in degrees (default 3)")
    p.add_argument("--range", type=float, default=0.6, help="LIDAR max range in m (default 0.6)")
    p.set_defaults(func=_cmd_arena)

    p = sub.add_parser("run", help="run and score the closed loop (any high-level + any low-level agent)")
    p.add_argument("scenario", nargs="?", default="wall-1", help="scenario name or MJCF path (default wall-1)")
    p.add_argument("--high", default=None,
                   help="high-level agent (default: 'fixed' where the scenario prescribes sensing locations, "
                        "else frontier)")
    p.add_argument("--low", default="shortest-path", help="low-level agent (default shortest-path)")
    p.add_argument("--seeds", type=_parse_seeds, default=[12, 1111, 98, 4321, 123],
                   help="comma-separated protocol seeds (default: the five test seeds)")
    p.add_argument("--episodes", type=int, default=1, help="episodes per seed (default 1; the thesis used 20)")
    p.add_argument("--trajectories", type=int, default=10, help="trajectories per episode (default 10)")
    p.add_argument("--trajectory", choices=("bezier", "cubic"), default="bezier")
    p.add_argument("--noise", default="thesis", help="simulated noise profile (default thesis)")
    p.add_argument("--filter-noise", default="calibrated", help="filter noise profile (default calibrated)")
    p.add_argument("--known-correspondence", action="store_true", help="give the filter the true landmark ids")
    p.add_argument("--json", help="write per-episode metrics here")
    p.add_argument("--trace", help="keep each episode's filter trace (.npz) in this folder")
    p.add_argument("--render", help="animate the first episode top-down (.gif or .mp4)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("consistency", help="filter consistency (pose NEES, innovation NIS) per noise profile")
    p.add_argument("scenario", nargs="?", default="landmarks-15")
    p.add_argument("--profiles", default="thesis,thesis-0.8,thesis-0.6,calibrated")
    p.add_argument("--seeds", type=_parse_seeds, default=[12, 1111, 98, 4321, 123])
    p.add_argument("--trajectories", type=int, default=10)
    p.add_argument("--json", help="write the rows here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_consistency)

    p = sub.add_parser("filter", help="run the filter (and the mapper, if the log has scans) on a recorded log",
                       description="Run EKF-SLAM on a log (a folder of odometry.csv, measurements.csv, scans.csv, "
                                   "truth.csv, landmarks.csv, or an .npz; see trajslam_bench.logs) and print the "
                                   "pose and landmark RMSE against the log's truth. Noise: --noise PROFILE, or "
                                   "--q / --q-density and --r (then --cx and --slip default to zero).")
    p.add_argument("log", help="the log: a folder of CSV files or an .npz file")
    p.add_argument("--noise", help="noise profile of the filter (e.g. calibrated; see trajslam_bench.noise)")
    p.add_argument("--q", help="odometry noise per step of --dt: var_v,var_w[,cov_vw] in (m/s)^2, (rad/s)^2")
    p.add_argument("--q-density", help="odometry noise per second: var_v,var_w[,cov_vw] in m^2/s, rad^2/s")
    p.add_argument("--r", help="measurement noise: var_range,var_bearing[,cov] in m^2, rad^2")
    p.add_argument("--cx", help="additive pose noise per step of --dt: var_x,var_y,var_theta in m^2, m^2, rad^2")
    p.add_argument("--slip", help="odometry noise growing with the motion, per step of --dt: a_vv,a_vw,a_wv,a_ww "
                                  "(var_v += a_vv |v| + a_vw |w|, var_w += a_wv |v| + a_ww |w|)")
    p.add_argument("--dt", type=float, default=0.1, help="the step --q, --cx and --slip refer to, in s (default 0.1)")
    p.add_argument("--motion", choices=("euler", "midpoint", "arc"),
                   help="unicycle integration (default: the profile's, arc without one)")
    p.add_argument("--linearization", choices=("standard", "fej"), default="standard",
                   help="standard EKF or first-estimates Jacobians (default standard)")
    p.add_argument("--known-correspondence", action="store_true",
                   help="associate by the measurements' id column instead of by Mahalanobis distance")
    p.add_argument("--x0", help="start pose x,y,theta (default: the truth at the first odometry stamp, else 0,0,0)")
    p.add_argument("--max-range", type=float, help="LIDAR range in m (default: the longest ray in the log)")
    p.add_argument("--resolution", type=float, default=0.005, help="occupancy grid cell size in m (default 0.005)")
    p.add_argument("--png", help="draw the map, paths and landmarks with 95%% covariance ellipses here")
    p.add_argument("--json", help="write the metrics, final pose, landmarks and slot_ids here")
    p.add_argument("--trace", help="write the filter's trace (.npz) here (trajslam_bench.estimation.replay reads it)")
    p.set_defaults(func=_cmd_filter)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``trajslam-bench`` console script."""
    args = build_parser().parse_args(argv)
    if getattr(args, "episodes", 1) < 1:
        build_parser().error("--episodes must be >= 1")
    try:
        return int(args.func(args) or 0)
    except (ValueError, KeyError, RuntimeError, OSError, ImportError) as exc:
        print(f"trajslam-bench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
