"""Stage ``collect_demos``: the PID demonstrator flies the goal grid -> D_E^0, then (optionally)
chi-mirroring adds the mirror image of each demonstration."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from gcpo.config import (
    CollectParams, ComputeParams, EnvParams, ParamsError, grid_axis, make_grid, outcome_dict, to_dict,
)
from gcpo.files import InputError, write_json

SECTION = "collect_demos"


def check_grid(params: CollectParams) -> np.ndarray:
    """The goals of ``params.grid``; :class:`ParamsError` naming the axis when the grid is empty."""
    for axis in ("v", "mu", "chi"):
        lo, hi, step = getattr(params.grid, axis)
        if not grid_axis(lo, hi, step):
            raise ParamsError(f"{SECTION}.grid.{axis} = {[lo, hi, step]} holds no grid point; the grid is empty")
    goals = make_grid(params.grid)
    if len(goals) == 0:
        raise ParamsError(f"{SECTION}.grid = {to_dict(params.grid)} holds no goals; the grid is empty")
    return goals


def check_out(out: Path) -> None:
    """``--out`` may be absent or a previous demonstration set (replaced); anything else is
    refused rather than overwritten."""
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder; refusing to replace it with a demonstration set")
    if any(out.iterdir()) and not (out / "demos.npz").exists():
        raise InputError(
            f"--out {out}: is a folder that holds no demonstration set (no demos.npz); refusing to replace it"
        )


def set_metrics(s: dict[str, Any]) -> dict[str, Any]:
    """The metrics of a demonstration set's ``summary()``."""
    keys = ("n_trajectories", "n_transitions", "coverage_pct", "length_mean", "length_std", "smoothness_mean",
            "smoothness_std")
    return {"covered_goals": s["successes"], **{k: s[k] for k in keys}}


def run(
    params: CollectParams, env: EnvParams, goals: np.ndarray, *, out: str, metrics: str, plots: str, cache: str,
    progress: bool = True, compute: ComputeParams | None = None,
) -> dict[str, Any]:
    """The stage: ``goals`` flown by ``params.demonstrator`` (finished grid chunks kept under
    ``cache``, so a killed run resumes), mirrored if ``params.mirror``; the demonstration set
    into ``out``, flat metrics into ``metrics``, ``lengths.csv`` / ``lengths.png`` /
    ``coverage.png`` into ``plots``; the chunks and the mirror replays run where ``compute`` says
    (None: processes on this machine). Returns the metrics."""
    from gcpo import figures
    from gcpo.demos.collect import collect
    from gcpo.demos.dataset import DemoSet
    from gcpo.demos.mirror import mirror_demos

    t0 = time.perf_counter()
    env_kwargs = params.env_kwargs(env)
    episodes, collected = collect(
        goals,
        ("pid", params.demonstrator),
        env_kwargs=env_kwargs,
        seed=params.seed,
        n_workers=params.n_workers,
        chunk_size=params.chunk_size,
        resume_dir=cache,
        progress=progress,
        desc=f"collect_demos ({params.demonstrator})",
        compute=compute,
    )
    stats = collected.to_dict()
    pid = DemoSet.from_episodes(episodes, source="pid", iteration=0, meta={"stage": SECTION, "params": outcome_dict(params, SECTION), "env": env_kwargs})
    pid_summary = pid.summary()
    demos = pid
    mirror_stats = None
    t1 = time.perf_counter()
    if params.mirror:
        demos, mirror_stats = mirror_demos(pid, env_kwargs=env_kwargs, seed=params.seed, n_workers=params.n_workers,
                                           compute=compute)
    t_mirror = time.perf_counter() - t1
    demos.save(out)  # atomic: the previous set, or the complete new one

    s = demos.summary()
    steps = int(sum(e.length for e in episodes))
    m = {
        "goals_tried": pid_summary["goals_tried"],
        "pid_successes": pid_summary["successes"],
        "pid_success_pct": pid_summary["coverage_pct"],
        "pid_length_mean": pid_summary["length_mean"],
        "pid_length_std": pid_summary["length_std"],
        **set_metrics(s),
        "mirror_candidates": mirror_stats.candidates if mirror_stats else 0,
        "mirror_succeeded": mirror_stats.succeeded if mirror_stats else 0,
        "mirror_success_pct": 100.0 * mirror_stats.success_fraction if mirror_stats else 0.0,
        "mirror_added": mirror_stats.added if mirror_stats else 0,
        "mirror_replaced": mirror_stats.replaced if mirror_stats else 0,
        "env_steps": steps,
        "flown_steps": stats["flown_steps"],
        "collect_wall_s": stats["wall_s"],
        "mirror_wall_s": t_mirror,
        "wall_s": time.perf_counter() - t0,
        "steps_per_s": stats["flown_steps"] / stats["wall_s"] if stats["wall_s"] > 0 else 0.0,
        "n_workers": stats["n_workers"],
        "reused_chunks": stats["reused_chunks"],
        "content_hash": demos.content_hash(),
    }
    write_json(Path(metrics), m)

    plot_dir = Path(plots)
    figures.write_length_csv(plot_dir / "lengths.csv", demos.length, bin_width=20, max_length=params.max_episode_steps)
    figures.plot_length_histogram(plot_dir / "lengths.png", demos.length, title="D_E^0 lengths")
    figures.plot_coverage(plot_dir / "coverage.png", demos.tried_goal, demos.tried_success, title="D_E^0 coverage")
    print(
        f"collect_demos: {m['pid_successes']}/{m['goals_tried']} goals flown successfully by the PID, "
        f"{m['n_trajectories']} demonstrations ({m['coverage_pct']:.1f} % coverage, "
        f"{m['mirror_added']} from mirroring), length {m['length_mean']:.0f} ± {m['length_std']:.0f}, "
        f"{m['steps_per_s']:.0f} steps/s -> {out}"
    )
    return m


