"""Stage ``evaluate``: one method's policies (every seed, in parallel) on the fixed, seeded
evaluation goals; MR and NMR success both from one NMR rollout per goal (MR: the first step
within delta). The method ``demonstrator`` is the demonstrator itself (the F-16's PID
``collect_demos.demonstrator``, or a task's own), flown once by the same evaluator: the
baseline a learned policy has to beat. A trained GCPO variant's checkpoints (``train_gcpo.checkpoints``)
are evaluated on the same goals too: the budget curve of one run."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gcpo.config import ComputeParams, EnvParams, EvaluateParams
from gcpo.files import write_csv, write_json
from gcpo.pipeline.common import (
    DEMONSTRATOR, checkpoint_path, checkpoint_steps, flat_summary, goal_plot_axes, run_replicates,
)

ACTOR_FILES: dict[str, str] = {
    "bc": "policy.pt",
    "gcpo": "final_policy.pt",
    "gcpo_no_curriculum": "final_policy.pt",
    "gcpo_no_pretrain": "final_policy.pt",
    "sac_her_mega": "model.zip",
}
"""the file in each seed's model folder that :func:`load_actor` evaluates"""


def demonstrator_actor(name: str):
    """The F-16's PID demonstrator ``name`` (:data:`gcpo.demos.pid.DEMONSTRATORS`) as an evaluated
    actor: one controller per evaluation env (:class:`gcpo.rl.evaluation.Controllers`)."""
    from functools import partial

    from gcpo.demos.rollout import make_controller
    from gcpo.rl.evaluation import Controllers

    return Controllers(make=partial(make_controller, ("pid", str(name))))


