"""Stage ``train_gcpo``: KL-regularised PPO with the online self-curriculum (paper Algorithm 1)
and its two ablations, one run per seed (in parallel)."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gcpo.config import ComputeParams, CurriculumParams, EnvParams, ParamsError, TrainParams
from gcpo.files import InputError, staged_dir, write_json
from gcpo.pipeline.common import (
    TRAIN_VARIANTS, env_workers, flat_summary, goal_bounds, goal_plot_axes, run_replicates, stage_seed,
    without_wall_clock,
)
from gcpo.pipeline.models import build_kl_ppo, save_policy


def make_curriculum(c: CurriculumParams, env: EnvParams, seed: int, expert_goals: np.ndarray | None):
    """The :class:`gcpo.curriculum.Curriculum` of section ``c`` on the task's goal space."""
    from gcpo.curriculum import Curriculum, make_sampler

    low, high = goal_bounds(env)
    sampler = make_sampler(
        c.sampler, low=low, high=high, rng=np.random.default_rng(seed),
        n_components=c.n_components, min_goals=c.min_goals, n_candidates=c.n_candidates, reg_covar=c.reg_covar,
        expert_goals=expert_goals if c.sampler == "expert" else None, candidates=c.candidates,
    )
    return Curriculum(sampler=sampler, kappa=c.kappa)


def variant_params(variant: str, p: TrainParams) -> TrainParams:
    """GCPO's ablations as parameter changes: no curriculum = uniform goals; no pre-training = no KL."""
    if variant == "gcpo":
        return p
    if variant == "gcpo_no_curriculum":
        return replace(p, curriculum=replace(p.curriculum, sampler="none"))
    if variant == "gcpo_no_pretrain":
        return replace(p, ppo=replace(p.ppo, kl_coef=0.0))
    raise ValueError(f"unknown variant {variant!r}; allowed: {list(TRAIN_VARIANTS)}")


def expert_goals(variant: str, p: TrainParams, demos: str | None) -> np.ndarray | None:
    """The goals the ``expert`` sampler draws from (the achieved goals of D^0 in ``demos``), or
    None when ``variant`` does not use that sampler; a missing or goal-less set is refused."""
    if variant_params(variant, p).curriculum.sampler != "expert":
        return None
    if demos is None:
        raise ParamsError("train_gcpo.curriculum.sampler = 'expert' needs the demonstrations (--demos)")
    from gcpo.demos.dataset import DemoSet

    d0 = DemoSet.load(demos)
    goals = np.asarray(d0.tried_goal)[np.asarray(d0.tried_success)]
    if len(goals) == 0:
        raise InputError(f"--demos {demos}: holds no successful demonstration, so the 'expert' sampler has no goals")
    return goals


def gcpo_model(
    *, variant: str, init_dir: str | None, p: TrainParams, env: EnvParams, replicate: int,
    expert_goals: np.ndarray | None = None, stage: str = "train_gcpo", env_workers: int = 1,
):
    """The KL-PPO model and curriculum callback that ``train_gcpo`` trains: built from ``p``
    (after ``variant_params``), loaded from the warmed-up model in ``init_dir`` (or, from
    scratch, with gSDE calibrated to the same initial action std), seeded from ``stage`` and
    ``replicate``, its envs stepped by ``env_workers`` processes (speed only). Returns
    ``(model, callback, params)``, ``params`` being ``p`` after the variant's changes; close
    ``model.env`` when done."""
    from gcpo.rl import CurriculumCallback, KLRegularizedPPO
    from gcpo.rl.curriculum_callback import TaskCurriculumCallback

    p = variant_params(variant, p)
    seed = stage_seed(stage, replicate)
    model = build_kl_ppo(env=env, ppo=p.ppo, seed=seed, env_workers=env_workers)
    if init_dir is not None:
        from gcpo.rl.policies import load_sb3_model

        warm = load_sb3_model(KLRegularizedPPO, Path(init_dir) / "model.zip", device="cpu")
        model.load_pretrained(warm.policy.state_dict(), log_std=p.ppo.log_std)
        del warm
    elif p.ppo.use_sde:  # from scratch: the same initial action std as with pre-training
        model.calibrate_sde(p.ppo.log_std)
        model.set_reference_policy(model.policy)
    curriculum = make_curriculum(p.curriculum, env, seed + 1, expert_goals)
    cb = (CurriculumCallback if env.is_vvc else TaskCurriculumCallback)(
        curriculum=curriculum, env_kwargs=env.env_kwargs(), eval_freq=p.curriculum.eval_freq,
        n_eval_goals=p.curriculum.n_eval_goals, seed=seed + 2, n_eval_envs=8,
    )
    return model, cb, p


