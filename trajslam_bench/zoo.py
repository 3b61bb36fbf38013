"""rl-baselines3-zoo on the suite's environments, from any folder.

* :func:`hyperparams_path`: the packaged hyper-parameter file (``--conf-file``), found with
  :mod:`importlib.resources`, so it works wherever the package is installed;
  ``trajslam-bench zoo-hyperparams`` prints it.
* ``--conf-file trajslam_bench.zoo``: the zoo also reads hyper-parameters from a module's
  ``hyperparams`` attribute; this module's is the same file, parsed.
* ``python -m trajslam_bench.zoo SCRIPT ARGS...``: runs ``python -m rl_zoo3.SCRIPT ARGS...``
  (``train``, ``enjoy``, ``record_video``, ...) after registering the environments. The
  zoo's ``record_video`` has no ``--gym-packages`` option and looks the environment up in
  Gymnasium's registry before it builds it, so without this it fails with
  ``KeyError: 'trajslam_bench/LowLevel-v0'``.

::

    python -m rl_zoo3.train --algo td3 --env trajslam_bench/LowLevel-v0 --gym-packages trajslam_bench \\
        --conf-file trajslam_bench.zoo
    python -m trajslam_bench.zoo enjoy --algo td3 --env trajslam_bench/LowLevel-v0 -f logs --no-render
    python -m trajslam_bench.zoo record_video --algo td3 --env trajslam_bench/LowLevel-v0 -f logs -n 20
"""

from __future__ import annotations

import runpy
import sys
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["hyperparams_path", "load_hyperparams", "main"]


def hyperparams_path(algo: str = "td3") -> Path:
    """The packaged rl-baselines3-zoo hyper-parameter file of ``algo`` (``td3.yml``).

    Raises:
        FileNotFoundError: the package ships no file for ``algo``.
    """
    ref = resources.files("trajslam_bench") / "training" / "hyperparams" / f"{algo}.yml"
    path = Path(str(ref))
    if not path.is_file():
        raise FileNotFoundError(f"no rl-baselines3-zoo hyper-parameters for {algo!r} in trajslam_bench ({path})")
    return path


def load_hyperparams(algo: str = "td3") -> dict[str, Any]:
    """The hyper-parameters of :func:`hyperparams_path`, parsed: ``{env_id: {name: value}}``."""
    import yaml

    return yaml.safe_load(hyperparams_path(algo).read_text())


def __getattr__(name: str) -> Any:
    # the zoo reads ``--conf-file MODULE`` as ``import_module(MODULE).hyperparams``
    if name == "hyperparams":
        return load_hyperparams("td3")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main(argv: list[str] | None = None) -> int:
    """``python -m trajslam_bench.zoo SCRIPT ARGS...``: ``rl_zoo3.SCRIPT`` with the environments registered."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    script, rest = argv[0], argv[1:]
    if script == "hyperparams":
        print(hyperparams_path(*rest[:1]))
        return 0
    import trajslam_bench  # noqa: F401  (registers the environments)

    module = f"rl_zoo3.{script.replace('-', '_')}"
    saved = sys.argv
    sys.argv = [module, *rest]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
