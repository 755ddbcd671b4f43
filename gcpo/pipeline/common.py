"""What every stage body shares: per-stage seeds, progress lines, replicates run in parallel
processes (here or on a Ray cluster, :mod:`gcpo.compute`), metrics without their timings, the
flat metrics summary over seeds, the names of the trained variants and evaluated methods, and
where a training keeps its checkpoints."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gcpo.compute import ComputeSpec, run_jobs

STAGE_OFFSETS: dict[str, int] = {
    "pretrain_bc": 11,
    "warmup_value": 23,
    "train_gcpo": 37,
    "train_sac_her_mega": 53,
    "refine_demos": 71,
}
"""per-stage offsets, so that stages of one replicate draw independent random streams"""

TRAIN_VARIANTS: tuple[str, ...] = ("gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain")
"""GCPO and its two ablations of the paper's Table 2"""
DEMONSTRATOR = "demonstrator"
"""the ``evaluate`` stage's name for the demonstrator itself (``collect_demos.demonstrator``, or a
task's own), flown by the same evaluator as the learned policies"""
EVAL_METHODS: tuple[str, ...] = ("bc", "gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain", "sac_her_mega", DEMONSTRATOR)
"""every method the ``evaluate`` stage evaluates and the report tabulates"""


def goal_bounds(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """The box of the task's desired goals ``(low, high)``: the F-16's goal space, or a task's goal axes."""
    if env.is_vvc:
        from gcpo.envs import get_goal_space

        space = get_goal_space(env.goal_space)
        return space.low_array, space.high_array
    from gcpo.tasks import goal_axes

    axes = goal_axes(env.task)
    return np.array([a[2] for a in axes]), np.array([a[3] for a in axes])


def goal_plot_axes(env: Any):
    """What the figures take for the goals' axes: the F-16's goal-space name, or a task's axes."""
    if env.is_vvc:
        return env.goal_space
    from gcpo.tasks import goal_axes

    return goal_axes(env.task)


def stage_seed(stage: str, replicate: int) -> int:
    """The seed of ``stage`` for replicate seed ``replicate`` (one seed per stage, from params)."""
    return int(replicate) * 1000 + STAGE_OFFSETS.get(stage, 0)


def log(msg: str) -> None:
    """Progress for people watching a stage (stderr, flushed)."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


WALL_CLOCK_KEYS: frozenset[str] = frozenset({"time_s", "train_time_s", "steps_per_s", "wall_s", "env_workers"})
"""timings and the processes that made them: they go to the stages' metrics files, never into an
output a later stage depends on"""


def without_wall_clock(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """``metrics`` without its timings, so that the same params write byte-identical outputs
    (a timing inside ``models/`` or ``data/`` would change the output's hash on every run, and
    DVC would re-run every stage after it)."""
    return {k: v for k, v in metrics.items() if k not in WALL_CLOCK_KEYS}


def run_replicates(
    fn: Callable[..., Any], jobs: Sequence[dict[str, Any]], n_workers: int | None = None,
    compute: ComputeSpec | None = None,
) -> list[Any]:
    """Run ``fn(**job)`` for every job, in parallel processes (one per core at most), the results
    in job order; ``compute`` says where (:func:`gcpo.compute.run_jobs`; None: this machine)."""
    return run_jobs(fn, jobs, n_workers, compute=compute)


def env_workers(compute: ComputeSpec | None, n_replicates: int) -> int:
    """Env worker processes of each of ``n_replicates`` trainings running at once
    (``compute.env_workers_for``; 1, the envs in the training process, without a compute section)."""
    return 1 if compute is None else int(compute.env_workers_for(n_replicates))


def history_rows(results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Every replicate's ``history`` rows, each with its replicate's seed (for a plot CSV)."""
    return [dict(r, seed=res["metrics"]["seed"]) for res in results for r in res["history"]]


def flat_summary(per_seed: Sequence[Mapping[str, Any]], **extra: Any) -> dict[str, Any]:
    """Flat metrics for ``dvc metrics``: every numeric key as mean and std over seeds, plus per seed."""
    out: dict[str, Any] = dict(extra)
    out["seeds"] = [int(m["seed"]) for m in per_seed]
    keys = [k for k in per_seed[0] if k != "seed"] if per_seed else []
    for k in keys:
        vals = [m.get(k) for m in per_seed]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            arr = np.asarray(vals, dtype=float)
            out[k] = float(arr.mean())
            out[f"{k}_std"] = float(arr.std())
        elif all(isinstance(v, str) for v in vals) and len(set(vals)) == 1:
            out[k] = vals[0]
    out["per_seed"] = {str(int(m["seed"])): {k: v for k, v in m.items() if k != "seed"} for m in per_seed}
    return out


CHECKPOINT_DIR = "checkpoints"
"""the folder of a seed's model folder that holds its checkpoints"""


def checkpoint_path(model_dir: str | Path, steps: int) -> Path:
    """Where the checkpoint of budget ``steps`` lives in a seed's model folder."""
    return Path(model_dir) / CHECKPOINT_DIR / f"step_{int(steps)}.pt"


def checkpoint_steps(model_dir: str | Path) -> list[int]:
    """The budgets of the checkpoints in a seed's model folder, increasing (none: empty)."""
    d = Path(model_dir) / CHECKPOINT_DIR
    steps = []
    for f in d.glob("step_*.pt") if d.is_dir() else ():
        tail = f.stem[len("step_"):]
        if tail.isdigit():
            steps.append(int(tail))
    return sorted(steps)