def train_gcpo(
    *, variant: str, init_dir: str | None, p: TrainParams, env: EnvParams, replicate: int, out_dir: str,
    expert_goals: np.ndarray | None = None, stage: str = "train_gcpo", env_workers: int = 1,
) -> dict[str, Any]:
    """KL-PPO + self-curriculum from the warmed-up model (or from scratch for ``gcpo_no_pretrain``):
    ``final_policy.pt``, ``best_policy.pt`` (best online evaluation), the policy at each budget of
    ``p.checkpoints`` (``checkpoints/step_<steps>.pt``), metrics and history. The
    training envs are stepped by ``env_workers`` processes (the same files for any number)."""
    import torch

    from gcpo.pipeline.callbacks import BestPolicyCallback, CheckpointCallback

    torch.set_num_threads(1)
    model, cb, p = gcpo_model(variant=variant, init_dir=init_dir, p=p, env=env, replicate=replicate,
                              expert_goals=expert_goals, stage=stage, env_workers=env_workers)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    best = BestPolicyCallback(cb, out / "best_policy.pt", total_steps=p.ppo.total_steps,
                              label=f"{stage} {variant} seed {replicate}")
    callbacks = [cb, best, *([CheckpointCallback(p.checkpoints, out)] if p.checkpoints else [])]
    try:
        model.learn(total_timesteps=p.ppo.total_steps, callback=callbacks, progress_bar=False)
        cb.evaluate_and_update()  # the final evaluation (it installs its goals in the training envs too)
    finally:
        model.env.close()  # stops the env workers
        if hasattr(cb, "close"):  # a task's evaluation env
            cb.close()
    h = cb.history[-1]
    best.offer(float(h["eval_success_rate"]), model.policy)
    save_policy(model.policy, out / "final_policy.pt")
    elapsed = time.perf_counter() - t0
    history = [dict(r, seed=replicate) for r in cb.history]
    metrics = {
        "seed": replicate,
        "variant": variant,
        "total_steps": int(model.num_timesteps),
        "time_s": round(elapsed, 1),
        "steps_per_s": round(model.num_timesteps / elapsed, 1),
        "env_workers": int(env_workers),
        "final_eval_success_rate": float(h["eval_success_rate"]),
        "best_eval_success_rate": max(float(r["eval_success_rate"]) for r in cb.history),
        "final_kl_ref": float(getattr(model, "last_kl_ref", float("nan"))),
    }
    write_json(out / "metrics.json", without_wall_clock(metrics))
    write_json(out / "history.json", history)
    return {"metrics": metrics, "history": history}


def run(
    *, variant: str, init_dirs: Sequence[Path | None], p: TrainParams, env: EnvParams, seeds: Sequence[int],
    expert_goals: np.ndarray | None, out: str, metrics: str, plots: str, compute: ComputeParams | None = None,
) -> None:
    """The stage: ``variant`` trained per seed (from ``init_dirs``, in the order of ``seeds``; None
    = from scratch) into ``out/seed_<s>``, the training figures into ``plots``, the flat metrics
    into ``metrics``; the seeds run where ``compute`` says (None: processes on this machine)."""
    from gcpo.figures import training_figures

    with staged_dir(out) as tmp:
        jobs = [
            dict(
                variant=variant, init_dir=None if d is None else str(d),
                p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}"), expert_goals=expert_goals,
                env_workers=env_workers(compute, len(seeds)),
            )
            for s, d in zip(seeds, init_dirs)
        ]
        results = run_replicates(train_gcpo, jobs, compute=compute)
    training_figures([res["history"] for res in results], Path(plots), goal_plot_axes(env), title=variant)
    write_json(metrics, flat_summary([res["metrics"] for res in results], variant=variant))
