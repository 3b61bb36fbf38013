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

Each sub-command's parser and handler live in a module of this package: ``catalog`` (listings, ``arena``),
``scoring`` (``run``, ``leaderboard``, ``verify``, ``register``), ``training`` (``train``) and ``filtering``
(``consistency``, ``filter``); ``options`` holds the argument types they share.
"""

from __future__ import annotations

import argparse
import os
import sys

from trajslam_bench.cli.catalog import add_arena, add_listings, add_zoo_hyperparams
from trajslam_bench.cli.filtering import add_consistency, add_filter
from trajslam_bench.cli.scoring import (EXIT_EPISODES_FAILED, add_leaderboard, add_register, add_run,
                                     add_verify)
from trajslam_bench.cli.training import add_select, add_train

__all__ = ["main", "build_parser", "EXIT_EPISODES_FAILED"]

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
    "consistency": "Run episodes with each noise profile's filter (by default one episode on each of the "
                   "consistency seeds, neither test seeds nor seeds the noise was fitted on) and print the pose "
                   "NEES and the innovation NIS: their means with a bootstrap interval over episodes, and the "
                   "share of samples inside chi-square's 95 % interval.",
}



def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``trajslam-bench``."""
    from trajslam_bench import __version__

    parser = argparse.ArgumentParser(prog="trajslam-bench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_listings(sub)
    add_arena(sub)
    add_run(sub)
    add_leaderboard(sub)
    add_verify(sub)
    add_register(sub)
    add_train(sub)
    add_select(sub)
    add_zoo_hyperparams(sub)
    add_consistency(sub)
    add_filter(sub)
    for name, command in sub.choices.items():
        if command.description is None and name in DESCRIPTIONS:
            command.description = DESCRIPTIONS[name]
    return parser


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