def load_actor(method: str, model_dir: str | Path):
    """The evaluated actor of a method: an SB3 policy, or a callable on raw observations; a
    missing or corrupt file is an :class:`gcpo.files.InputError` naming it."""
    from gcpo.rl.policies import load_policy, load_sb3_model

    path = Path(model_dir) / ACTOR_FILES[method]
    if method == "sac_her_mega":
        from stable_baselines3 import SAC
        from stable_baselines3.common.buffers import DictReplayBuffer

        from gcpo.baselines import SACHERPolicy

        # the replay buffer is not saved; load the actor without rebuilding HER's buffer
        custom = {"replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}, "buffer_size": 1}
        return SACHERPolicy(load_sb3_model(SAC, path, device="cpu", custom_objects=custom))
    return load_policy(path)


def evaluation_goals(p: EvaluateParams, env: EnvParams) -> np.ndarray:
    """The fixed, seeded evaluation goals (uniform on the desired space; a task's: its own
    desired-goal draw)."""
    from gcpo.envs import get_goal_space

    if not env.is_vvc:
        from gcpo.tasks import sample_task_goals

        return sample_task_goals(env.env_kwargs(), np.random.default_rng(p.seed), p.n_goals)

    return get_goal_space(env.goal_space).sample(np.random.default_rng(p.seed), p.n_goals)


def evaluate(*, method: str, model_dir: str | None, p: EvaluateParams, env: EnvParams, replicate: int,
             demonstrator: str = "classic") -> dict[str, Any]:
    """One seed's actor on the evaluation goals: its metrics, and the goals it achieved when
    successful (``method`` ``demonstrator``: the PID ``demonstrator``, or the task's own; no model)."""
    import torch

    from gcpo.rl import evaluate_policy_on_goals, summarize

    torch.set_num_threads(1)
    goals = evaluation_goals(p, env)
    t0 = time.perf_counter()
    if not env.is_vvc:
        return _evaluate_task(method=method, model_dir=model_dir, p=p, env=env, replicate=replicate, goals=goals)
    actor = demonstrator_actor(demonstrator) if method == DEMONSTRATOR else load_actor(method, model_dir)
    res = evaluate_policy_on_goals(actor, goals, env_kwargs=env.env_kwargs(), n_envs=p.n_envs, record_actions=True)
    s = summarize(res)
    metrics = {
        "method": method,
        "seed": replicate,
        "n_goals": int(len(goals)),
        "success_rate_nmr": s["success_rate_nmr"],
        "success_rate_mr": s["success_rate_mr"],
        "mean_length": s["length_mean"],
        "std_length": s["length_std"],
        "mean_smoothness": s["smoothness_mean"],
        "std_smoothness": s["smoothness_std"],
        "termination_reasons": s["termination_reasons"],
        "time_s": round(time.perf_counter() - t0, 1),
    }
    if method == DEMONSTRATOR:
        metrics["demonstrator"] = str(demonstrator)
    steps = checkpoint_steps(model_dir) if model_dir is not None and method != "sac_her_mega" else []
    if steps:
        from gcpo.rl.policies import load_policy

        metrics["budget"] = {}
        for n in steps:
            c = summarize(evaluate_policy_on_goals(load_policy(checkpoint_path(model_dir, n)), goals,
                                                   env_kwargs=env.env_kwargs(), n_envs=p.n_envs))
            metrics["budget"][str(n)] = {"success_rate_nmr": c["success_rate_nmr"], "success_rate_mr": c["success_rate_mr"],
                                         "mean_length": c["length_mean"]}
        metrics["time_s"] = round(time.perf_counter() - t0, 1)
    succ = res.success
    achieved = res.final_achieved[succ]
    return {"metrics": metrics, "achieved": achieved, "goals": goals, "success": succ}


def _evaluate_task(*, method: str, model_dir: str | None, p: EvaluateParams, env: EnvParams, replicate: int,
                   goals: np.ndarray) -> dict[str, Any]:
    """:func:`evaluate` on a task of :mod:`gcpo.tasks`: each goal flown once under the task's
    reward (``env.reward_type``), goal ``i`` from ``reset(seed=evaluate.seed + i)``; success is the
    env's own, and ``success_rate_mr`` or ``success_rate_nmr`` (the reward's) holds its rate."""
    from gcpo.rl.task_evaluation import TaskEvaluator

    t0 = time.perf_counter()
    evaluator = TaskEvaluator(env_kwargs=env.env_kwargs())
    try:
        if method == DEMONSTRATOR:  # the task's own demonstrator, on the raw observation
            from gcpo.tasks import make_demonstrator

            actor = make_demonstrator(evaluator.env)
        else:
            actor = load_actor(method, model_dir)
        if method == "sac_her_mega":  # SAC sees the task env's own HER view of the observation
            from gcpo.baselines import SACHERPolicy

            actor = SACHERPolicy(actor.model, view=evaluator.env.her_observation)
        res = evaluator.evaluate(actor, goals, seed=p.seed)
    finally:
        evaluator.close()
    ok = res.success
    metrics = {
        "method": method,
        "seed": replicate,
        "task": env.task,
        "reward_type": env.reward_type,
        "n_goals": int(len(goals)),
        f"success_rate_{env.reward_type.lower()}": float(ok.mean()),
        "mean_length": float(res.length[ok].mean()) if ok.any() else None,
        "std_length": float(res.length[ok].std()) if ok.any() else None,
        "mean_final_distance": float(res.final_distance.mean()),
        "time_s": round(time.perf_counter() - t0, 1),
    }
    return {"metrics": metrics, "achieved": res.final_achieved[ok], "goals": goals, "success": ok}


def run(*, method: str, model_dirs: Sequence[Path], p: EvaluateParams, env: EnvParams, seeds: Sequence[int],
        metrics: str, plots: str, compute: ComputeParams | None = None, demonstrator: str = "classic") -> None:
    """The stage: ``method``'s actor of each seed (in ``model_dirs``, in the order of ``seeds``)
    evaluated; the achieved goals (``achieved.csv``, ``achieved_goals.png``, paper fig. 3b) into
    ``plots``, the flat metrics (mean and std over seeds, and per seed) into ``metrics``; the seeds run
    where ``compute`` says (None: processes on this machine). ``method`` ``demonstrator``: the
    demonstrator (``demonstrator``, the PID's name; a task's own), deterministic, flown once as
    replicate 0 (``seeds`` and ``model_dirs`` unused)."""
    from gcpo.figures import plot_achieved_goals

    if method == DEMONSTRATOR:
        jobs = [dict(method=method, model_dir=None, p=p, env=env, replicate=0, demonstrator=demonstrator)]
    else:
        jobs = [dict(method=method, model_dir=str(d), p=p, env=env, replicate=s) for s, d in zip(seeds, model_dirs)]
    results = run_replicates(evaluate, jobs, compute=compute)
    axes = goal_plot_axes(env)
    cols = ["v", "mu", "chi"] if env.is_vvc else [a[0] for a in axes]
    rows = [
        {"seed": res["metrics"]["seed"], **{c: g[j] for j, c in enumerate(cols)}}
        for res in results
        for g in res["achieved"]
    ]
    write_csv(Path(plots) / "achieved.csv", rows, ["seed", *cols])
    plot_achieved_goals(results, Path(plots) / "achieved_goals.png", axes, title=method)
    summary = flat_summary([res["metrics"] for res in results], method=method)
    curve = budget_summary([res["metrics"] for res in results])
    if curve:
        summary["budget"] = curve
    write_json(metrics, summary)


def budget_summary(per_seed: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """The budget curve over seeds: per checkpoint budget, every metric's mean and std over the
    seeds (each seed's ``budget`` of :func:`evaluate`); empty when no seed has checkpoints."""
    budgets = [m.get("budget") or {} for m in per_seed]
    out: dict[str, dict[str, float]] = {}
    for n in budgets[0] if budgets else ():
        out[n] = {}
        for k in budgets[0][n]:
            vals = [b[n][k] for b in budgets if b.get(n, {}).get(k) is not None]
            if vals:
                out[n][k] = float(np.mean(vals))
                out[n][f"{k}_std"] = float(np.std(vals))
    return out
