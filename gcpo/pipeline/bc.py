"""Stage ``pretrain_bc``: behavioural cloning on the chosen demonstration set D^k, one policy per
seed (in parallel), each kept at its best validation epoch."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gcpo.config import BCParams, ComputeParams, EnvParams, ParamsError, to_dict
from gcpo.files import staged_dir, write_csv, write_json
from gcpo.pipeline.common import flat_summary, history_rows, log, run_replicates, stage_seed, without_wall_clock
from gcpo.pipeline.models import policy_spaces, save_policy


def demos_path(root: Path, k: int) -> Path:
    """D^k under the demonstrations' root: ``d0`` (k = 0) or ``refined/d{k}``."""
    return root / "d0" if k == 0 else root / "refined" / f"d{k}"


def check_demos(root: Path, p: BCParams, env: EnvParams | None = None) -> Path:
    """The set ``p.demos`` names under ``root``, checked to exist, to load, and to keep at least
    two demonstrations after ``p.goals``, ``p.fraction`` and ``p.count``
    (:func:`select_demos`); :class:`ParamsError` naming the key otherwise (on a task of
    :mod:`gcpo.tasks`, ``env``: only D^0, with no goal filter)."""
    from gcpo.demos.dataset import DemoSet, fraction_size

    src = demos_path(root, p.demos)
    if env is not None and not env.is_vvc:
        if p.demos != 0:
            raise ParamsError(
                f"pretrain_bc.demos = {p.demos} with env.task = {env.task!r}: IRPO refines the F-16's demonstrations "
                "only, so a task has D^0 alone; allowed: 0"
            )
        if p.goals.active:
            raise ParamsError(
                f"pretrain_bc.goals = {to_dict(p.goals)} with env.task = {env.task!r}: the filter is on the F-16's goal "
                "axes (v, mu, chi); allowed: null on every axis"
            )
    if not src.exists():
        sets = [root / "d0", *sorted((root / "refined").glob("d*"))]
        have = sorted(int(d.name[1:]) for d in sets if d.is_dir() and d.name[1:].isdigit())
        raise ParamsError(
            f"pretrain_bc.demos = {p.demos} names {src}, which does not exist; allowed: one of {have} "
            f"(0 = D^0, 1..refine_demos.iterations = the refined sets)"
        )
    demos = DemoSet.load(src)  # checks the set before any work
    n_total = demos.n_trajectories
    n_goal = int(p.goals.keep(demos.goal).sum()) if p.goals.active else n_total
    if p.goals.active and n_goal < 2:
        ranges = {a: list(r) for a in ("v", "mu", "chi") if (r := getattr(p.goals, a)) is not None}
        raise ParamsError(
            f"pretrain_bc.goals = {ranges} keeps {n_goal} of the {n_total} demonstrations in {src}; "
            "allowed: ranges that hold the goals of at least 2"
        )
    n_used = fraction_size(n_goal, p.fraction)
    if n_used < 2:
        raise ParamsError(
            f"pretrain_bc.fraction = {p.fraction} keeps {n_used} of the {n_goal} demonstrations in {src}"
            + (" whose goal passes pretrain_bc.goals" if p.goals.active else "")
            + f"; allowed: a fraction that keeps at least 2 (>= {2 / max(n_goal, 1):.4g})"
        )
    if p.count and not 2 <= p.count <= n_used:
        raise ParamsError(
            f"pretrain_bc.count = {p.count}, but {n_used} demonstrations of {src} are left after pretrain_bc.goals "
            f"and pretrain_bc.fraction; allowed: 0 (all of them) or 2 .. {n_used}"
        )
    return src


def select_demos(demos: "Any", p: BCParams, rng: np.random.Generator) -> "Any":
    """The demonstrations BC uses: those whose goal passes ``p.goals``, then a random
    ``p.fraction`` of them, then ``p.count`` of those at random (0: all), each in the set's order.
    The defaults take every demonstration and draw no random number."""
    used = demos
    if p.goals.active:
        used = used.subset(np.flatnonzero(p.goals.keep(used.goal)))
    if p.fraction < 1.0:
        used = used.fraction(p.fraction, rng)
    if p.count and p.count < used.n_trajectories:
        used = used.subset(np.sort(rng.choice(used.n_trajectories, size=p.count, replace=False)))
    return used


