"""How much shorter than the energy PID can its own control law fly each goal? A per-goal gain search.

The out-fly target asks a policy for successes in at most 0.8 of the energy PID's steps on the
same goals. This benchmark measures the room the aircraft leaves for that, with the PID's own
control law as the probe: it flies the default ``energy`` PID and ``--variants`` random gain
sets of it (every gain of :data:`GAINS` scaled by its own log-uniform factor in
``[1 / --spread, --spread]``, drawn with ``--seed``) on the same ``--goals`` seeded goals of
``params.yaml``'s desired space (seed ``--goal-seed``, 777 by default: not the ``evaluate``
stage's set), and keeps, per goal, the shortest success of any of them. That per-goal best is an
oracle: it picks each goal's gains after seeing every flight, so no single controller of the
family does better on every goal. It prints:

- the default PID's NMR success and mean length of successes;
- the oracle's success (a goal counts when any gain set reaches it), and on the goals the
  default reaches: the oracle's length over the default's (mean, quantiles), the share of goals
  at most 0.8 of it (:data:`OUT_FLY_LENGTH`), by the angle between the start's velocity
  direction and the goal's (:data:`out_fly.ANGLE_BINS`);
- the best single gain set (the highest success, then the shortest mean length on the goals the
  default reaches), its gains and the same figures;
- the share of a success's steps that the NMR's ``n_r`` holding steps take (no controller can
  shorten those).

Prints JSON (also written to ``benchmarks/results/pid_headroom.json``, ``record.py``; ``--record-name
NAME`` writes ``NAME.json``, so that a wider search keeps its record beside it).

    python benchmarks/pid_headroom.py [--goals 300] [--variants 48] [--spread 2.0] [--seed 0]
                                      [--goal-seed 777] [--record-name pid_headroom]
"""

from __future__ import annotations

import argparse
import math
import sys
from functools import partial

import numpy as np

import out_fly
import record

GAINS = ("k_dir", "omega_max", "k_bank", "kp_roll", "a_roll", "r_min", "omega_pull", "drag_cruise", "drag_pull",
         "kp_v", "t_min", "blend_angle")  # fmt: skip
"""the :class:`gcpo.demos.pid.EnergyGains` fields the search scales: the steering law, its turn-rate
model and the speed law (not the mode thresholds, which are off by default)"""
OUT_FLY_LENGTH = out_fly.OUT_FLY_LENGTH


def gain_sets(n: int, spread: float, seed: int) -> list[dict[str, float]]:
    """``n`` gain overrides of the energy PID: each gain of :data:`GAINS` times its own factor,
    log-uniform in ``[1 / spread, spread]`` (seeded: the same arguments give the same sets)."""
    from gcpo.demos.pid import EnergyGains

    if n < 1 or not spread >= 1.0:
        raise ValueError(f"variants = {n}, spread = {spread}; allowed: variants >= 1, spread >= 1")
    base = EnergyGains()
    rng = np.random.default_rng(seed)
    logs = rng.uniform(-math.log(spread), math.log(spread), size=(n, len(GAINS)))
    return [{g: float(getattr(base, g) * math.exp(x)) for g, x in zip(GAINS, row)} for row in logs]


def _mean(xs) -> float | None:
    xs = list(xs)
    return round(float(np.mean(xs)), 3) if xs else None


def headroom(default_len: np.ndarray, default_ok: np.ndarray, lens: np.ndarray, oks: np.ndarray,
             angles: list[float], *, with_default: bool = True) -> dict:  # fmt: skip
    """Per goal, the shortest success among k gain sets against the default PID's: ``default_len``
    / ``default_ok`` (n,) the default's NMR lengths and successes, ``lens`` / ``oks`` (k, n) the
    sets', ``angles`` (n,) each goal's turn [deg]. ``with_default``: the default is one of the
    candidates (the oracle: a goal is reached when any of them reaches it, and its length is never
    above the default's); without, the sets alone, compared on the goals both they and the default
    reach (one gain set's own figures, with k = 1)."""
    best = np.where(oks, lens, np.iinfo(np.int64).max).min(axis=0)
    reached = oks.any(axis=0)
    if with_default:
        reached = reached | default_ok
        best = np.where(default_ok, np.minimum(best, default_len), best)
    both = np.flatnonzero(default_ok & reached)
    ratio = best[both] / default_len[both]
    bins = []
    for lo, hi, sel in out_fly.angle_bins(both, angles):
        bins.append({
            "angle_deg": [lo, hi], "goals": len(sel),
            "pid_mean_length": _mean(default_len[both[sel]]), "mean_length": _mean(best[both[sel]]),
            "mean_ratio": _mean(ratio[sel]), f"share_at_most_{OUT_FLY_LENGTH}": _mean(ratio[sel] <= OUT_FLY_LENGTH),
        })  # fmt: skip
    return {
        "success_nmr": round(float(reached.mean()), 4),
        "goals_reached_not_by_the_pid": int((reached & ~default_ok).sum()),
        "goals_compared": int(len(both)),
        "mean_length_on_compared_goals": _mean(best[both]),
        "pid_mean_length_on_compared_goals": _mean(default_len[both]),
        "length_ratio_mean": _mean(ratio),
        "length_ratio_quantiles": out_fly._quantiles([float(x) for x in ratio]),
        f"share_ratio_at_most_{OUT_FLY_LENGTH}": _mean(ratio <= OUT_FLY_LENGTH),
        "by_angle": bins,
    }


