"""The ``train`` sub-command: one TD3 run, or a sweep over training seeds."""

from __future__ import annotations

import argparse
import sys

from trajslam_bench.cli.options import _positive, _seeds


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
    """The ``train`` sub-command."""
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
