"""The ``trajslam-bench`` command line.

Sub-commands:

* ``scenarios``: list the registered scenarios;
* ``arena SCENARIO --seed N [-o arena.xml] [--png top.png]``: write the standalone MJCF of
  one arena and/or its top-down picture.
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
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``trajslam-bench`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        print(f"trajslam-bench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
