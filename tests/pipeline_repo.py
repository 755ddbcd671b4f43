"""A throw-away copy of the project as its own git + DVC repo, for pipeline tests and benchmarks."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping

import yaml

ROOT = Path(__file__).resolve().parents[1]

STAGE_RAN = re.compile(r"Running stage '([^']+)'")
"""what ``dvc repro`` prints for each stage it runs"""


def stages_ran(output: str) -> set[str]:
    """The stages a ``dvc repro`` output says it ran."""
    return set(STAGE_RAN.findall(output))


def run_in(cmd: list[str], cwd: Path, env: Mapping[str, str], timeout: float | None = None) -> str:
    """Run ``cmd`` in ``cwd``; return its stdout + stderr, or raise with the output's tail if it fails."""
    p = subprocess.run(cmd, cwd=cwd, env=dict(env), capture_output=True, text=True, timeout=timeout)
    out = p.stdout + p.stderr
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {cwd}:\n{out[-4000:]}")
    return out


def make_pipeline_repo(dest: Path, params: Mapping[str, Any]) -> dict[str, str]:
    """Copy the pipeline's files into ``dest`` with ``params`` as its params.yaml, ``git init`` and
    ``dvc init`` it, commit, and return the environment to run ``dvc`` in it with."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("dvc.yaml", "pyproject.toml", ".gitignore"):
        shutil.copy(ROOT / name, dest / name)
    for name in ("stages", "gcpo", "benchmarks"):
        shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)
    (dest / "params.yaml").write_text(yaml.safe_dump(dict(params), sort_keys=False))
    env = dict(os.environ, DVC_NO_ANALYTICS="1", PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    for cmd in (["git", "init", "-q"], ["git", "config", "user.email", "ci@gcpo"], ["git", "config", "user.name", "ci"],
                ["dvc", "init", "-q", "-f"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):  # fmt: skip
        run_in(cmd, dest, env)
    return env
