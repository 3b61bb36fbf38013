"""numba, where it is installed: the one place that decides whether the compiled kernels exist.

The filter's (:mod:`trajslam_bench.estimation.kernels`) and the mapper's
(:mod:`trajslam_bench.mapping.kernels`) kernels are compiled with it; without it
:data:`HAVE_NUMBA` is ``False`` and both fall back to their numpy / OpenCV paths.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["numba", "HAVE_NUMBA"]

# imported by name so that the module is typed as what it may be: absent (None)
numba: ModuleType | None
try:
    numba = importlib.import_module("numba")
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None

HAVE_NUMBA = numba is not None