def run_task(
    params: CollectParams, env: EnvParams, *, out: str, metrics: str, plots: str, progress: bool = True,
) -> dict[str, Any]:
    """The stage on a task of :mod:`gcpo.tasks` (``env.task`` reach or pointmaze): the task's
    demonstrator flies ``params.task_goals`` goals drawn from the task's desired goals (seed
    ``params.seed``) under ``params.reward_type`` and ``params.max_episode_steps``
    (:func:`gcpo.demos.tasks.collect_task_demos`); the set into ``out`` (atomically), flat
    metrics into ``metrics``, ``lengths.csv`` / ``lengths.png`` / ``coverage.png`` (the tried
    goals coloured by success) into ``plots``. Returns the metrics."""
    from gcpo import figures
    from gcpo.demos.tasks import collect_task_demos
    from gcpo.pipeline.common import log
    from gcpo.tasks import goal_axes, sample_task_goals

    t0 = time.perf_counter()
    env_kwargs = params.env_kwargs(env)
    goals = sample_task_goals(env_kwargs, np.random.default_rng(params.seed), params.task_goals)
    every = max(1, len(goals) // 10)

    def tick(done: int, total: int) -> None:
        if progress and (done % every == 0 or done == total):
            log(f"collect_demos ({env.task}): {done}/{total} goals flown")

    demos = collect_task_demos(
        env_kwargs, goals, seed=params.seed, progress=tick,
        meta={"stage": SECTION, "params": outcome_dict(params, SECTION, env.task)},
    )
    demos.save(out)  # atomic: the previous set, or the complete new one
    wall = time.perf_counter() - t0
    s = demos.summary()
    steps = int(np.sum(demos.length)) if demos.n_trajectories else 0
    flown = int(np.sum(np.asarray(demos.tried_length)))
    m = {
        "task": env.task,
        "reward_type": params.reward_type,
        "goals_tried": int(len(goals)),
        "pid_successes": s["successes"],
        "pid_success_pct": s["coverage_pct"],
        **set_metrics(s),
        "env_steps": steps,
        "flown_steps": flown,
        "wall_s": wall,
        "steps_per_s": flown / wall if wall > 0 else 0.0,
        "content_hash": demos.content_hash(),
    }
    write_json(Path(metrics), m)
    plot_dir = Path(plots)
    figures.write_length_csv(plot_dir / "lengths.csv", demos.length, bin_width=20, max_length=params.max_episode_steps)
    figures.plot_length_histogram(plot_dir / "lengths.png", demos.length, title=f"D_E^0 lengths ({env.task})")
    figures.plot_goal_success(plot_dir / "coverage.png", demos.tried_goal, demos.tried_success, goal_axes(env.task),
                              title=f"D_E^0 coverage ({env.task}, {params.reward_type})")
    print(
        f"collect_demos ({env.task}, {params.reward_type}): {m['pid_successes']}/{m['goals_tried']} goals flown "
        f"successfully by the demonstrator, length {m['length_mean']:.0f} ± {m['length_std']:.0f}, "
        f"{m['steps_per_s']:.0f} steps/s -> {out}"
    )
    return m