def best_single(default_len: np.ndarray, default_ok: np.ndarray, lens: np.ndarray, oks: np.ndarray) -> int:
    """The index of the gain set with the highest success, ties broken by the shortest mean length
    on the goals the default PID reaches (a failure there counts as the episode limit)."""
    both = default_ok[None, :]
    cost = np.where(oks & both, lens, np.where(both, 10**6, 0)).sum(axis=1)
    order = sorted(range(len(oks)), key=lambda k: (-int(oks[k].sum()), int(cost[k])))
    return order[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goals", type=int, default=300)
    ap.add_argument("--goal-seed", type=int, default=777)
    ap.add_argument("--variants", type=int, default=48)
    ap.add_argument("--spread", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0, help="the seed of the gain sets")
    record.add_record_name(ap, "pid_headroom")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    record.check_record_name(ap, args.record_name, "pid_headroom")
    if args.goals < 1:
        ap.error(f"--goals {args.goals}: allowed: >= 1")
    try:
        sets = gain_sets(args.variants, args.spread, args.seed)
    except ValueError as e:
        ap.error(str(e))
    import torch

    from gcpo.demos.rollout import make_controller
    from gcpo.rl.evaluation import Controllers, GoalEvaluator

    torch.set_num_threads(1)
    env = out_fly.vvc_env()
    goals, p, start = out_fly.seeded_goals(env, args.goals, args.goal_seed)
    angles, _ = out_fly.goal_demand(goals, start)
    ev = GoalEvaluator(env_kwargs=env.env_kwargs(), n_envs=p.n_envs)

    def fly(gains: dict[str, float]):
        r = ev.evaluate(Controllers(make=partial(make_controller, ("pid", "energy", gains))), goals)
        return np.asarray(r.length_nmr, dtype=np.int64), np.asarray(r.success_nmr, dtype=bool)

    d_len, d_ok = fly({})
    print(f"default energy PID: {d_ok.mean():.3f}", file=sys.stderr, flush=True)
    lens, oks = np.zeros((len(sets), len(goals)), dtype=np.int64), np.zeros((len(sets), len(goals)), dtype=bool)
    for k, g in enumerate(sets):
        lens[k], oks[k] = fly(g)
        print(f"gain set {k + 1}/{len(sets)}: {oks[k].mean():.3f}", file=sys.stderr, flush=True)
    b = best_single(d_len, d_ok, lens, oks)
    out = {
        "goals": args.goals,
        "goal_seed": args.goal_seed,
        "variants": args.variants,
        "spread": args.spread,
        "seed": args.seed,
        "gains_scaled": list(GAINS),
        "start_v_mu_chi": [round(x, 3) for x in start],
        "n_r": int(env.n_r),
        "pid_success_nmr": round(float(d_ok.mean()), 4),
        "pid_mean_length": _mean(d_len[d_ok]),
        "n_r_share_of_pid_length": _mean(env.n_r / d_len[d_ok]),
        "variant_success_nmr_quantiles": out_fly._quantiles([float(x) for x in oks.mean(axis=1)]),
        "oracle": headroom(d_len, d_ok, lens, oks, angles),
        "best_single": {
            "gains": {g: round(v, 4) for g, v in sets[b].items()},
            **headroom(d_len, d_ok, lens[b:b + 1], oks[b:b + 1], angles, with_default=False),
        },
    }
    record.save(args.record_name, out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
