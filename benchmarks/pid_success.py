"""NMR success of the PID demonstrators on seeded random goals (issue: PID demonstrations).

    python benchmarks/pid_success.py [--n-goals 300] [--max-episode-steps 1200] [--seed 0]

For each demonstrator and goal space of ``--cases`` (default: classic/easy, classic/hard,
energy/hard) draws ``--n-goals`` goals uniformly from the goal space (seeded), flies each once
with the goal pinned, on every core (:func:`gcpo.demos.collect.collect`), and prints JSON (also
written to ``benchmarks/results/pid_success.json`` with the machine, ``record.py``):
success rate (NMR), mean +- std length of the successes, termination reasons, and wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import numpy as np
import record


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n-goals", type=int, default=300)
    p.add_argument("--max-episode-steps", type=int, default=1200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-workers", type=int, default=0)
    p.add_argument("--cases", default="classic:easy,classic:hard,energy:hard")
    record.add_arguments(p)
    a = p.parse_args(argv)
    if a.n_goals < 1:
        p.error(f"--n-goals = {a.n_goals} must be >= 1")

    from gcpo.demos.collect import collect
    from gcpo.envs.goals import get_goal_space

    out: dict = {"n_goals": a.n_goals, "max_episode_steps": a.max_episode_steps, "seed": a.seed, "cases": {}}
    for case in a.cases.split(","):
        demo, space = case.split(":")
        gs = get_goal_space(space)
        rng = np.random.default_rng(a.seed)
        goals = rng.uniform(gs.low, gs.high, size=(a.n_goals, 3))
        env_kwargs = {"goal_space": space, "reward_type": "NMR", "max_episode_steps": a.max_episode_steps}
        t = time.perf_counter()
        eps, _ = collect(goals, ("pid", demo), env_kwargs=env_kwargs, seed=a.seed, n_workers=a.n_workers,
                      chunk_size=8, progress=False)
        wall = time.perf_counter() - t
        ok = np.array([e.success for e in eps])
        lengths = np.array([e.length for e in eps])[ok]
        out["cases"][case] = {
            "success_rate": float(ok.mean()),
            "successes": int(ok.sum()),
            "length_mean": float(lengths.mean()) if len(lengths) else None,
            "length_std": float(lengths.std()) if len(lengths) else None,
            "reasons": dict(Counter(e.reason for e in eps)),
            "wall_s": round(wall, 2),
        }
        print(json.dumps({case: out["cases"][case]}), file=sys.stderr, flush=True)
    record.save("pid_success", out, a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
