"""The scoring sub-commands: ``run``, ``leaderboard``, ``verify`` and ``register``."""

from __future__ import annotations

import argparse
import json
import os
import sys

from trajslam_bench.cli.options import (_agent_list, _backend_options, _check_backend, _names, _positive, _seeds,
                                     _trust_option)
from trajslam_bench import DECISION_TIMEOUT_S, MAX_EPISODE_STEPS
from trajslam_bench.noise import ASSOCIATIONS, DEFAULT_ASSOCIATION, DEFAULT_FILTER_NOISE, DEFAULT_NOISE
from trajslam_bench.seeding import TEST_SEEDS


def _cmd_run(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.scenario_run import TABLE_LEGEND, RunInterrupted, run_scenario, summary_table
    from trajslam_bench.contract import PRESCRIBED
    from trajslam_bench.envs.episode import EpisodeConfig

    _check_backend(args)
    config = EpisodeConfig(scenario=args.scenario, noise=args.noise, filter_noise=args.filter_noise,
                           n_trajectories=args.trajectories, trajectory=args.trajectory,
                           known_correspondence=args.known_correspondence, association=args.association)
    try:
        # the level under test names the JSON's agent and partner: the low level unless only --high was given
        level = args.level or ("high" if args.low is None and args.high not in (None, PRESCRIBED) else "low")
        records, _ = run_scenario(config, args.high, args.low or "shortest-path", args.seeds, args.episodes,
                                  args.json, args.trace, args.render, progress=not args.quiet, backend=args.backend,
                                  ray_address=args.ray_address, level=level)
    except RunInterrupted as exc:
        records = exc.records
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



EXIT_EPISODES_FAILED = 3
"""``leaderboard``'s exit status when it wrote the leaderboard but some episodes failed."""


def _agent_memory(args: argparse.Namespace) -> None:
    if getattr(args, "agent_memory", None) is None:
        return
    if not args.agent_memory >= 0:
        raise SystemExit(f"trajslam-bench: --agent-memory must be >= 0 GiB, got {args.agent_memory:g}")
    from trajslam_bench.bench.agent_process import AGENT_MEMORY_ENV

    # the workers, Ray's included, start the agents' processes: they read it from the environment
    os.environ[AGENT_MEMORY_ENV] = repr(float(args.agent_memory))


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from trajslam_bench.bench.leaderboard import run_leaderboard
    from trajslam_bench.io import check_output_dir

    check_output_dir(args.out, "--out")
    _check_backend(args)
    _agent_memory(args)
    try:
        records = run_leaderboard(args.tracks, args.agents, args.episodes, args.out, args.workers,
                                  resume=not args.fresh, pictures=not args.no_pictures, progress=not args.quiet,
                                  backend=args.backend, ray_address=args.ray_address,
                                  decision_timeout=args.decision_timeout or None,
                                  episode_timeout=args.episode_timeout or None, seeds=args.seeds,
                                  from_records=args.from_records)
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
    from trajslam_bench.io import atomic_write_text, check_output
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
    from trajslam_bench.bench.register import register_checkpoint, training_manifest_beside

    training = args.training_manifest
    if training is None and (training := training_manifest_beside(args.checkpoint)) is not None:
        print(f"the training run's manifest: {training} (its grid view, action and command are kept)")
    path = register_checkpoint(args.name, args.level, args.checkpoint, algo=args.algo, out=args.out,
                               description=args.description, overwrite=args.overwrite,
                               trust_pickle=args.trust_pickle, training_manifest=training)
    from trajslam_bench.registry import BASELINES_ENV, baseline_dirs

    print(f"registered {args.level}-level agent {args.name!r}: {path}")
    searched = {d.resolve() for d in baseline_dirs()}
    if path.parent.parent.resolve() not in searched:
        print(f"note: {path.parent.parent} is not searched from here; run from its parent folder or set "
              f"{BASELINES_ENV}={path.parent.parent.resolve()}")
    return 0


def add_run(sub: argparse._SubParsersAction) -> None:
    """The ``run`` sub-command."""
    p = sub.add_parser("run", help="run and score the closed loop (any high-level + any low-level agent)")
    p.add_argument("scenario", nargs="?", default="wall-1", help="scenario name or MJCF path (default wall-1)")
    p.add_argument("--high", default=None,
                   help=f"high-level agent: {_agent_list('high')} (fixed: the scenario's sensing sites; "
                        "default: fixed where the scenario has them, else frontier)")
    p.add_argument("--low", default=None,
                   help=f"low-level agent: {_agent_list('low')} (default shortest-path)")
    p.add_argument("--level", choices=("high", "low"), default=None,
                   help="the level under test, whose agent is the 'agent' of --json and the other the 'partner' "
                        "(default: low, or high when only --high is given)")
    p.add_argument("--seeds", type=_seeds, default=list(TEST_SEEDS),
                   help="comma-separated protocol seeds, each >= 0 (default: the five test seeds "
                        f"{','.join(map(str, TEST_SEEDS))})")
    p.add_argument("--episodes", type=_positive, default=1, help="episodes per seed (default 1; the thesis used 20)")
    p.add_argument("--trajectories", type=_positive, default=MAX_EPISODE_STEPS,
                   help=f"trajectories per episode (default {MAX_EPISODE_STEPS})")
    p.add_argument("--trajectory", choices=("bezier", "cubic"), default="bezier",
                   help="trajectory parameterisation (default bezier)")
    p.add_argument("--noise", default=DEFAULT_NOISE, help=f"simulated noise profile (default {DEFAULT_NOISE})")
    p.add_argument("--filter-noise", default=DEFAULT_FILTER_NOISE,
                   help=f"noise profile the filter assumes (default {DEFAULT_FILTER_NOISE})")
    p.add_argument("--known-correspondence", action="store_true", help="give the filter the true landmark ids")
    p.add_argument("--association", choices=ASSOCIATIONS, default=DEFAULT_ASSOCIATION,
                   help=f"without --known-correspondence, how the filter pairs a tick's observations with its "
                        f"landmarks (default {DEFAULT_ASSOCIATION}: one-to-one per tick; nn: the thesis's nearest "
                        f"neighbour, each observation on its own)")
    p.add_argument("--json", help="write per-episode metrics here (.json; pandas.read_json reads it: one row per "
                   "episode), the run's settings to NAME.run.json and one row per trajectory to "
                   "NAME.trajectories.json, after every episode")
    p.add_argument("--trace", help="keep each episode's filter trace (.npz) in this folder")
    p.add_argument("--render", help="animate the first episode top-down (.gif, .mp4, or .png for its last frame)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _backend_options(p, "this process, with --trace and --render")
    _trust_option(p)
    p.set_defaults(func=_cmd_run)


def add_leaderboard(sub: argparse._SubParsersAction) -> None:
    """The ``leaderboard`` sub-command."""
    p = sub.add_parser("leaderboard", help="score every registered agent on the tracks and write leaderboard/",
                       description="Score every registered agent on the tracks and write the leaderboard. Exit "
                                   "status: 0 every episode finished; 3 the leaderboard was written but some "
                                   "episodes failed (each agent's first reason is printed); 2 an error before "
                                   "scoring (another run holds --out, a contradicting store); 130 interrupted.")
    p.add_argument("--tracks", type=_names, default=None,
                   help="comma-separated tracks, or an arena file's track as PATH:high / PATH:low (a map YAML, room "
                        "polygon JSON or MJCF arena; default: every registered track)")
    p.add_argument("--agents", type=_names, default=None, help="comma-separated agents (default: all registered)")
    p.add_argument("--episodes", type=_positive, default=None, help="episodes per seed (default: each track's 20)")
    p.add_argument("--seeds", type=_seeds, default=None,
                   help="comma-separated protocol seeds instead of the five test seeds (a held-out check: seeds "
                        "that are not test seeds, e.g. 7,8,9,10, to choose among trained agents)")
    p.add_argument("--out", default="leaderboard", help="output folder (default ./leaderboard)")
    p.add_argument("--workers", type=_positive, default=None,
                   help="worker processes (default: the CPUs available); with --backend ray, the CPUs of the local "
                        "Ray instance")
    p.add_argument("--fresh", action="store_true", help="score every episode again instead of resuming")
    p.add_argument("--from-records", metavar="FOLDER", default=None,
                   help="first take the episodes a leaderboard folder holds (its records.json.gz and manifest.json, "
                        "e.g. the committed leaderboard/) into --out's store, keyed by the track and agent versions "
                        "that scored them: only episodes of changed tracks or agents run again")
    p.add_argument("--no-pictures", action="store_true", help="skip the picture of one episode per agent")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--decision-timeout", type=float, default=DECISION_TIMEOUT_S, metavar="S",
                   help=f"seconds one call into an agent (build, reset, act) may take before its episode is "
                        f"recorded as failed (default {DECISION_TIMEOUT_S:g}; 0: no limit)")
    p.add_argument("--episode-timeout", type=float, default=0.0, metavar="S",
                   help="seconds one episode may take before it is recorded as failed (default 0: no limit)")
    p.add_argument("--agent-memory", type=float, default=None, metavar="GIB",
                   help="address space each agent under test may use in its own process before its episode is "
                        "recorded as failed (default 4; 0: no cap)")
    _backend_options(p, "a process pool of --workers")
    _trust_option(p)
    p.set_defaults(func=_cmd_leaderboard)


def add_verify(sub: argparse._SubParsersAction) -> None:
    """The ``verify`` sub-command."""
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


def add_register(sub: argparse._SubParsersAction) -> None:
    """The ``register`` sub-command."""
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
    p.add_argument("--training-manifest", default=None, help="the manifest.json of the training run that wrote the "
                   "checkpoint (default: the one beside it, when `trajslam-bench train` wrote it); its grid view, "
                   "action reading and command are checked and kept")
    _trust_option(p)
    p.set_defaults(func=_cmd_register)
