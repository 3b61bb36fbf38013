"""The ``trajslam-bench`` command line: it parses and dispatches; the work lives in the package.

Sub-commands:

* ``scenarios``, ``tracks``, ``agents``: what there is to run, score and compare;
* ``arena SCENARIO``: the standalone MJCF of one arena and/or its top-down picture;
* ``run SCENARIO``: any high-level + any low-level agent, scored over seeds and episodes;
* ``leaderboard``: every registered agent on every track, written to ``leaderboard/``
  (``--backend ray [--ray-address ADDRESS]``: the same episodes as Ray tasks, on a cluster);
* ``verify [FOLDER]``: re-score a sample of a leaderboard's episodes here and compare;
* ``register NAME --level L --checkpoint PATH``: a trained Stable-Baselines3 model as a baseline;
* ``train {low,high} SCENARIO``: train a TD3 agent (weights, manifest, curves, checkpoints);
* ``consistency SCENARIO``: the filter's NEES / NIS per noise profile;
* ``filter LOG``: the filter (and the mapper) on a recorded log;
* ``zoo-hyperparams``: the path of the packaged rl-baselines3-zoo hyper-parameter file.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the package itself is imported late, to keep --help fast
    from trajslam_bench.contract import Level

from trajslam_bench.seeding import TEST_SEEDS

__all__ = ["main", "build_parser"]

DESCRIPTION = ("trajslam-bench: a MuJoCo-physics benchmark suite for learned active-SLAM exploration. Run any "
               "high-level (sensing locations) and low-level (trajectories) agent on a scenario, score agents on "
               "the benchmark tracks, train TD3 agents, and run the EKF-SLAM filter on recorded logs. "
               "'trajslam-bench COMMAND --help' describes each command.")
"""The top-level help text (plain text: argparse prints it as it is)."""

#: each command's --help description, where it says more than its one-line help
DESCRIPTIONS = {
    "scenarios": "List the registered scenarios (built-in, registered MJCF files and generators): name, "
                 "version, whether each seed draws a random arena, and what it contains. Any of them, or the "
                 "path of an MJCF arena file, goes wherever a scenario is asked for.",
    "tracks": "List the benchmark tracks: each fixes a scenario, the level scored, the partner agent at the "
              "other level, the metric that ranks and the protocol (test seeds x episodes).",
    "agents": "List the registered agents of both levels (or of --level) with their metadata: where each "
              "comes from (built-in, user code, plugin, learned baseline), whether it reads privileged ground "
              "truth, and its version.",
    "arena": "Write the standalone MJCF of one arena (a scenario and a seed), which MuJoCo and the suite load "
             "as they are, and/or a top-down picture of it; --from-map imports a ROS map_server map (YAML + "
             "PGM/PNG) as an arena.",
    "run": "Run the closed loop with a high-level and a low-level agent over seeds and episodes and print "
           "the per-seed metrics; optionally write the episodes as JSON, the filter traces and an animation.",
    "leaderboard": "Score every registered agent (or --agents) on every track (or --tracks) and write the "
                   "tables, plots, pictures and records to --out; finished episodes are kept, so an "
                   "interrupted run resumes.",
    "register": "Check a trained Stable-Baselines3 model against a level's observation and action spaces and "
                "copy it with a manifest to ./baselines/NAME-LEVEL (or --out), where the registry finds it "
                "for commands run from this folder.",
    "train": "Train a TD3 agent of one level on a scenario with the thesis's Table 5.3 defaults: progress "
             "bar, held-out evaluations, TensorBoard and CSV logs, checkpoints, resume, and a manifest; "
             "--seeds trains one run per seed.",
    "consistency": "Run episodes with each noise profile's filter and print the pose NEES and the innovation "
                   "NIS, with the share of samples inside their 95 % intervals.",
}


# ---------------------------------------------------------------------------- commands
def _cmd_scenarios(args: argparse.Namespace) -> int:
    from trajslam_bench.world.scenarios import get_scenario, scenario_names

    rows = [get_scenario(n) for n in scenario_names()]
    width = max(len(s.name) for s in rows)
    for s in rows:
        kind = "random" if s.randomized else "fixed "
        print(f"{s.name:<{width}}  v{s.version}  {kind}  {s.description}")
    return 0


def _cmd_tracks(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.report import format_tracks
    from trajslam_bench.bench.tracks import tracks

    print(format_tracks(tracks()))
    return 0


def _cmd_agents(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.report import format_agents
    from trajslam_bench.registry import agent_specs

    print(format_agents(agent_specs(args.level)))
    return 0


def _cmd_zoo_hyperparams(args: argparse.Namespace) -> int:
    from trajslam_bench.zoo import hyperparams_path

    print(hyperparams_path(args.algo))
    return 0


def _cmd_arena(args: argparse.Namespace) -> int:
    from trajslam_bench.render.arena_files import write_arena

    if args.output is None and args.png is None:
        raise ValueError("nothing to do; give -o FILE.xml and/or --png FILE.png")
    if (args.scenario is None) == (args.from_map is None):
        raise ValueError("give a scenario or --from-map MAP.yaml (one of them)")
    if args.scale is not None and args.from_map is None:
        raise ValueError("--scale applies to --from-map MAP.yaml")
    scenario = args.scenario
    if args.from_map is not None:
        import time
        from pathlib import Path

        from trajslam_bench.world.polygon_map import POLYGON_SUFFIXES, polygon_scenario
        from trajslam_bench.world.ros_map import map_scenario

        t0 = time.perf_counter()
        if Path(args.from_map).suffix.lower() in POLYGON_SUFFIXES:
            scenario = polygon_scenario(args.from_map, scale=args.scale)
        else:
            scenario = map_scenario(args.from_map, scale=args.scale)
        arena = scenario.make(args.seed)
        x0, y0, x1, y1 = arena.bounds
        print(f"imported {args.from_map} in {time.perf_counter() - t0:.2f} s: {scenario.description}, "
              f"{x1 - x0:.2f} m x {y1 - y0:.2f} m, {len(arena.boxes)} wall boxes, {len(arena.landmarks)} "
              f"landmarks, boundary of {len(arena.boundary)} vertices")
    for line in write_arena(scenario, args.seed, args.output, args.png, args.rays, args.resolution, args.range):
        print(line)
    return 0


def _check_backend(args: argparse.Namespace) -> None:
    if args.ray_address is not None and args.backend != "ray":
        raise ValueError("--ray-address needs --backend ray")


def _cmd_run(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.scenario_run import TABLE_LEGEND, run_scenario, summary_table
    from trajslam_bench.envs.episode import EpisodeConfig

    _check_backend(args)
    config = EpisodeConfig(scenario=args.scenario, noise=args.noise, filter_noise=args.filter_noise,
                           n_trajectories=args.trajectories, trajectory=args.trajectory,
                           known_correspondence=args.known_correspondence)
    try:
        # the level under test names the JSON's agent and partner: the low level unless only --high was given
        level = args.level or ("high" if args.low is None and args.high not in (None, "fixed") else "low")
        records, _ = run_scenario(config, args.high, args.low or "shortest-path", args.seeds, args.episodes,
                                  args.json, args.trace, args.render, progress=not args.quiet, backend=args.backend,
                                  ray_address=args.ray_address, level=level)
    except KeyboardInterrupt as exc:
        records = getattr(exc, "records", [])
        if records:
            print(summary_table(records))
            print(TABLE_LEGEND)
        kept = f"; {args.json} holds them" if args.json and records else ""
        print(f"trajslam-bench: interrupted after {len(records)} finished episode(s){kept}", file=sys.stderr)
        return 130
    print(summary_table(records))
    print(TABLE_LEGEND)
    failed = [r for r in records if r.status != "ok"]
    if failed:
        print(f"{len(failed)} episode(s) failed; first: seed {failed[0].seed} episode {failed[0].episode}: "
              f"{failed[0].error}", file=sys.stderr)
    from trajslam_bench.bench.scenario_run import run_json_paths

    for option, path in (("render", args.render), ("json", args.json), ("trace", args.trace)):
        if path is not None:
            print(f"wrote {', '.join(map(str, run_json_paths(path))) if option == 'json' else path}")
    return 0


# harness.DECISION_TIMEOUT_S, spelled out so that building the parser does not import the harness
_DECISION_TIMEOUT_S = 120.0

EXIT_EPISODES_FAILED = 3
"""``leaderboard``'s exit status when it wrote the leaderboard but some episodes failed."""


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.leaderboard import run_leaderboard
    from trajslam_bench.bench.outputs import check_output_dir

    check_output_dir(args.out, "--out")
    _check_backend(args)
    try:
        records = run_leaderboard(args.tracks, args.agents, args.episodes, args.out, args.workers,
                                  resume=not args.fresh, pictures=not args.no_pictures, progress=not args.quiet,
                                  backend=args.backend, ray_address=args.ray_address,
                                  decision_timeout=args.decision_timeout or None,
                                  episode_timeout=args.episode_timeout or None)
    except KeyboardInterrupt:
        print(f"trajslam-bench: interrupted; every finished episode is kept in {args.out}/.cache/ and the next "
              f"run resumes from there", file=sys.stderr)
        return 130
    failed = [r for r in records if r.status != "ok"]
    print(f"wrote the leaderboard of {len(records)} episodes to {args.out}/" +
          (f" ({len(failed)} failed)" if failed else ""))
    if not failed:
        return 0
    by_agent: dict[tuple, list] = {}
    for r in failed:
        by_agent.setdefault((r.track, r.high, r.low), []).append(r)
    for (track, high, low), rs in sorted(by_agent.items()):
        first = (rs[0].error or "").strip().splitlines()[0] if rs[0].error else "no reason recorded"
        print(f"trajslam-bench: {track} (high {high}, low {low}): {len(rs)} episode(s) failed; first: seed "
              f"{rs[0].seed} episode {rs[0].episode}: {first}", file=sys.stderr)
    return EXIT_EPISODES_FAILED


