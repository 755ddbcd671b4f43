"""A stage's parallel jobs (one spawn process per seed, gcpo.compute.run_jobs) end with the stage,
however the stage ends: a SIGTERM or SIGKILL skips its clean-up, and the jobs must not train on."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def sleeper(pid_file: str, seconds: float) -> None:
    """A job: say who it is, then sleep."""
    Path(pid_file).write_text(str(os.getpid()))
    time.sleep(seconds)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie has ended: its parent is gone, init reaps it
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return True


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_job_processes_end_when_the_stage_process_is_killed(tmp_path, sig):
    files = [tmp_path / f"job{i}.pid" for i in range(2)]
    jobs = ", ".join(f"{{'pid_file': {str(f)!r}, 'seconds': 120}}" for f in files)
    code = ("from gcpo.compute import run_jobs; from tests.test_job_cleanup import sleeper; "
            f"run_jobs(sleeper, [{jobs}], n_workers=2)")  # fmt: skip
    stage = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while not all(f.exists() and f.read_text() for f in files):
            assert stage.poll() is None and time.monotonic() < deadline, "the jobs did not start"
            time.sleep(0.2)
        pids = [int(f.read_text()) for f in files]
        assert all(_alive(p) for p in pids)
        stage.send_signal(sig)
        stage.wait(timeout=30)
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in pids if _alive(p)], "a job outlived its stage"
    finally:
        stage.kill()
        for f in files:
            if f.exists() and f.read_text():
                try:
                    os.kill(int(f.read_text()), signal.SIGKILL)
                except ProcessLookupError:
                    pass
