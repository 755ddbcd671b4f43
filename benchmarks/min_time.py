"""How short can the F-16 fly each goal at all? A per-goal trajectory search against the energy PID.

The out-fly target asks a policy for successes in at most 0.8 of the energy PID's steps on the
same goals. ``pid_headroom.py`` probes the room for that with the PID's own control law (gain
sets); this benchmark drops the control law and searches the action sequence itself, so that
what it finds bounds what any policy can gain from the start condition the env always resets to.

Per goal (``--goals`` seeded goals of ``params.yaml``'s desired space, seed ``--goal-seed``, 777
by default: not the ``evaluate`` stage's set), it flies the energy PID (NMR, its success length
``L``), then runs the cross-entropy method over open-loop action sequences: the PID's own actions
plus a piecewise-linear offset with a knot every ``--knot`` steps, each knot a 4-vector (aileron,
elevator, rudder, throttle, in the env's action units; clipped to the action box). The offsets
start at 0 (the PID's flight replayed: the simulator is deterministic, so the replay must succeed
in exactly ``L`` steps, which the benchmark checks), ``--pop`` samples per iteration from a
Gaussian of standard deviation ``--sigma`` per knot, the best ``--elite`` share refits it, for
``--iters`` iterations, the best sequence found so far kept in every population. A flight is
scored by its NMR success length; one that does not succeed within ``L`` steps scores ``L + 1``
plus ``100 ×`` its smallest goal distance (``+ 100`` when it crashed or left the envelope), so
the search is pulled towards the goal before it finds a shorter success.

``--restarts R`` runs the search R times more, each ``--iters`` long, from the best flight found
so far with the first spread (a local search that has settled can leave its basin that way).
``--start-models DIR --start-seed S`` starts each search from a trained policy's flight instead
(its ``seed_S`` policy, flown by the evaluator, its clipped actions replayed) wherever that flight
is a success shorter than the PID's: another basin than the PID's flight, so two searches that
end at the same ratio from both starts say more than one.

A found sequence is a real flight of the env (the same ``step`` a policy uses), so its length is
achievable: the search bounds the shortest flight from above. It is a local search around the
PID's flight; a shorter flight of another shape may exist, so a search that finds no 0.8 is
evidence, not proof, that the aircraft leaves no such room. It prints, on the goals the PID
reaches: the search's length over the PID's (mean, quantiles), the share of goals at most 0.8
of it (:data:`OUT_FLY_LENGTH`), the same by the angle between the start's velocity direction and
the goal's (:data:`out_fly.ANGLE_BINS`), and the share of a success's steps that the NMR's
``n_r`` holding steps take (no controller can shorten those).

Prints JSON (also written to ``benchmarks/results/min_time.json``, ``record.py``; ``--record-name
NAME`` writes ``NAME.json``).

    python benchmarks/min_time.py [--goals 16] [--goal-seed 777] [--pop 64] [--iters 60]
                                  [--knot 10] [--sigma 0.4] [--elite 0.15] [--seed 0]
                                  [--restarts 0] [--start-models DIR --start-seed S]

About 8 minutes on one core with the defaults (``min_time_long.json`` is their record; the
wider search ``--sigma 1.0 --knot 5``, ``min_time_wide.json``, ends at the same ratio).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

import out_fly
import record

OUT_FLY_LENGTH = out_fly.OUT_FLY_LENGTH
FAIL_WEIGHT = 100.0
"""the score a failed flight adds per unit of its smallest goal distance (and once more on a crash)"""


def _at_least(n):
    def ok(x):
        return x >= n

    ok.__doc__ = f">= {n}"
    return ok


def _share(x):
    """> 0 and < 1"""
    return 0 < x < 1


def _positive(x):
    """> 0"""
    return x > 0


OPTIONS = (
    ("--goals", int, 16, _at_least(1), "goals of the desired space"),
    ("--goal-seed", int, 777, _at_least(0), "the seed of the goals (not the evaluate stage's)"),
    ("--pop", int, 64, _at_least(4), "flights per iteration of the search"),
    ("--iters", int, 60, _at_least(1), "iterations of the search per goal"),
    ("--knot", int, 10, _at_least(1), "steps between the knots of the offset"),
    ("--sigma", float, 0.4, _positive, "the first standard deviation, in half action ranges"),
    ("--elite", float, 0.15, _share, "the share of a population that refits the search"),
    ("--seed", int, 0, _at_least(0), "the seed of the search"),
    ("--restarts", int, 0, _at_least(0), "restarts of the search from its best flight with the first spread, each --iters long"),
)
"""the search's options: flag, type, default, the check of its value (its docstring says what is
allowed) and what it sets"""


def fly_pid(env, goal, demonstrator: str = "energy") -> tuple[np.ndarray, int | None]:
    """The PID's flight to ``goal``: its actions ``(T, 4)`` and its NMR success length (``None`` when
    it failed)."""
    from gcpo.demos.pid import make_demonstrator

    pid = make_demonstrator(demonstrator)  # as the evaluate stage builds it
    obs, _ = env.reset(seed=0, options={"goal": goal})
    pid.reset(np.asarray(goal, dtype=np.float64))
    actions = []
    while True:
        a = np.asarray(pid.act(obs), dtype=np.float64)
        actions.append(a)
        obs, _, terminated, truncated, info = env.step(a.astype(np.float32))
        if terminated or truncated:
            return np.array(actions), (int(info["steps"]) if info["is_success"] else None)


def policy_flights(models: Path, seed: int, goals, env_p, n_envs: int) -> list[tuple[np.ndarray, int | None]]:
    """Per goal, a trained policy's deterministic flight: its clipped actions ``(T, 4)`` and its NMR
    success length (``None`` when it failed), flown by the evaluator
    (:func:`gcpo.rl.evaluate_policy_on_goals`)."""
    import torch

    from gcpo.pipeline.evaluate import ACTOR_FILES, load_actor
    from gcpo.rl import evaluate_policy_on_goals

    torch.set_num_threads(1)
    folder = models / f"seed_{seed}"
    if not (folder / ACTOR_FILES["gcpo"]).is_file():
        raise SystemExit(f"error: --start-models {models}: no {ACTOR_FILES['gcpo']} in {folder}")
    ev = evaluate_policy_on_goals(load_actor("gcpo", str(folder)), goals, env_kwargs=env_p.env_kwargs(),
                                  n_envs=n_envs, record_actions=True)  # fmt: skip
    return [(np.asarray(a, dtype=np.float64), int(n) if ok else None)
            for a, n, ok in zip(ev.actions_nmr, ev.length_nmr, ev.success_nmr)]  # fmt: skip


def offsets(theta: np.ndarray, horizon: int, knot: int) -> np.ndarray:
    """The piecewise-linear offsets ``(horizon, 4)`` through the knots ``theta`` ``(K, 4)``, knot
    ``k`` at step ``k * knot``."""
    t = np.arange(horizon) / knot
    k = np.minimum(t.astype(np.int64), theta.shape[0] - 2)
    w = (t - k)[:, None]
    return (1.0 - w) * theta[k] + w * theta[k + 1]


def replay(env, goal, actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """Fly ``actions`` (clipped to the box) open loop from the reset: the NMR success length, or the
    failure score ``len(actions) + 1 + FAIL_WEIGHT * (smallest distance [+ 1 on a crash])``."""
    env.reset(seed=0, options={"goal": goal})
    best_d = math.inf
    seq = np.clip(actions, low, high).astype(np.float32)
    for a in seq:
        _, _, terminated, truncated, info = env.step(a)
        d = info["distance"]
        if d < best_d:
            best_d = d
        if info["is_success"]:
            return float(info["steps"])
        if terminated or truncated:
            return len(seq) + 1 + FAIL_WEIGHT * ((best_d if math.isfinite(best_d) else 10.0) + 1.0)
    return len(seq) + 1 + FAIL_WEIGHT * best_d


def search(env, goal, pid_actions: np.ndarray, length: int, args, rng: np.random.Generator):
    """The cross-entropy search around a start flight (the PID's or a policy's, ``length`` steps;
    ``args.restarts`` times more from the best flight so far with the first spread): the shortest
    success length it found, the score of the start's replay and the best score after each iteration."""
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW

    low, high = ACTION_LOW.astype(np.float64), ACTION_HIGH.astype(np.float64)
    base = pid_actions[:length]
    n_knots = length // args.knot + 2
    mu = np.zeros((n_knots, 4))
    sigma0 = np.full((n_knots, 4), args.sigma) * (high - low) / 2.0
    sigma = sigma0.copy()
    best_theta, best = mu.copy(), replay(env, goal, base, low, high)
    replayed = best
    n_elite = max(2, int(round(args.elite * args.pop)))
    history = []
    for it in range(args.iters * (1 + args.restarts)):
        if it and it % args.iters == 0:  # a restart: around the best flight so far, with the first spread
            mu, sigma = best_theta.copy(), sigma0.copy()
        thetas = mu + sigma * rng.standard_normal((args.pop, n_knots, 4))
        thetas[0] = best_theta
        scores = np.array([replay(env, goal, base + offsets(th, length, args.knot), low, high) for th in thetas])
        order = np.argsort(scores, kind="stable")
        if scores[order[0]] < best:
            best, best_theta = float(scores[order[0]]), thetas[order[0]].copy()
        elite = thetas[order[:n_elite]]
        mu = 0.8 * elite.mean(axis=0) + 0.2 * mu
        sigma = np.maximum(0.8 * elite.std(axis=0) + 0.2 * sigma, 0.02 * (high - low) / 2.0)
        history.append(best)
    return best, replayed, history


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for flag, kind, default, allowed, text in OPTIONS:
        ap.add_argument(flag, type=kind, default=default, help=f"{text} (default {default}; allowed: {allowed.__doc__})")
    ap.add_argument("--demonstrator", default="energy")
    ap.add_argument("--start-models", type=Path, default=None,
                    help="a train_gcpo output folder: start each search from its policy's flight where that is a "
                         "success shorter than the PID's (another basin than the PID's flight)")
    ap.add_argument("--start-seed", type=int, default=0, help="the seed_<s> policy of --start-models")
    record.add_record_name(ap, "min_time")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    record.check_record_name(ap, args.record_name, "min_time")
    for flag, _, _, allowed, _ in OPTIONS:
        value = getattr(args, flag[2:].replace("-", "_"))
        if not allowed(value):
            ap.error(f"{flag} {value}: allowed: {allowed.__doc__}")
    from gcpo.envs import VelocityVectorControlEnv

    env_p = out_fly.vvc_env()
    goals, ev_p, start = out_fly.seeded_goals(env_p, args.goals, args.goal_seed)
    angles, _ = out_fly.goal_demand(goals, start)
    starts = policy_flights(args.start_models, args.start_seed, goals, env_p, ev_p.n_envs) if args.start_models else None
    env = VelocityVectorControlEnv(**env_p.env_kwargs())
    rows, t0 = [], time.perf_counter()
    for i, goal in enumerate(goals):
        goal = [float(x) for x in goal]
        actions, length = fly_pid(env, goal, args.demonstrator)
        if length is None:
            rows.append({"goal": goal, "pid_length": None})
            continue
        base, base_len, origin = actions, length, "pid"
        if starts is not None and starts[i][1] is not None and starts[i][1] < length:
            base, base_len, origin = starts[i][0], starts[i][1], "policy"
        best, replayed, history = search(env, goal, base, base_len, args, np.random.default_rng([args.seed, i]))
        rows.append({"goal": [round(x, 3) for x in goal], "angle_deg": round(angles[i], 1), "pid_length": length,
                     "start": origin, "start_length": base_len, "replay_length": replayed, "best_length": best,
                     "ratio": round(best / length, 4), "history": history})  # fmt: skip
        print(f"goal {i + 1}/{len(goals)} (turn {angles[i]:.0f} deg): PID {length}, start ({origin}) {base_len}, "
              f"search {best:.0f} ({best / length:.3f}) [{time.perf_counter() - t0:.0f} s]", file=sys.stderr, flush=True)  # fmt: skip
    env.close()
    n_iters = args.iters * (1 + args.restarts)
    reached = [i for i, r in enumerate(rows) if r["pid_length"] is not None]  # rows[i] is goal i's
    ok = [rows[i] for i in reached]
    ratios = [r["ratio"] for r in ok]
    pid_mean = float(np.mean([r["pid_length"] for r in ok])) if ok else None
    by_angle = []
    for lo, hi, idx in out_fly.angle_bins(reached, angles):
        sel = [ok[j] for j in idx]
        if sel:
            by_angle.append({"angle_deg": [lo, hi], "goals": len(sel),
                             "pid_mean_length": round(float(np.mean([r["pid_length"] for r in sel])), 2),
                             "mean_ratio": round(float(np.mean([r["ratio"] for r in sel])), 4),
                             "share_at_most_0.8": round(float(np.mean([r["ratio"] <= OUT_FLY_LENGTH for r in sel])), 4)})  # fmt: skip
    out = {
        "goals": args.goals,
        "goal_seed": args.goal_seed,
        "search": {"pop": args.pop, "iters": args.iters, "knot": args.knot, "sigma": args.sigma,
                   "elite": args.elite, "seed": args.seed, "restarts": args.restarts,
                   "demonstrator": args.demonstrator},  # fmt: skip
        "start_v_mu_chi": [round(x, 3) for x in start],
        "n_r": int(env_p.n_r),
        "pid_successes": len(ok),
        "replays_match_the_start": all(r["replay_length"] == r["start_length"] for r in ok),
        "start_models": None if args.start_models is None else str(args.start_models),
        "starts_from_the_policy": sum(r["start"] == "policy" for r in ok),
        "start_mean_length": round(float(np.mean([r["start_length"] for r in ok])), 2) if ok else None,
        "pid_mean_length": round(pid_mean, 2) if ok else None,
        "search_mean_length": round(float(np.mean([r["best_length"] for r in ok])), 2) if ok else None,
        "length_ratio_mean": round(float(np.mean(ratios)), 4) if ok else None,
        "ratio_of_mean_lengths": round(float(np.mean([r["best_length"] for r in ok])) / pid_mean, 4) if ok else None,
        "length_ratio_quantiles": out_fly._quantiles(ratios) if ok else None,
        "share_ratio_at_most_0.8": round(float(np.mean([x <= OUT_FLY_LENGTH for x in ratios])), 4) if ok else None,
        "n_r_share_of_pid_length": round(float(np.mean([env_p.n_r / r["pid_length"] for r in ok])), 4) if ok else None,
        "by_angle": by_angle,
        "ratio_of_means_by_iteration": {str(k): round(float(np.mean([min(r["history"][k - 1], r["pid_length"]) for r in ok]))
                                                      / pid_mean, 4)
                                        for k in sorted({1, 2, 5, 10, 20, 40, 80, 120, 160, args.iters, n_iters})
                                        if k <= n_iters} if ok else None,
        "seconds": round(time.perf_counter() - t0, 1),
        "per_goal": rows,
    }
    record.save(args.record_name, out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
