"""Where GCPO's failures lie at each budget of one run: the checkpoints of a trained variant
(``train_gcpo.checkpoints``) and its final policy, per seed, on seeded hard NMR goals.

    python benchmarks/budget_breakdown.py --models models/gcpo [--n-goals 1000] [--goal-seed 777]

For each budget (each ``checkpoints/step_<S>.pt``, then ``final_policy.pt`` at ``--final-steps``)
and seed folder, flies every goal once (the evaluation's env and rules: ``env`` of
``--params``) and prints JSON (also written to ``benchmarks/results/budget_breakdown.json``, or
``NAME.json`` with ``--record-name NAME``):
NMR and MR success, the termination reasons of the NMR episodes, the success per band of each
goal coordinate (|mu|, |chi| and v in thirds of their range), the mean final distance of the
failures, and the share of failures that met the goal once but did not hold it for N_r steps
(MR but not NMR). Use a goal seed other than ``evaluate.seed``: this is where to look for what
caps the success, not a figure to report against the paper.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import record


def _bands(values: np.ndarray, ok: np.ndarray, lo: float, hi: float) -> dict[str, float | None]:
    edges = np.linspace(lo, hi, 4)
    out: dict[str, float | None] = {}
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (values >= a) & (values <= b if b == edges[-1] else values < b)
        out[f"{a:g}..{b:g}"] = float(ok[sel].mean()) if sel.any() else None
    return out


def breakdown(res, space) -> dict:
    """The figures of one evaluation (:class:`gcpo.rl.evaluation.EvalResult`) on ``space``."""
    ok = np.asarray(res.success_nmr)
    g = np.asarray(res.goals, dtype=float)
    fail = ~ok
    return {
        "success_rate_nmr": float(ok.mean()),
        "success_rate_mr": float(np.asarray(res.success_mr).mean()),
        "mean_length": float(np.asarray(res.length_nmr)[ok].mean()) if ok.any() else None,
        "reasons": dict(sorted(Counter(res.reason_nmr).items())),
        "met_not_held_share_of_failures": float((np.asarray(res.success_mr) & fail).sum() / max(fail.sum(), 1)),
        "failure_final_distance_mean": float(np.asarray(res.final_distance_nmr)[fail].mean()) if fail.any() else None,
        "success_by_v": _bands(g[:, 0], ok, float(space.low[0]), float(space.high[0])),
        "success_by_abs_mu": _bands(np.abs(g[:, 1]), ok, 0.0, float(max(abs(space.low[1]), abs(space.high[1])))),
        "success_by_abs_chi": _bands(np.abs(g[:, 2]), ok, 0.0, float(max(abs(space.low[2]), abs(space.high[2])))),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, required=True, help="a trained variant's folder (seed_<s>/ inside)")
    p.add_argument("--params", type=Path, default=Path("params.yaml"), help="its env section is the evaluation's")
    p.add_argument("--n-goals", type=int, default=1000)
    p.add_argument("--goal-seed", type=int, default=777)
    p.add_argument("--final-steps", type=int, default=None, help="the run's total_steps (the final policy's label)")
    p.add_argument("--n-envs", type=int, default=16)
    record.add_record_name(p, "budget_breakdown")
    record.add_arguments(p)
    a = p.parse_args(argv)
    record.check_record_name(p, a.record_name, "budget_breakdown")
    if a.n_goals < 1:
        p.error(f"--n-goals = {a.n_goals} must be >= 1")
    seed_dirs = sorted(d for d in a.models.glob("seed_*") if d.is_dir())
    if not seed_dirs:
        p.error(f"--models {a.models} holds no seed_<s>/ folder")

    import torch

    from gcpo.config import EnvParams, load_section
    from gcpo.envs import get_goal_space
    from gcpo.pipeline.common import checkpoint_path, checkpoint_steps
    from gcpo.rl import evaluate_policy_on_goals
    from gcpo.rl.policies import load_policy

    torch.set_num_threads(1)
    env = load_section(EnvParams, "env", a.params)
    space = get_goal_space(env.goal_space)
    goals = space.sample(np.random.default_rng(a.goal_seed), a.n_goals)
    out: dict = {"models": str(a.models), "n_goals": a.n_goals, "goal_seed": a.goal_seed, "budgets": {}}
    for d in seed_dirs:
        files = [(str(s), checkpoint_path(d, s)) for s in checkpoint_steps(d)]
        files.append((str(a.final_steps) if a.final_steps else "final", d / "final_policy.pt"))
        for label, f in files:
            res = evaluate_policy_on_goals(load_policy(f), goals, env_kwargs=env.env_kwargs(), n_envs=a.n_envs)
            fig = breakdown(res, space)
            out["budgets"].setdefault(label, {})[d.name] = fig
            print(f"{d.name} {label}: NMR {fig['success_rate_nmr']:.3f} reasons {fig['reasons']}", file=sys.stderr, flush=True)
    record.save(a.record_name, out, a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
