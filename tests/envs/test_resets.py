"""Resets neither leak descriptors nor memory (the FlyCraft reference leaks 2 fds per reset)."""

import pytest

from benchmarks.reset_leaks import measure


@pytest.mark.slow
def test_many_resets_leave_fds_and_memory_flat():
    out = measure(2000)
    print(out)
    assert out["fd_growth"] == 0
    assert out["rss_growth_mib"] < 5.0
