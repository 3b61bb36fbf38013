"""The ``train`` sub-command: one TD3 run, or a sweep over training seeds."""

from __future__ import annotations

import argparse
import sys

from trajslam_bench.cli.options import _seeds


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