def pretrain_bc(*, demos_dir: str, p: BCParams, env: EnvParams, replicate: int, out_dir: str) -> dict[str, Any]:
    """BC on a demonstration set (or the part :func:`select_demos` keeps); keep the best epoch by
    validation loss."""
    import torch

    from gcpo.demos.dataset import DemoSet
    from gcpo.envs import get_goal_space
    from gcpo.rl import evaluate_policy_on_goals, summarize, train_bc

    torch.set_num_threads(1)
    seed = stage_seed("pretrain_bc", replicate)
    rng = np.random.default_rng(seed)
    demos = DemoSet.load(demos_dir)
    used = select_demos(demos, p, rng)
    n = used.n_trajectories
    if n < 2:
        raise ValueError(f"{demos_dir} holds {n} demonstrations; BC needs at least 2")
    perm = rng.permutation(n)
    n_val = min(n - 1, max(1, int(round(p.val_fraction * n)))) if p.val_fraction > 0 else 0
    train_idx, val_idx = np.sort(perm[n_val:]), np.sort(perm[:n_val])
    encode = None
    if not env.is_vvc:  # the task's own policy encoding of its observation
        from gcpo.tasks import task_class

        encode = task_class(env.task).encode_observation
    train_t = used.subset(train_idx).to_transitions(env.frame_stack, encode=encode)
    val_t = used.subset(val_idx).to_transitions(env.frame_stack, encode=encode) if n_val else None
    obs_space, act_space = policy_spaces(env)
    t0 = time.perf_counter()

    def on_epoch(row: dict[str, Any]) -> None:
        if row["epoch"] % 5 == 0 or row["epoch"] == p.epochs:
            log(f"pretrain_bc seed {replicate}: epoch {row['epoch']}/{p.epochs} train {row['train_loss']:.4f} val {row.get('val_loss')}")

    policy, history = train_bc(
        transitions=train_t, val_transitions=val_t, observation_space=obs_space, action_space=act_space,
        rng=rng, batch_size=p.batch_size, epochs=p.epochs, ent_weight=p.ent_weight, l2_weight=p.l2_weight,
        lr=p.lr, seed=seed, on_epoch_end=on_epoch,
    )
    train_time = time.perf_counter() - t0
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_policy(policy, out / "policy.pt")
    metrics: dict[str, Any] = {
        "seed": replicate,
        "n_demos_total": int(demos.n_trajectories),
        "n_demos_used": int(n),
        "n_train_transitions": int(len(train_t)),
        "n_val_transitions": int(len(val_t)) if val_t is not None else 0,
        "train_time_s": round(train_time, 1),
    }
    best = min(history, key=lambda r: (r["val_loss"] if r.get("val_loss") is not None else r["train_loss"]))
    metrics.update(best_epoch=best["epoch"], train_loss=best["train_loss"], val_loss=best.get("val_loss"))
    if p.eval_goals > 0 and not env.is_vvc:
        from gcpo.rl.task_evaluation import evaluate_task_goals
        from gcpo.tasks import sample_task_goals

        goals = sample_task_goals(env.env_kwargs(), np.random.default_rng(seed + 1), p.eval_goals)
        r = evaluate_task_goals(policy, goals, env_kwargs=env.env_kwargs(), seed=seed + 2)
        rate = float(r.success.mean())
        metrics.update({"eval_goals": p.eval_goals, f"success_rate_{env.reward_type.lower()}": rate,
                        "mean_length": float(r.length.mean())})
        log(f"pretrain_bc seed {replicate}: quick eval on {env.task} {env.reward_type} {rate:.3f}")
    elif p.eval_goals > 0:
        goals = get_goal_space(env.goal_space).sample(np.random.default_rng(seed + 1), p.eval_goals)
        s = summarize(evaluate_policy_on_goals(policy, goals, env_kwargs=env.env_kwargs(), n_envs=16))
        metrics.update(
            eval_goals=p.eval_goals, success_rate_nmr=s["success_rate_nmr"], success_rate_mr=s["success_rate_mr"],
            mean_length=s["length_mean"],
        )
        log(f"pretrain_bc seed {replicate}: quick eval NMR {s['success_rate_nmr']:.3f} MR {s['success_rate_mr']:.3f}")
    write_json(out / "metrics.json", without_wall_clock(metrics))
    write_json(out / "history.json", history)
    return {"metrics": metrics, "history": history}


def run(*, src: Path, p: BCParams, env: EnvParams, seeds: Sequence[int], out: str, metrics: str, plots: str,
        compute: ComputeParams | None = None) -> None:
    """The stage: a BC policy per seed from the set ``src`` into ``out/seed_<s>``, the loss curves
    (``loss.csv``, ``loss.png``) into ``plots``, the flat metrics into ``metrics``; the seeds run
    where ``compute`` says (None: processes on this machine)."""
    from gcpo.figures import plot_bc_loss

    with staged_dir(out) as tmp:
        jobs = [dict(demos_dir=str(src), p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}")) for s in seeds]
        results = run_replicates(pretrain_bc, jobs, compute=compute)
    rows = history_rows(results)
    write_csv(Path(plots) / "loss.csv", rows, ["seed", "epoch", "train_loss", "val_loss"])
    plot_bc_loss(rows, Path(plots) / "loss.png")
    per_seed = [res["metrics"] for res in results]
    write_json(metrics, flat_summary(per_seed, demos=p.demos, fraction=p.fraction))
