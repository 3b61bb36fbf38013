"""The listing sub-commands (``scenarios``, ``tracks``, ``agents``, ``zoo-hyperparams``) and ``arena``."""

from __future__ import annotations

import argparse

from trajslam_bench.cli.options import _positive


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


def add_listings(sub: argparse._SubParsersAction) -> None:
    """The ``scenarios``, ``tracks`` and ``agents`` sub-commands."""
    p = sub.add_parser("scenarios", help="list the registered scenarios")
    p.set_defaults(func=_cmd_scenarios)
    p = sub.add_parser("tracks", help="list the benchmark tracks")
    p.set_defaults(func=_cmd_tracks)
    p = sub.add_parser("agents", help="list the registered agents with their metadata")
    p.add_argument("--level", choices=("high", "low"), help="only agents of this level")
    p.set_defaults(func=_cmd_agents)



def add_arena(sub: argparse._SubParsersAction) -> None:
    """The ``arena`` sub-command."""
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


def add_zoo_hyperparams(sub: argparse._SubParsersAction) -> None:
    """The ``zoo-hyperparams`` sub-command."""
    p = sub.add_parser("zoo-hyperparams", help="print the path of the packaged rl-baselines3-zoo hyper-parameter file",
                       description="Print the path of the rl-baselines3-zoo hyper-parameter file that ships with the "
                                   "package, for the zoo's --conf-file from any folder: python -m rl_zoo3.train "
                                   "--algo td3 --env trajslam_bench/LowLevel-v0 --gym-packages trajslam_bench "
                                   "--conf-file \"$(trajslam-bench zoo-hyperparams)\".")
    p.add_argument("--algo", default="td3", choices=("td3",), help="the algorithm (default td3)")
    p.set_defaults(func=_cmd_zoo_hyperparams)
