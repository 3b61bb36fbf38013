"""The software stack and the CPU that produced a set of numbers.

Every manifest the suite writes (the leaderboard's, ``run --json``'s, a training run's and
the ``pytest --benchmark`` JSON) carries :func:`environment_fingerprint`: the versions of
the packages that decide a score, and the CPU with the instruction-set level that numpy,
torch and numba dispatch to. :func:`fingerprint_differences` lists what differs between
two of them, which is what ``trajslam-bench verify`` prints before it re-scores.

The episodes of one stack are identical on any x86-64 CPU (the suite's numerics do not
depend on the kernel set: see the README's "Reproducing the leaderboard"); another stack
can differ in the last digits, and a last-digit difference can change a decision and so
an episode.
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["SCORE_PACKAGES", "CPU_VARIABLES", "environment_fingerprint", "fingerprint_differences", "cpu_model",
           "code_fingerprint"]

SCORE_PACKAGES = ("mujoco", "numpy", "scipy", "numba", "llvmlite", "opencv-python-headless", "torch",
                  "stable-baselines3", "gymnasium", "filterpy", "shapely", "dm-control", "rliable",
                  "pytest-benchmark")
"""Distributions whose version can change a score (or, for pytest-benchmark, the plugin's API)."""

CPU_VARIABLES = ("ATEN_CPU_CAPABILITY", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "NUMBA_CPU_NAME",
                 "NUMBA_CPU_FEATURES", "MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS", "OPENBLAS_CORETYPE",
                 "OPENBLAS_L2_SIZE")
"""Environment variables that choose which kernels the numeric libraries run."""


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what :mod:`platform` says)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith(("model name", "hardware", "cpu model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _numpy_dispatch() -> str | None:
    """The highest SIMD target numpy dispatches to on this CPU (``X86_V3`` = AVX2 + FMA)."""
    try:
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy 1.x
        try:
            from numpy.core._multiarray_umath import (  # type: ignore[no-redef]
                __cpu_baseline__, __cpu_dispatch__, __cpu_features__)
        except ImportError:
            return None
    enabled = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    return enabled[-1] if enabled else (__cpu_baseline__[-1] if __cpu_baseline__ else "baseline")


def _torch_capability() -> str | None:
    try:
        import torch
    except ImportError:
        return None
    try:
        return str(torch.backends.cpu.get_cpu_capability())
    except AttributeError:
        return None


def _numba_cpu() -> str | None:
    try:
        import numba
        from llvmlite import binding
    except ImportError:
        return None
    # numba.config sets CPU_NAME at import (from NUMBA_CPU_NAME)
    return numba.config.CPU_NAME or binding.get_host_cpu_name()


def environment_fingerprint() -> dict[str, Any]:
    """The stack and the CPU of this process, as plain JSON.

    Keys: ``python``, ``platform``, ``packages`` (distribution -> version, ``None`` when
    not installed), ``cpu`` (``model``, ``machine``, ``numpy_dispatch``,
    ``torch_capability``, ``numba_cpu``) and ``variables`` (the kernel-choosing
    environment variables that are set).
    """
    return {
        "python": platform.python_version(),
        "implementation": sys.implementation.name,
        "platform": f"{platform.system()}-{platform.machine()}",
        "packages": {name: _version(name) for name in SCORE_PACKAGES},
        "cpu": {"model": cpu_model(), "machine": platform.machine(), "numpy_dispatch": _numpy_dispatch(),
                "torch_capability": _torch_capability(), "numba_cpu": _numba_cpu()},
        "variables": {k: os.environ[k] for k in CPU_VARIABLES if k in os.environ},
    }


def fingerprint_differences(recorded: dict | None, current: dict | None) -> list[str]:
    """What differs between two fingerprints, one line each (``[]`` when they agree).

    A missing ``recorded`` fingerprint (a manifest written before the suite recorded one)
    is one line saying so.
    """
    if not recorded:
        return ["the recorded manifest has no environment fingerprint (written by an older trajslam-bench)"]
    current = current or {}
    out = []

    def walk(a: Any, b: Any, path: str) -> None:
        if isinstance(a, dict) or isinstance(b, dict):
            a, b = a if isinstance(a, dict) else {}, b if isinstance(b, dict) else {}
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        elif a != b:
            out.append(f"{path}: {a if a is not None else 'unset'} recorded, {b if b is not None else 'unset'} here")

    walk(recorded, current, "")
    return out


_FINGERPRINT: str | None = None


def code_fingerprint() -> str:
    """SHA-256 prefix of the package's Python sources and assets (what decides the numbers).

    Two processes that give the same one run the same code: a Ray worker and its driver, an
    agent's process and the worker that started it.
    """
    global _FINGERPRINT
    if _FINGERPRINT is None:
        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        for path in sorted(p for pattern in ("**/*.py", "mjcf/*.xml") for p in root.glob(pattern)):
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
        _FINGERPRINT = h.hexdigest()[:16]
    return _FINGERPRINT
