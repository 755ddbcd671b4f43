"""Goal by goal: how a trained GCPO policy's flights compare with its PID demonstrator's.

The report's "out-flies the PID" test compares means over the evaluation goals; this benchmark
looks under them. It flies the PID (``--demonstrator``, as ``evaluate_demonstrator`` does) and each
seed's deterministic GCPO policy (``--models``: a ``train_gcpo`` output folder,
its ``seed_<s>`` policies) on the same ``--goals`` seeded goals of ``params.yaml``'s desired space
(seed ``--goal-seed``, 777 by default: not the ``evaluate`` stage's set), and prints per seed:

- both success rates and mean lengths of successes;
- on the goals both fly successfully: the policy's length over the PID's, its quantiles, the
  share of goals where the policy takes at most 0.8 of the PID's steps, and the mean saving in
  steps;
- the same by the goal's demand: the angle between the start's velocity direction and the goal's
  (binned) and the speed change, to show where a policy can gain on the PID and where both are
  held by the aircraft (a turn at the g limit, a speed change at full thrust, the NMR's ``n_r``
  holding steps at the end of every success).

Prints JSON (also written to ``benchmarks/results/out_fly.json``, ``record.py``; ``--record-name
NAME`` writes ``NAME.json``, so that another run's policies keep a record beside it).

    python benchmarks/out_fly.py --models models/gcpo [--run NAME] [--demonstrator energy] [--goals 500]
                                 [--goal-seed 777] [--seeds 0,1] [--record-name out_fly]

An experiment's policies: ``dvc exp apply NAME && dvc checkout models/gcpo`` (from the DVC cache
that ran it), then ``--models models/gcpo --run NAME``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import record

ANGLE_BINS = (0.0, 45.0, 90.0, 135.0, 180.0)
"""edges [deg] of the bins of the angle between the start's velocity direction and the goal's"""
OUT_FLY_LENGTH = 0.8


def _direction(mu: float, chi: float) -> tuple[float, float, float]:
    m, c = math.radians(mu), math.radians(chi)
    return math.cos(m) * math.cos(c), math.cos(m) * math.sin(c), -math.sin(m)


def goal_demand(goals, start) -> tuple[list[float], list[float]]:
    """Per goal (v, mu, chi): the angle [deg] from the start's velocity direction (v0, mu0, chi0)
    to the goal's, and the speed change [m/s]."""
    u = _direction(start[1], start[2])
    angles, dv = [], []
    for v, mu, chi in goals:
        w = _direction(float(mu), float(chi))
        dot = max(-1.0, min(1.0, sum(a * b for a, b in zip(u, w))))
        angles.append(math.degrees(math.acos(dot)))
        dv.append(float(v) - float(start[0]))
    return angles, dv


def vvc_env():
    """``params.yaml``'s env section, which must be the F-16's (a one-line exit otherwise)."""
    from gcpo.config import EnvParams, load_section

    env = load_section(EnvParams, "env", record.REPO / "params.yaml")
    if not env.is_vvc:
        raise SystemExit(f"error: env.task {env.task!r}: this benchmark flies the F-16 (vvc)")
    return env


def seeded_goals(env, n_goals: int, goal_seed: int):
    """``n_goals`` goals drawn as the ``evaluate`` stage draws its own, with seed ``goal_seed``, the
    evaluate section with those two changed (its ``n_envs`` is the flights'), and the start
    condition's ``(v, mu, chi)``."""
    from gcpo.config import EvaluateParams, load_section
    from gcpo.envs import VelocityVectorControlEnv
    from gcpo.pipeline.evaluate import evaluation_goals

    p = replace(load_section(EvaluateParams, "evaluate", record.REPO / "params.yaml"), n_goals=n_goals,
                seed=goal_seed)  # fmt: skip
    probe = VelocityVectorControlEnv(**env.env_kwargs())
    obs, _ = probe.reset(seed=0)
    start = [float(x) for x in obs["achieved_goal"]]  # (v, mu, chi) of the start condition
    probe.close()
    return evaluation_goals(p, env), p, start


def angle_bins(both, angles) -> list[tuple[float, float, list[int]]]:
    """Per bin of :data:`ANGLE_BINS` (the last one closed): its edges and the positions ``j`` in
    ``both`` (goal indices) of the goals whose turn ``angles[both[j]]`` lies in it."""
    last = ANGLE_BINS[-1]
    return [(lo, hi, [j for j, i in enumerate(both) if lo <= angles[i] < hi or (hi == last and angles[i] == hi)])
            for lo, hi in zip(ANGLE_BINS, ANGLE_BINS[1:])]  # fmt: skip


def _quantiles(xs: list[float], qs=(0.1, 0.25, 0.5, 0.75, 0.9)) -> dict[str, float]:
    s = sorted(xs)
    return {f"q{int(100 * q)}": round(s[min(len(s) - 1, int(q * len(s)))], 3) for q in qs} if s else {}


