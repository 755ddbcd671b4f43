"""A throw-away copy of the project as its own git + DVC repo, and the tiny params that run in it.

:func:`make_pipeline_repo` copies this checkout's pipeline (``dvc.yaml``, ``stages/``, ``gcpo/``,
...) into a folder with the given params as its ``params.yaml``, makes it a git + DVC repo and
commits: ``dvc repro`` there runs the whole pipeline on those params without touching this
checkout's ``models/``, ``data/`` or DVC cache. The pipeline test (``tests/test_pipeline.py``) and
the ablation-cost benchmark (``benchmarks/ablation_cost.py``) work in one. :data:`TINY` is a
params override that runs the whole pipeline in a few minutes on the easy goal space
(``tiny_params(params)``); the tests and ``ablation_cost.py --tiny`` use it.

It copies the checkout this package is imported from (an editable install: ``pip install -e .``);
from an installed wheel there is no pipeline to copy and it says so.
"""

from __future__ import annotations

import copy
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping

__all__ = [
    "PROJECT", "TASK_TINY", "TINY", "make_pipeline_repo", "override", "run_in", "stages_ran", "tiny_params",
]

PROJECT = Path(__file__).resolve().parents[1]
"""the checkout this package is imported from"""

COPIED_FILES = ("dvc.yaml", "pyproject.toml", ".gitignore")
COPIED_DIRS = ("stages", "gcpo", "benchmarks")

STAGE_RAN = re.compile(r"Running stage '([^']+)'")
"""what ``dvc repro`` prints for each stage it runs"""

TINY: dict[str, Any] = {
    "seeds": [0],
    "env": {"goal_space": "easy"},
    "collect_demos": {
        "goal_space": "easy",
        "demonstrator": "classic",
        "grid": {"v": [150, 250, 50], "mu": [-10, 10, 10], "chi": [-30, 30, 30]},
        "max_episode_steps": 400,
        "n_workers": 1,
        "chunk_size": 16,
    },
    "refine_demos": {
        "iterations": 1,
        "bc": {"epochs": 2},
        "warmup": {"max_steps": 2048, "n_envs": 4, "n_steps": 256, "batch_size": 512},
        "n_workers": 1,
        "chunk_size": 16,
        "ppo": {"total_steps": 1024, "n_envs": 4, "n_steps": 256, "batch_size": 512},
        "eval_goals": 8,
    },
    "pretrain_bc": {"epochs": 3, "eval_goals": 8},
    "warmup_value": {"max_steps": 2048, "n_envs": 4, "n_steps": 256, "batch_size": 512},
    "train_gcpo": {
        "ppo": {"total_steps": 2048, "n_envs": 4, "n_steps": 256, "batch_size": 512},
        "curriculum": {"n_eval_goals": 8, "eval_freq": 1024},
    },
    "train_sac_her_mega": {"total_steps": 1000, "n_envs": 2, "learning_starts": 100, "batch_size": 64},
    "evaluate": {"n_goals": 8, "n_envs": 8},
}
"""a params override: the whole pipeline in a few minutes on the easy goal space"""


TASK_TINY: dict[str, dict[str, Any]] = {
    task: {
        "env": {"task": task, "max_episode_steps": t_max},
        "collect_demos": {"task_goals": 12, "max_episode_steps": t_max, "reward_type": "MR"},  # the paper's demos
        "pretrain_bc": {"demos": 0, "eval_goals": 4},
        "evaluate": {"n_goals": 6},
    }
    for task, t_max in (("reach", 50), ("pointmaze", 400))
}
"""per task of :mod:`gcpo.tasks`, an override on top of :data:`TINY`: the pipeline on that task
(its D^0 only, a short T_max, a dozen demonstrations)"""


def override(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in, section by section (a deep copy; neither is changed)."""
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = override(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def tiny_params(base: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` (a whole params file) with :data:`TINY` merged in."""
    return override(base, TINY)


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


def make_pipeline_repo(dest: Path, params: Mapping[str, Any], *, source: Path = PROJECT) -> dict[str, str]:
    """Copy the pipeline's files from ``source`` into ``dest`` with ``params`` as its params.yaml
    and an empty experiments file (``reports/experiments.json``), ``git init`` and ``dvc init`` it, commit, and return the environment to run ``dvc`` in it with
    (this interpreter's folder first on ``PATH``, the copy first on ``PYTHONPATH``, DVC analytics off)."""
    import yaml

    if not (source / "dvc.yaml").is_file():
        raise FileNotFoundError(f"{source} has no dvc.yaml: a pipeline repo is made from a checkout of the project")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    for name in COPIED_FILES:
        shutil.copy(source / name, dest / name)
    for name in COPIED_DIRS:
        shutil.copytree(source / name, dest / name, ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)
    (dest / "params.yaml").write_text(yaml.safe_dump(dict(params), sort_keys=False))
    # the report's experiments file: none yet (the checkout's experiments ran on its own params)
    (dest / "reports").mkdir(exist_ok=True)
    (dest / "reports" / "experiments.json").write_text('{"experiments": []}\n')
    # the copy's own gcpo, not the installed one, runs its stages
    env = dict(os.environ, DVC_NO_ANALYTICS="1", PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
               PYTHONPATH=os.pathsep.join(p for p in (str(dest.resolve()), os.environ.get("PYTHONPATH", "")) if p))
    for cmd in (["git", "init", "-q"], ["git", "config", "user.email", "ci@gcpo"], ["git", "config", "user.name", "ci"],
                ["dvc", "init", "-q", "-f"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):  # fmt: skip
        run_in(cmd, dest, env)
    return env
