"""The package type-checks clean under the settings of ``[tool.mypy]``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mypy_finds_nothing_in_the_package():
    pytest.importorskip("mypy", reason="mypy is not installed (pip install mypy, or the test extra)")
    proc = subprocess.run([sys.executable, "-m", "mypy", "--config-file", "pyproject.toml", "trajslam_bench"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-1000:]
    assert "Success: no issues found" in proc.stdout, proc.stdout[-3000:]
