"""Stage ``refine_demos``: IRPO-style demonstration refinement (Gong et al., ICML 2024),
D^0 -> D^1 -> ... -> D^K.

Iteration k:

1. behavioural cloning on D^{k-1} (:func:`gcpo.pipeline.bc.pretrain_bc`);
2. value warm-up with the policy frozen (:func:`gcpo.pipeline.warmup.warmup_value`);
3. KL-regularised PPO against the BC policy, goals uniform on the desired space
   (:func:`gcpo.pipeline.train.train_gcpo`, variant ``gcpo_no_curriculum``);
4. a deterministic rollout of the trained policy on **every grid goal, with the goal pinned**
   through ``reset(options={"goal": g})`` (:func:`gcpo.demos.collect.collect`, all cores);
5. per goal, the policy's trajectory replaces the demonstration when it succeeds and is
   shorter, and is added when the goal had none (:meth:`DemoSet.merge`) — so no goal's
   demonstration ever gets longer and no goal is dropped;
6. chi-mirror augmentation (:func:`gcpo.demos.mirror.mirror_demos`) -> D^k.

The learner code is the other stages' own (no fork). Everything is resumable: each step of an
iteration writes its result atomically under ``work_dir``; a rerun skips finished steps,
finished grid chunks and finished iterations. Nothing under ``work_dir`` is a DVC output.
"""

from __future__ import annotations

import dataclasses

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from gcpo.config import (
    BCParams,
    CollectParams,
    ComputeParams,
    CurriculumParams,
    EnvParams,
    RefineParams,
    TrainParams,
    WarmupParams,
    make_grid,
    outcome_dict,
    to_dict,
)
from gcpo.demos.dataset import DemoSet
from gcpo.files import staged_dir, write_csv, write_json
from gcpo.pipeline.bc import pretrain_bc
from gcpo.pipeline.common import env_workers, without_wall_clock
from gcpo.pipeline.train import train_gcpo
from gcpo.pipeline.warmup import warmup_value


@dataclass(frozen=True)
class IterationResult:
    """What one refinement iteration produced."""

    k: int
    demos: DemoSet
    metrics: dict[str, Any]


