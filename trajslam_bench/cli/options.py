"""Argument types and options shared by several sub-commands."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from trajslam_bench.training.options import positive

_positive = positive  # one whole-number parser for every command

if TYPE_CHECKING:  # the package itself is imported late, to keep --help fast
    from trajslam_bench.contract import Level


def _seeds(text: str) -> list[int]:
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",")):
            first, dash, last = part.partition("-")
            if dash and first.strip():  # an inclusive range A-B
                lo, hi = int(first), int(last)
                if hi < lo:
                    raise argparse.ArgumentTypeError(f"seed range {part!r} ends before it starts")
                seeds.extend(range(lo, hi + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers or ranges A-B, "
                                         f"got {text!r}") from None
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


def _trust_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-pickle", action="store_true",
                   help="let learned agents whose checkpoint only unpickling can load run it (a pickle can run any "
                        "code: only for files you trust); without it such a checkpoint is refused")


def _check_backend(args: argparse.Namespace) -> None:
    if args.ray_address is not None and args.backend != "ray":
        raise ValueError("--ray-address needs --backend ray")

