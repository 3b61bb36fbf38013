"""The ``train`` sub-command: one TD3 run, or a sweep over training seeds."""

from __future__ import annotations

import argparse
import sys

from trajslam_bench.cli.options import _names, _positive, _seeds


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


def _cmd_select(args: argparse.Namespace) -> int:
    from trajslam_bench.agents.sb3_policy import CheckpointError
    from trajslam_bench.io import check_output_dir
    from trajslam_bench.training.selection import candidates_from, select

    check_output_dir(args.out, "--out")
    try:
        candidates = candidates_from(args.runs, best=args.best)
        result = select(candidates, level=args.level, tracks=args.tracks, seeds=args.seeds, episodes=args.episodes,
                        references=args.references, out=args.out, workers=args.workers, progress=not args.quiet,
                        on_registered=lambda c, m: print(f"candidate {c.name}: {c.checkpoint}"
                                                         + ("" if c.training_manifest else " (no training manifest)")))
    except (FileNotFoundError, ValueError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"trajslam-bench: interrupted; every finished episode is kept in {args.out}/.cache/ and the next "
              f"select resumes from there", file=sys.stderr)
        return 130
    print(result.table())
    print(f"chosen: {result.chosen} ({result.checkpoints[result.chosen]}); {result.wins_line(result.chosen)}")
    print(f"wrote {args.out}/selection.md and {args.out}/selection.json")
    return 0


def add_select(sub: argparse._SubParsersAction) -> None:
    """The ``select`` sub-command: rank trained runs on held-out seeds."""
    from trajslam_bench.training.selection import SELECTION_EPISODES, SELECTION_SEEDS

    p = sub.add_parser("select", help="rank trained runs on held-out seeds (never the test seeds) beside the classic "
                       "planner, and name the one to ship",
                       description="Score each run's model on every track of its level over held-out protocol seeds, "
                                   "beside reference agents, and rank the runs: high level, by the mean over the "
                                   "tracks of each track's mean coverage; low level, by the mean ratio of each track's "
                                   "landmark RMSE to the first reference's, among the runs that finished every "
                                   "episode and collided in at most 1 % of them. "
                                   "Writes OUT/selection.md, OUT/selection.json and the held-out leaderboard pages; "
                                   "a repeated run resumes from OUT's store.")
    p.add_argument("runs", nargs="+", metavar="RUN", help="a run folder of `trajslam-bench train` (its model.zip), "
                   "or a checkpoint .zip, optionally as NAME=PATH")
    p.add_argument("--best", action="store_true", help="also rank each run folder's best_model.zip (as NAME-best)")
    p.add_argument("--level", choices=("high", "low"), default=None,
                   help="the candidates' level (default: the one their training manifests name)")
    p.add_argument("--tracks", type=_names, default=None, help="comma-separated tracks (default: every track of the "
                   "level)")
    p.add_argument("--seeds", type=_seeds, default=list(SELECTION_SEEDS),
                   help=f"held-out protocol seeds, none a test seed (default {','.join(map(str, SELECTION_SEEDS))})")
    p.add_argument("--episodes", type=_positive, default=SELECTION_EPISODES,
                   help=f"episodes per seed (default {SELECTION_EPISODES})")
    p.add_argument("--references", type=_names, default=None,
                   help="comma-separated agents scored beside them (default: frontier for the high level, "
                        "shortest-path for the low; the shipped td3 is one more)")
    p.add_argument("--out", default="selection", help="output folder (default ./selection)")
    p.add_argument("--workers", type=_positive, default=None, help="worker processes (default: the CPUs available)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_select)


def add_train(sub: argparse._SubParsersAction) -> None:
    """The ``train`` sub-command: one option per :class:`TrainConfig` field, and the run's own."""
    from trajslam_bench.training.config import TrainConfig
    from trajslam_bench.training.options import add_arguments

    p = sub.add_parser("train", help="train a TD3 agent of one level (Stable-Baselines3) with checkpoints and curves")
    add_arguments(p, TrainConfig)
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint "
                   "(same options; --steps may grow)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--seeds", type=_seeds, default=None, help="a sweep: one run per training seed, comma-separated, "
                   "each into OUT/seed-S, summarised in OUT/sweep.csv and OUT/sweep.png (replaces --seed)")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="where a sweep's runs go: local "
                   "(one after the other) or ray (one Ray task per seed, n-envs CPUs each; pip install "
                   "\"trajslam-bench[ray]\")")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS", help="the Ray cluster of a sweep (default "
                   "$RAY_ADDRESS; without either, a local Ray instance is started)")
    p.set_defaults(func=_cmd_train)