def refine_key(d0: DemoSet, refine: RefineParams, collect: CollectParams, env: EnvParams) -> str:
    """A hash of everything that determines the refined sets (names the resume directory)."""
    doc = {
        "d0": d0.content_hash(),
        "refine": outcome_dict(refine, "refine_demos"),
        "collect": outcome_dict(collect, "collect_demos"),
        "env": {k: v for k, v in to_dict(env).items() if k not in ("frame_stack", "task")},  # the F-16's; never stacks
        "version": 2,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def iteration_params(refine: RefineParams, env: EnvParams) -> tuple[BCParams, WarmupParams, TrainParams]:
    """The learner's parameter sections for one IRPO iteration."""
    bc = BCParams(**to_dict(refine.bc), demos=0, fraction=1.0)
    # no curriculum: goals uniform on the desired space; one evaluation at the start and the end
    cur = CurriculumParams(sampler="none", n_eval_goals=refine.eval_goals, eval_freq=max(1, refine.ppo.total_steps))
    return bc, refine.warmup, TrainParams(ppo=refine.ppo, curriculum=cur)


def _done(path: Path) -> bool:
    return path.exists()


def refine_demos(
    d0: DemoSet,
    *,
    refine: RefineParams,
    collect_params: CollectParams,
    env: EnvParams,
    work_dir: str | Path,
    progress: bool = True,
    log: Callable[[str], None] = print,
    compute: ComputeParams | None = None,
) -> list[IterationResult]:
    """Run K refinement iterations from ``d0``; return D^1..D^K with per-iteration metrics. The
    grid rollouts and the mirror replays run where ``compute`` says (None: processes on this
    machine); the learners of an iteration run in this process."""
    from gcpo.demos.collect import collect
    from gcpo.demos.mirror import mirror_demos

    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    env = dataclasses.replace(env, frame_stack=1)  # its learners see the current state (not a declared param)
    bc_p, warm_p, train_p = iteration_params(refine, env)
    grid = make_grid(collect_params.grid)
    rollout_env = collect_params.env_kwargs(env)
    prev = d0
    prev_dir = work / "d0"
    if not _done(prev_dir / "demos.npz"):
        d0.save(prev_dir)
    results: list[IterationResult] = []
    for k in range(1, refine.iterations + 1):
        it = work / f"iter_{k}"
        final = it / f"d{k}"
        if _done(final / "demos.npz") and _done(it / "metrics.json"):
            log(f"refine_demos: iteration {k} already finished, reusing {final}")
            dk = DemoSet.load(final)
            results.append(IterationResult(k, dk, json.loads((it / "metrics.json").read_text())))
            prev, prev_dir = dk, final
            continue
        t0 = time.perf_counter()
        rep = refine.seed  # one learner replicate per iteration
        if not _done(it / "bc" / "policy.pt"):
            log(f"refine_demos: iteration {k}: BC on {prev.n_trajectories} demonstrations")
            with staged_dir(it / "bc") as tmp:
                pretrain_bc(demos_dir=str(prev_dir), p=bc_p, env=env, replicate=rep, out_dir=str(tmp))
        if not _done(it / "warmup" / "model.zip"):
            log(f"refine_demos: iteration {k}: value warm-up")
            with staged_dir(it / "warmup") as tmp:
                warmup_value(bc_dir=str(it / "bc"), p=warm_p, env=env, replicate=rep, out_dir=str(tmp),
                             env_workers=env_workers(compute, 1))
        if not _done(it / "ppo" / "final_policy.pt"):
            log(f"refine_demos: iteration {k}: KL-PPO for {train_p.ppo.total_steps} steps")
            with staged_dir(it / "ppo") as tmp:
                train_gcpo(
                    variant="gcpo_no_curriculum", init_dir=str(it / "warmup"), p=train_p, env=env, replicate=rep,
                    out_dir=str(tmp), stage="refine_demos", env_workers=env_workers(compute, 1),
                )
        log(f"refine_demos: iteration {k}: rolling the policy out on {len(grid)} grid goals")
        episodes, _ = collect(
            grid, ("policy", str(it / "ppo" / "final_policy.pt")), env_kwargs=rollout_env,
            seed=refine.seed + k, n_workers=refine.n_workers, chunk_size=refine.chunk_size,
            resume_dir=it / "rollout_chunks", progress=progress, desc=f"refine_demos rollout {k}", compute=compute,
        )
        policy_set = DemoSet.from_episodes(episodes, source="policy", iteration=k)
        merged, merge_stats = prev.merge(policy_set)
        mirror_stats = None
        if refine.mirror:
            merged, mirror_stats = mirror_demos(merged, env_kwargs=rollout_env, seed=refine.seed + k,
                                                n_workers=refine.n_workers, compute=compute)
        summ = merged.summary()
        ppo_metrics = json.loads((it / "ppo" / "metrics.json").read_text())
        metrics = {
            "iteration": k,
            "n_trajectories": summ["n_trajectories"],
            "coverage_pct": 100.0 * merged.n_trajectories / len(grid),
            "length_mean": summ["length_mean"],
            "length_std": summ["length_std"],
            "smoothness_mean": summ["smoothness_mean"],
            "smoothness_std": summ["smoothness_std"],
            "policy_successes": int(policy_set.n_trajectories),
            "policy_success_pct": 100.0 * policy_set.n_trajectories / len(grid),
            "replaced": int(merge_stats["replaced"]),
            "added": int(merge_stats["added"]),
            "mirror_added": int(mirror_stats.added) if mirror_stats else 0,
            "mirror_replaced": int(mirror_stats.replaced) if mirror_stats else 0,
            "ppo_final_eval_success_rate": ppo_metrics.get("final_eval_success_rate"),
            "time_s": round(time.perf_counter() - t0, 1),
        }
        merged = merged.with_meta(stage="refine_demos", iteration=k, metrics=without_wall_clock(metrics))
        merged.save(final)
        write_json(it / "metrics.json", metrics)
        log(
            f"refine_demos: D^{k}: {metrics['n_trajectories']} trajectories ({metrics['coverage_pct']:.1f} % of the grid), "
            f"length {metrics['length_mean']:.1f}; {metrics['replaced']} replaced, {metrics['added']} added"
        )
        results.append(IterationResult(k, merged, metrics))
        prev, prev_dir = merged, final
    return results


def d0_metrics(d0: DemoSet, n_grid: int) -> dict[str, Any]:
    """The metrics row of D^0 beside those of the refined sets (nothing replaced or added)."""
    s = d0.summary()
    return {
        "iteration": 0,
        "n_trajectories": s["n_trajectories"],
        "coverage_pct": 100.0 * d0.n_trajectories / max(1, n_grid),
        "length_mean": s["length_mean"],
        "length_std": s["length_std"],
        "smoothness_mean": s["smoothness_mean"],
        "smoothness_std": s["smoothness_std"],
        "replaced": 0,
        "added": 0,
    }


def run(
    d0: DemoSet, *, refine: RefineParams, collect_params: CollectParams, env: EnvParams, out: str, metrics: str,
    plots: str, cache: str, progress: bool = True, log: Callable[[str], None] = print,
    compute: ComputeParams | None = None,
) -> None:
    """The stage: D^1..D^K refined from ``d0`` (work in progress under
    ``cache/<refine_key>``), each written as ``out/d{k}`` with ``out/index.json``; per-set
    metrics into ``metrics``, ``iterations.csv`` / ``iterations.png`` into ``plots``. On a task of
    :mod:`gcpo.tasks` no iteration runs: ``out`` holds an index of no sets, the metrics D^0's row."""
    from gcpo.figures import plot_refinement

    if env.is_vvc:
        n_grid = len(make_grid(collect_params.grid))
        work = Path(cache) / refine_key(d0, refine, collect_params, env)
        results = refine_demos(
            d0, refine=refine, collect_params=collect_params, env=env, work_dir=work, progress=progress, log=log,
            compute=compute,
        )
    else:  # IRPO refines the F-16's grid demonstrations; a task's D^0 passes through (pretrain_bc.demos 0)
        log(f"refine_demos: env.task = {env.task!r}: IRPO refines the F-16's demonstrations only; D^0 passes "
            "through, no refined set")
        refine = dataclasses.replace(refine, iterations=0)
        n_grid, results = len(d0.tried_goal), []
    with staged_dir(out) as tmp:
        for r in results:
            r.demos.save(tmp / f"d{r.k}")
        write_json(tmp / "index.json", {"iterations": refine.iterations, "sets": [f"d{r.k}" for r in results]})
    rows = [d0_metrics(d0, n_grid)] + [r.metrics for r in results]
    write_json(metrics, {f"d{row['iteration']}": row for row in rows})
    write_csv(Path(plots) / "iterations.csv", rows, ["iteration", "n_trajectories", "coverage_pct", "length_mean", "smoothness_mean", "replaced", "added"])
    plot_refinement(rows, Path(plots) / "iterations.png")
