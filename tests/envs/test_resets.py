"""Resets neither leak descriptors nor memory (the FlyCraft reference leaks 2 fds per reset).

Runs the benchmark that measures it (``benchmarks/reset_leaks.py``) as a command, its record not kept.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_many_resets_leave_fds_and_memory_flat():
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "reset_leaks.py"), "--resets", "2000", "--no-save"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)["result"]
    print(out)
    assert out["fd_growth"] == 0
    assert out["rss_growth_mib"] < 5.0
