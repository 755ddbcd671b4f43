"""Throughput of demonstration collection: one process vs. every core.

    python benchmarks/collect_throughput.py [--n-goals 1000] [--demonstrator energy]

Draws ``--n-goals`` goals (seeded) from the paper's grid (Table 4: v 100..300 step 10,
mu -85..85 step 5, chi -170..170 step 5, 50,715 goals), flies them once in this process
(:func:`gcpo.demos.rollout.rollout`) and once on every core (:func:`gcpo.demos.collect.collect`),
checks both give the same episodes, and prints JSON (also written to
``benchmarks/results/collect_throughput.json`` with the machine, ``record.py``): env steps/s of
each, their ratio, the mean episode length and success rate of the sample, and the time the whole
paper grid would take at each rate (``50,715 x mean length / steps/s``). ``*_cpu_per_wall`` is the CPU time used per
wall-clock second (1.0 = one busy core): below ``n_workers`` in the parallel run, other
processes were competing for the cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import record

from gcpo.config import GridParams, make_grid

PAPER_GRID = GridParams(v=(100.0, 300.0, 10.0), mu=(-85.0, 85.0, 5.0), chi=(-170.0, 170.0, 5.0))
"""the paper's demonstration grid (Table 4)"""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n-goals", type=int, default=1000, help="goals sampled from the paper grid (1000: ~1-2 min)")
    p.add_argument("--demonstrator", default="energy", help="PID demonstrator (classic or energy)")
    p.add_argument("--max-episode-steps", type=int, default=1200, help="episode cap (the collect stage's default)")
    p.add_argument("--n-workers", type=int, default=0, help="workers of the parallel run (0 = every core)")
    p.add_argument("--chunk-size", type=int, default=8, help="goals per chunk of the parallel run")
    p.add_argument("--seed", type=int, default=0, help="seed of the goal sample and the episodes")
    record.add_arguments(p)
    a = p.parse_args(argv)
    if a.n_goals < 1:
        p.error(f"--n-goals = {a.n_goals} must be >= 1")

    from gcpo.demos.collect import collect
    from gcpo.demos.rollout import make_controller, make_env, rollout

    grid = make_grid(PAPER_GRID)
    rng = np.random.default_rng(a.seed)
    goals = grid[np.sort(rng.choice(len(grid), size=min(a.n_goals, len(grid)), replace=False))]
    spec = ("pid", a.demonstrator)
    env_kwargs = {"goal_space": "hard", "reward_type": "NMR", "max_episode_steps": a.max_episode_steps}

    env, ctrl = make_env(env_kwargs), make_controller(spec)
    c0 = os.times()
    t = time.perf_counter()
    single = rollout(goals, spec, env_kwargs=env_kwargs, seed=a.seed, env=env, controller=ctrl)
    t_single = time.perf_counter() - t
    c1 = os.times()
    steps = int(sum(e.length for e in single))

    t = time.perf_counter()
    par, stats = collect(goals, spec, env_kwargs=env_kwargs, seed=a.seed, n_workers=a.n_workers,
                         chunk_size=a.chunk_size, resume_dir=None, progress=False)  # fmt: skip
    t_par = time.perf_counter() - t
    c2 = os.times()
    cpu_single = (c1.user + c1.system) - (c0.user + c0.system)
    cpu_par = (c2.user + c2.system + c2.children_user + c2.children_system) - (
        c1.user + c1.system + c1.children_user + c1.children_system
    )
    same = all(x.length == y.length and x.reason == y.reason and np.array_equal(x.actions, y.actions)
               for x, y in zip(single, par))  # fmt: skip

    mean_len = steps / len(goals)
    rate1, rate_n = steps / t_single, steps / t_par
    n_paper = len(grid)
    out = {
        "n_goals": len(goals),
        "demonstrator": a.demonstrator,
        "max_episode_steps": a.max_episode_steps,
        "env_steps": steps,
        "mean_episode_length": mean_len,
        "success_pct": 100.0 * float(np.mean([e.success for e in single])),
        "single_process_s": t_single,
        "single_process_steps_per_s": rate1,
        "single_process_cpu_per_wall": cpu_single / t_single,
        "n_workers": stats.n_workers,
        "cpu_count": os.cpu_count(),
        "all_cores_s": t_par,
        "all_cores_steps_per_s": rate_n,
        "all_cores_cpu_per_wall": cpu_par / t_par,
        "speedup": rate_n / rate1,
        "identical_results": bool(same),
        "paper_grid_goals": n_paper,
        "paper_grid_projected_s_single": n_paper * mean_len / rate1,
        "paper_grid_projected_s_all_cores": n_paper * mean_len / rate_n,
        "paper_grid_projected_h_all_cores": n_paper * mean_len / rate_n / 3600.0,
    }
    record.save("collect_throughput", out, a)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