def compare(pid, pol, angles, dv) -> dict:
    """The per-goal comparison of one policy's results ``pol`` with the PID's ``pid`` (EvalResults)."""
    both = [i for i in range(len(angles)) if pid.success_nmr[i] and pol.success_nmr[i]]
    ratio = [float(pol.length_nmr[i]) / float(pid.length_nmr[i]) for i in both]
    saved = [float(pid.length_nmr[i] - pol.length_nmr[i]) for i in both]

    def mean(xs):
        return round(sum(xs) / len(xs), 3) if xs else None

    bins = []
    for lo, hi, idx in angle_bins(both, angles):
        bins.append({
            "angle_deg": [lo, hi], "goals_both_succeed": len(idx),
            "pid_mean_length": mean([float(pid.length_nmr[both[j]]) for j in idx]),
            "gcpo_mean_length": mean([float(pol.length_nmr[both[j]]) for j in idx]),
            "mean_ratio": mean([ratio[j] for j in idx]),
            "share_at_most_0.8": mean([1.0 if ratio[j] <= OUT_FLY_LENGTH else 0.0 for j in idx]),
            "mean_abs_speed_change": mean([abs(dv[both[j]]) for j in idx]),
        })  # fmt: skip
    n = len(angles)
    return {
        "gcpo_success_nmr": round(float(pol.success_nmr.mean()), 4),
        "gcpo_mean_length": mean([float(x) for x, s in zip(pol.length_nmr, pol.success_nmr) if s]),
        "goals_both_succeed": len(both),
        "goals_only_pid": int(sum(1 for i in range(n) if pid.success_nmr[i] and not pol.success_nmr[i])),
        "goals_only_gcpo": int(sum(1 for i in range(n) if pol.success_nmr[i] and not pid.success_nmr[i])),
        "length_ratio_mean": mean(ratio),
        "length_ratio_quantiles": _quantiles(ratio),
        "share_ratio_at_most_0.8": mean([1.0 if x <= OUT_FLY_LENGTH else 0.0 for x in ratio]),
        "mean_steps_saved": mean(saved),
        "by_angle": bins,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--models", type=Path, required=True, help="a train_gcpo output folder (seed_<s>/ with its policy)")
    ap.add_argument("--run", default=None, help="the run the models come from, kept in the record (e.g. an experiment's name)")
    ap.add_argument("--demonstrator", default="energy")
    ap.add_argument("--goals", type=int, default=500)
    ap.add_argument("--goal-seed", type=int, default=777)
    ap.add_argument("--seeds", default="0,1")
    record.add_record_name(ap, "out_fly")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    record.check_record_name(ap, args.record_name, "out_fly")
    import torch

    from gcpo.pipeline.evaluate import ACTOR_FILES, demonstrator_actor, load_actor
    from gcpo.rl import evaluate_policy_on_goals

    torch.set_num_threads(1)
    env = vvc_env()
    seeds = [int(s) for s in args.seeds.split(",") if s]
    actor_file = ACTOR_FILES["gcpo"]
    missing = [str(args.models / f"seed_{s}") for s in seeds if not (args.models / f"seed_{s}" / actor_file).is_file()]
    if missing:
        raise SystemExit(f"error: --models {args.models}: no {actor_file} in {', '.join(missing)}")
    goals, p, start = seeded_goals(env, args.goals, args.goal_seed)
    angles, dv = goal_demand(goals, start)
    kw = {"env_kwargs": env.env_kwargs(), "n_envs": p.n_envs}
    pid = evaluate_policy_on_goals(demonstrator_actor(args.demonstrator), goals, **kw)
    print(f"PID {args.demonstrator}: {pid.success_nmr.mean():.3f}", file=sys.stderr, flush=True)
    out = {
        "models": str(args.models),
        "run": args.run,
        "goals": args.goals,
        "goal_seed": args.goal_seed,
        "start_v_mu_chi": [round(x, 3) for x in start],
        "demonstrator": args.demonstrator,
        "pid_success_nmr": round(float(pid.success_nmr.mean()), 4),
        "pid_mean_length": round(float(pid.length_nmr[pid.success_nmr].mean()), 3) if pid.success_nmr.any() else None,
        "n_r": int(env.n_r),
        "out_fly_length": OUT_FLY_LENGTH,
        "per_seed": {},
    }
    for s in seeds:
        pol = evaluate_policy_on_goals(load_actor("gcpo", str(args.models / f"seed_{s}")), goals, **kw)
        out["per_seed"][str(s)] = compare(pid, pol, angles, dv)
        print(f"seed {s}: {out['per_seed'][str(s)]['gcpo_success_nmr']:.3f}", file=sys.stderr, flush=True)
    record.save(args.record_name, out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
