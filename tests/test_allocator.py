"""keep_freed_memory: glibc keeps the learner's large freed blocks, so allocating them again faults fewer pages."""

from __future__ import annotations

import subprocess
import sys

import pytest

_CHILD = """
import resource, sys
import torch as th
from trajslam_bench.training.allocator import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
grids = th.ones(256, 8, 72, 72, dtype=th.uint8)  # a batch of map observations
grids.float()
before = faults()
for _ in range(10):
    grids.float()  # 42 MB, above the 32 MB glibc's own threshold ever reaches
print(faults() - before)
"""


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _CHILD, mode], check=True, capture_output=True, text=True)
    return int(out.stdout.split()[-1])


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_large_blocks_are_reused_instead_of_faulted_in_again():
    default, kept = _faults("default"), _faults("keep")
    assert kept < default / 3, (default, kept)
