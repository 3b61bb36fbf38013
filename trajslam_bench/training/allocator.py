"""Keep the learner's large freed blocks for reuse: :func:`keep_freed_memory`.

A gradient step allocates and frees tensors of tens of megabytes (a batch of 256 map
observations, eight 72 x 72 channels in float32, is 42 MB). glibc's ``malloc`` serves blocks
above its mmap threshold, which it never raises past 32 MB on its own, from fresh pages and
returns them on ``free``, so every step faults those pages in again; with the threshold and
the trim threshold raised, the freed blocks stay in the heap and the next step reuses them.
The numbers computed do not change, only where the memory comes from.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD = -1  # glibc's <malloc.h>
_M_MMAP_THRESHOLD = -3


def keep_freed_memory(limit: int = 1 << 30) -> bool:
    """Serve blocks up to ``limit`` bytes from the heap and keep freed ones there (glibc's ``mallopt``).

    Returns whether both settings took: ``False`` where the C library is not glibc (macOS,
    musl), where nothing changes. The process's resident memory then stays near its peak.
    """
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    limit = int(min(limit, 2**31 - 1))
    return bool(mallopt(_M_MMAP_THRESHOLD, limit)) and bool(mallopt(_M_TRIM_THRESHOLD, limit))