def _cmd_verify(args: argparse.Namespace) -> int:
    import json

    from trajslam_bench.bench.outputs import atomic_write_text, check_output
    from trajslam_bench.bench.verify import format_report, verify_leaderboard

    if args.json:
        check_output(args.json, "--json", (".json",))
    report = verify_leaderboard(args.folder, args.sample, args.workers, min_match=args.min_match,
                                progress=not args.quiet)
    print(format_report(report, verbose=args.verbose))
    if args.json:
        atomic_write_text(args.json, json.dumps(report.as_dict(), indent=1, allow_nan=False))
        print(f"wrote {args.json}")
    return 0 if report.passed else 1


def _cmd_register(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.register import register_checkpoint

    path = register_checkpoint(args.name, args.level, args.checkpoint, algo=args.algo, out=args.out,
                               description=args.description, overwrite=args.overwrite,
                               trust_pickle=args.trust_pickle)
    from trajslam_bench.registry import BASELINES_ENV, baseline_dirs

    print(f"registered {args.level}-level agent {args.name!r}: {path}")
    searched = {d.resolve() for d in baseline_dirs()}
    if path.parent.parent.resolve() not in searched:
        print(f"note: {path.parent.parent} is not searched from here; run from its parent folder or set "
              f"{BASELINES_ENV}={path.parent.parent.resolve()}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from trajslam_bench.training.train import train_from_args

    if args.seeds is not None:
        return _train_sweep(args)
    if args.backend != "local" or args.ray_address:
        print("error: --backend and --ray-address apply to a sweep (--seeds)", file=sys.stderr)
        return 2
    result = train_from_args(args)
    print(f"trained the {args.level}-level agent {result.manifest.parent.name!r} for {result.steps} steps "
          f"({result.episodes} episodes, {result.wall_time_s / 60:.1f} min): {result.model}, {result.manifest}")
    return 0


def _train_sweep(args: argparse.Namespace) -> int:
    from trajslam_bench.training.sweep import sweep
    from trajslam_bench.training.train import config_from_args

    if args.ray_address and args.backend != "ray":
        print("error: --ray-address needs --backend ray", file=sys.stderr)
        return 2
    config = config_from_args(_with_seed(args, args.seeds[0]))
    try:
        result = sweep(config, args.seeds, backend=args.backend, address=args.ray_address, resume=args.resume,
                       progress=not args.quiet)
    except ImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for seed, run in sorted(result.runs.items()):
        print(f"seed {seed}: {run.steps} steps, {run.episodes} episodes, {run.wall_time_s / 60:.1f} min: {run.out}")
    print(f"sweep of {len(result.runs)} seeds: {result.summary_csv}, {result.curve}")
    return 0


def _with_seed(args: argparse.Namespace, seed: int) -> argparse.Namespace:
    """``args`` with another ``--seed`` (the sweep's runs differ only in it)."""
    return argparse.Namespace(**{**vars(args), "seed": seed})


def _cmd_consistency(args: argparse.Namespace) -> int:
    import json

    from trajslam_bench.bench.consistency import format_consistency, profile_consistency
    from trajslam_bench.bench.outputs import atomic_write_text, check_output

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

    from trajslam_bench.bench.outputs import IMAGE_SUFFIXES, atomic_write_text, check_output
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


# ---------------------------------------------------------------------------- parsing
def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError("give at least one seed")
    negative = [s for s in seeds if s < 0]
    if negative:
        raise argparse.ArgumentTypeError(f"seeds must be >= 0, got {negative[0]}")
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"seed {repeated[0]} is repeated (each seed defines the same episodes)")
    return seeds


def _floats(*sizes: int):
    """An argparse type: comma-separated numbers, as many as one of ``sizes``."""
    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
        if len(values) not in sizes:
            raise argparse.ArgumentTypeError(f"takes {' or '.join(map(str, sizes))} numbers, got {len(values)}")
        return values
    return parse


def _noise_matrix(text: str):
    """``var_a,var_b[,cov]`` as a 2 x 2 covariance."""
    import numpy as np

    v = _floats(2, 3)(text)
    c = v[2] if len(v) == 3 else 0.0
    return np.array([[v[0], c], [c, v[1]]])


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give at least one name")
    return names


def _agent_list(level: Level) -> str:
    try:
        from trajslam_bench.registry import agent_names

        return ", ".join(agent_names(level))
    except Exception:  # a broken plugin must not break --help
        return "see `trajslam-bench agents`"


def _backend_options(p: argparse.ArgumentParser, local: str) -> None:
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help=f"where episodes run: local ({local}; the default) or ray (Ray tasks on a local Ray "
                        "instance, or on the cluster of --ray-address; pip install \"trajslam-bench[ray]\")")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS",
                   help="the Ray cluster for --backend ray (default: $RAY_ADDRESS; without either, a local Ray "
                        "instance is started for the run)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``trajslam-bench``."""
    from trajslam_bench import __version__

    parser = argparse.ArgumentParser(prog="trajslam-bench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("scenarios", help="list the registered scenarios")
    p.set_defaults(func=_cmd_scenarios)
    p = sub.add_parser("tracks", help="list the benchmark tracks")
    p.set_defaults(func=_cmd_tracks)
    p = sub.add_parser("agents", help="list the registered agents with their metadata")
    p.add_argument("--level", choices=("high", "low"), help="only agents of this level")
    p.set_defaults(func=_cmd_agents)

    p = sub.add_parser("arena", help="write an arena's MJCF and/or a top-down picture")
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario name or path to an MJCF arena file (.xml or .mjcf) or a ROS map (.yaml)")
    p.add_argument("--from-map", metavar="MAP.yaml", default=None,
                   help="import a ROS map_server map (its YAML beside a PGM/PNG): walls, boundary and landmarks "
                        "from the occupancy image; or a HouseExpo-style room polygon (.json with \"verts\")")
    p.add_argument("--scale", type=float, default=None,
                   help="with --from-map: map metres to arena metres (default: the YAML's scale key, else 1.0; "
                        "0.1 turns a 20 m building into 2 m for the 0.6 m sensor)")
    p.add_argument("--seed", type=int, default=12, help="arena seed (default 12)")
    p.add_argument("-o", "--output", help="write the standalone MJCF here (.xml or .mjcf)")
    p.add_argument("--png", help="write a top-down picture here (.png, .jpg or .bmp)")
    p.add_argument("--rays", type=_positive, default=120, help="LIDAR rays (default 120)")
    p.add_argument("--resolution", type=float, default=3.0, help="LIDAR ray spacing in degrees (default 3)")
    p.add_argument("--range", type=float, default=0.6, help="LIDAR max range in m (default 0.6)")
    p.set_defaults(func=_cmd_arena)

    p = sub.add_parser("run", help="run and score the closed loop (any high-level + any low-level agent)")
    p.add_argument("scenario", nargs="?", default="wall-1", help="scenario name or MJCF path (default wall-1)")
    p.add_argument("--high", default=None,
                   help=f"high-level agent: fixed (the scenario's sensing sites), {_agent_list('high')} "
                        "(default: fixed where the scenario has sensing sites, else frontier)")
    p.add_argument("--low", default=None,
                   help=f"low-level agent: {_agent_list('low')} (default shortest-path)")
    p.add_argument("--level", choices=("high", "low"), default=None,
                   help="the level under test, whose agent is the 'agent' of --json and the other the 'partner' "
                        "(default: low, or high when only --high is given)")
    p.add_argument("--seeds", type=_seeds, default=list(TEST_SEEDS),
                   help="comma-separated protocol seeds, each >= 0 (default: the five test seeds "
                        f"{','.join(map(str, TEST_SEEDS))})")
    p.add_argument("--episodes", type=_positive, default=1, help="episodes per seed (default 1; the thesis used 20)")
    p.add_argument("--trajectories", type=_positive, default=10, help="trajectories per episode (default 10)")
    p.add_argument("--trajectory", choices=("bezier", "cubic"), default="bezier",
                   help="trajectory parameterisation (default bezier)")
    p.add_argument("--noise", default="thesis", help="simulated noise profile (default thesis)")
    p.add_argument("--filter-noise", default="calibrated", help="noise profile the filter assumes (default calibrated)")
    p.add_argument("--known-correspondence", action="store_true", help="give the filter the true landmark ids")
    p.add_argument("--json", help="write per-episode metrics here (.json; pandas.read_json reads it: one row per "
                   "episode), the run's settings to NAME.run.json and one row per trajectory to "
                   "NAME.trajectories.json, after every episode")
    p.add_argument("--trace", help="keep each episode's filter trace (.npz) in this folder")
    p.add_argument("--render", help="animate the first episode top-down (.gif, .mp4, or .png for its last frame)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _backend_options(p, "this process, with --trace and --render")
    _trust_option(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("leaderboard", help="score every registered agent on the tracks and write leaderboard/",
                       description="Score every registered agent on the tracks and write the leaderboard. Exit "
                                   "status: 0 every episode finished; 3 the leaderboard was written but some "
                                   "episodes failed (each agent's first reason is printed); 2 an error before "
                                   "scoring (another run holds --out, a contradicting store); 130 interrupted.")
    p.add_argument("--tracks", type=_names, default=None, help="comma-separated tracks (default: all)")
    p.add_argument("--agents", type=_names, default=None, help="comma-separated agents (default: all registered)")
    p.add_argument("--episodes", type=_positive, default=None, help="episodes per seed (default: each track's 20)")
    p.add_argument("--out", default="leaderboard", help="output folder (default ./leaderboard)")
    p.add_argument("--workers", type=_positive, default=None,
                   help="worker processes (default: the CPUs available); with --backend ray, the CPUs of the local "
                        "Ray instance")
    p.add_argument("--fresh", action="store_true", help="score every episode again instead of resuming")
    p.add_argument("--no-pictures", action="store_true", help="skip the picture of one episode per agent")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--decision-timeout", type=float, default=_DECISION_TIMEOUT_S, metavar="S",
                   help=f"seconds one call into an agent (build, reset, act) may take before its episode is "
                        f"recorded as failed (default {_DECISION_TIMEOUT_S:g}; 0: no limit)")
    p.add_argument("--episode-timeout", type=float, default=0.0, metavar="S",
                   help="seconds one episode may take before it is recorded as failed (default 0: no limit)")
    _backend_options(p, "a process pool of --workers")
    _trust_option(p)
    p.set_defaults(func=_cmd_leaderboard)

    p = sub.add_parser("verify", help="re-score a sample of a leaderboard's episodes here and compare them",
                       description="Re-score a stratified sample of a leaderboard's stored episodes (every track, "
                                   "agent and seed) on this machine. Each episode is exact, last-digits (every number "
                                   "within 1e-9 relative) or diverged (named, with the fields that differ); each "
                                   "track's mean is checked against the committed 95 % interval; the environment is "
                                   "compared with the leaderboard's manifest. Exits 1 when fewer than --min-match of "
                                   "the episodes match or a mean falls outside its interval.")
    p.add_argument("folder", nargs="?", default="leaderboard", help="the leaderboard folder (default ./leaderboard)")
    p.add_argument("--sample", type=_positive, default=100,
                   help="episodes to re-score (default 100; at or above the number stored: all)")
    p.add_argument("--min-match", type=float, default=0.99,
                   help="share of episodes that must be exact or last-digits (default 0.99)")
    p.add_argument("--workers", type=_positive, default=None, help="worker processes (default: the CPUs available)")
    p.add_argument("--json", help="write the report here (.json)")
    p.add_argument("--verbose", action="store_true", help="list every episode, not only the diverged ones")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_verify)

    p = sub.add_parser("register", help="make a trained Stable-Baselines3 model a baseline under baselines/")
    p.add_argument("name", help="the agent's name (as in --low NAME)")
    p.add_argument("--level", required=True, choices=("high", "low"), help="the level the model plays")
    p.add_argument("--checkpoint", required=True, help="the model's .zip (model.save(...))")
    p.add_argument("--algo", default="td3", choices=("td3", "sac", "ddpg", "ppo", "a2c"),
                   help="the algorithm that trained it (default td3)")
    p.add_argument("--description", default="", help="one line for listings and the leaderboard")
    p.add_argument("--out", default="baselines", help="baselines folder (default ./baselines, which the registry "
                   "searches when a command runs in this folder)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing baseline of that name")
    _trust_option(p)
    p.set_defaults(func=_cmd_register)

    p = sub.add_parser("train", help="train a TD3 agent of one level (Stable-Baselines3) with checkpoints and curves")
    p.add_argument("level", choices=("low", "high"), help="the level to train: low (trajectories) or high "
                   "(sensing locations)")
    p.add_argument("scenario", help="training scenario (see `trajslam-bench scenarios`)")
    p.add_argument("--steps", type=_positive, required=True, help="environment steps (decisions) to train for")
    p.add_argument("--seed", type=int, default=1, help="protocol seed whose episodes training plays (default 1, as "
                   "the thesis; never a test seed)")
    p.add_argument("--out", required=True, help="output folder: model.zip, manifest.json, curves, logs, checkpoints "
                   "(baselines/NAME-LEVEL makes it a baseline)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint "
                   "(same options; --steps may grow)")
    p.add_argument("--name", default="td3", help="the agent's registry name (default td3)")
    p.add_argument("--partner", default=None, help="agent at the other level (default nearest-landmark for low, "
                   "shortest-path for high)")
    p.add_argument("--reward", default=None, help="reward terms joined by '+': low c1, c2, rmse, obstacle (default "
                   "c2); high landmarks, new-landmarks, explored (default landmarks)")
    p.add_argument("--reward-weight", action="append", default=[], metavar="TERM=W",
                   help="weight of one reward term (repeatable; default 1 each)")
    p.add_argument("--collision-penalty", type=float, default=None, help="reward of a collision (default -2000 low, "
                   "-200 high; 0 turns it off)")
    p.add_argument("--obstacle-scale", type=float, default=0.05, help="length scale (m) of the obstacle term "
                   "(default 0.05)")
    p.add_argument("--n-envs", type=_positive, default=2, help="environments stepped in parallel, one process each "
                   "(default 2)")
    p.add_argument("--batch-size", type=_positive, default=256, help="minibatch size (default 256, Table 5.3)")
    p.add_argument("--gamma", type=float, default=0.99, help="discount (default 0.99, Table 5.3)")
    p.add_argument("--tau", type=float, default=0.005, help="target update rate (default 0.005, Table 5.3)")
    p.add_argument("--lr", type=float, default=0.0004375, help="learning rate (default 0.0004375, thesis 5.2)")
    p.add_argument("--learning-starts-episodes", type=int, default=50, help="episodes of random actions before "
                   "learning (default 50, Table 5.3)")
    p.add_argument("--policy-noise", type=float, default=0.2, help="target policy smoothing noise (default 0.2)")
    p.add_argument("--noise-clip", type=float, default=0.5, help="its clip (default 0.5)")
    p.add_argument("--policy-delay", type=_positive, default=2, help="critic updates per actor update (default 2)")
    p.add_argument("--action-noise", type=float, default=0.1, help="Gaussian exploration noise (default 0.1)")
    p.add_argument("--action-prior", type=float, default=0.0, help="weight of the actor's pull towards "
                   "--prior-action, scaled by mean |Q| as in TD3+BC (default 0: plain TD3)")
    p.add_argument("--prior-action", type=lambda t: [float(x) for x in t.split(",")], default=None,
                   help="the action the prior pulls towards, comma-separated (default zeros)")
    p.add_argument("--train-freq", type=_positive, default=1, help="steps per environment between gradient phases "
                   "(default 1)")
    p.add_argument("--gradient-steps", type=_positive, default=1, help="gradient steps per phase (default 1)")
    p.add_argument("--buffer-size", type=_positive, default=None, help="replay buffer size (default: --steps)")
    p.add_argument("--features-dim", type=_positive, default=128, help="width of the extractor's joining layer "
                   "(default 128)")
    p.add_argument("--net-arch", type=lambda t: [int(x) for x in t.split(",")], default=[128, 128],
                   help="hidden layers of the actor and critic heads (default 128,128)")
    p.add_argument("--separate-extractors", action="store_true", help="give actor and critic their own extractors "
                   "(default: the actor reads the critic's)")
    p.add_argument("--eval-every", type=_positive, default=2000, help="steps between held-out evaluations "
                   "(default 2000)")
    p.add_argument("--eval-episodes", type=_positive, default=10, help="episodes per evaluation (default 10)")
    p.add_argument("--eval-seed", type=int, default=7, help="protocol seed of the held-out episodes (default 7)")
    p.add_argument("--checkpoint-every", type=_positive, default=1000, help="steps between checkpoints "
                   "(default 1000)")
    p.add_argument("--threads", type=_positive, default=1, help="torch threads of the learner (default 1)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this much training wall time even "
                   "if --steps are not done (the manifest records the steps reached)")
    p.add_argument("--env-option", action="append", default=[], metavar="KEY=VALUE",
                   help="an EpisodeConfig field for the environments, e.g. n_trajectories=10 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--seeds", type=_seeds, default=None, help="a sweep: one run per training seed, comma-separated, "
                   "each into OUT/seed-S, summarised in OUT/sweep.csv and OUT/sweep.png (replaces --seed)")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="where a sweep's runs go: local "
                   "(one after the other) or ray (one Ray task per seed, n-envs CPUs each; pip install "
                   "\"trajslam-bench[ray]\")")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS", help="the Ray cluster of a sweep (default "
                   "$RAY_ADDRESS; without either, a local Ray instance is started)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("zoo-hyperparams", help="print the path of the packaged rl-baselines3-zoo hyper-parameter file",
                       description="Print the path of the rl-baselines3-zoo hyper-parameter file that ships with the "
                                   "package, for the zoo's --conf-file from any folder: python -m rl_zoo3.train "
                                   "--algo td3 --env trajslam_bench/LowLevel-v0 --gym-packages trajslam_bench "
                                   "--conf-file \"$(trajslam-bench zoo-hyperparams)\".")
    p.add_argument("--algo", default="td3", choices=("td3",), help="the algorithm (default td3)")
    p.set_defaults(func=_cmd_zoo_hyperparams)

    p = sub.add_parser("consistency", help="filter consistency (pose NEES, innovation NIS) per noise profile")
    p.add_argument("scenario", nargs="?", default="landmarks-15", help="scenario (default landmarks-15)")
    p.add_argument("--profiles", default="thesis,thesis-0.8,thesis-0.6,calibrated",
                   help="comma-separated noise profiles (default: all four)")
    p.add_argument("--seeds", type=_seeds, default=list(TEST_SEEDS), help="protocol seeds (default: the test seeds)")
    p.add_argument("--trajectories", type=_positive, default=10, help="trajectories per episode (default 10)")
    p.add_argument("--json", help="write the rows here (.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_consistency)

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
    p.add_argument("--linearization", choices=("standard", "fej"), default="standard",
                   help="standard EKF or first-estimates Jacobians (default standard)")
    p.add_argument("--known-correspondence", action="store_true",
                   help="associate by the measurements' id column instead of by Mahalanobis distance")
    p.add_argument("--association", choices=("nn", "exclusive", "jcbb"), default="exclusive",
                   help="without --known-correspondence: exclusive (default: one gated one-to-one assignment of a "
                        "stamp's measurements, so one reading never puts two on one landmark), nn (each measurement "
                        "on its own, nearest within the gate: what the benchmark's episodes use) or jcbb (joint "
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
    for name, command in sub.choices.items():
        if command.description is None and name in DESCRIPTIONS:
            command.description = DESCRIPTIONS[name]
    return parser


def _trust_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-pickle", action="store_true",
                   help="let learned agents whose checkpoint only unpickling can load run it (a pickle can run any "
                        "code: only for files you trust); without it such a checkpoint is refused")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``trajslam-bench`` console script."""
    args = build_parser().parse_args(argv)
    if getattr(args, "trust_pickle", False):
        # the workers, Ray's included, build the agents: they read it from the environment
        os.environ["TRAJSLAM_BENCH_TRUST_PICKLE"] = "1"
        print("trajslam-bench: warning: --trust-pickle: checkpoints that need unpickling will run code from their "
              "files", file=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("trajslam-bench: interrupted", file=sys.stderr)
        return 130
    except (ValueError, KeyError, RuntimeError, OSError, ImportError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"trajslam-bench: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
