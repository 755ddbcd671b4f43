"""The tasks' envs (Reach, PointMaze) against the simulator env each wraps, measured in the same run.

For each task, ``gcpo.tasks``' env (its goal handling, the episode's path and the NMR judged on
it) and the env it wraps (panda-gym's ``PandaReachEnv``; Gymnasium-Robotics' ``PointMazeEnv``,
the same instance) take the same random actions, alternating in ``--rounds`` short slices so that
the drift of a shared machine hits both alike; resets are included in both. Prints JSON (also
written to ``benchmarks/results/task_env_throughput.json`` with the machine, ``record.py``): per
task the agent steps/s of both, their ratio (over all rounds, and the median and range of the
rounds' ratios), and the PPO budget one core steps in an hour at the wrapper's rate (what sizes
``scripts/table7.sh``'s budgets).

    python benchmarks/task_env_throughput.py [--seconds 10] [--rounds 10] [--task reach pointmaze]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import record
from env_throughput import RandomStepper


def stepper(env, n_act: int, seed: int) -> RandomStepper:
    """Random actions uniform in [-1, 1] on ``env`` (50 steps between clock reads)."""
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(50_000, n_act)).astype(np.float32)
    return RandomStepper(env, actions, seed, batch=50)


class Capped:
    """The wrapped simulator env with the task's episode cap (its own envs never truncate)."""

    def __init__(self, env, max_episode_steps: int) -> None:
        self.env, self.cap, self.t = env, max_episode_steps, 0

    def reset(self, seed: int | None = None):
        self.t = 0
        return self.env.reset(seed=seed)

    def step(self, a):
        self.t += 1
        obs, r, term, trunc, info = self.env.step(a)
        return obs, r, term, trunc or self.t >= self.cap, info


def measure(task: str, seconds: float, rounds: int) -> dict:
    from gcpo.tasks import make_goal_env

    t_max = {"reach": 100, "pointmaze": 800}[task]
    ours = make_goal_env({"task": task, "reward_type": "NMR", "max_episode_steps": t_max})
    other = make_goal_env({"task": task, "reward_type": "NMR", "max_episode_steps": t_max})
    wrapped = Capped(other._env, t_max)  # the simulator env gcpo's wraps (a second instance)
    a, b = stepper(ours, ours.action_dim, 0), stepper(wrapped, ours.action_dim, 0)
    a.run_for(0.2), b.run_for(0.2)  # warm up
    slice_s = seconds / rounds
    an = at = bn = bt = 0.0
    ratios = []
    for _ in range(rounds):
        n1, t1 = a.run_for(slice_s)
        n2, t2 = b.run_for(slice_s)
        an, at, bn, bt = an + n1, at + t1, bn + n2, bt + t2
        ratios.append((n1 / t1) / (n2 / t2))
    ours.close()
    other.close()
    rate = an / at
    return {
        "env_agent_steps_per_s": round(rate, 1),
        "wrapped_env_agent_steps_per_s": round(bn / bt, 1),
        "ratio_env_to_wrapped": round(rate / (bn / bt), 3),
        "ratio_per_round_median": round(float(np.median(ratios)), 3),
        "ratio_per_round_min_max": [round(min(ratios), 3), round(max(ratios), 3)],
        "episodes_reset": a.episodes,
        "max_episode_steps": t_max,
        "env_steps_per_core_hour": int(rate * 3600),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of each measurement, in all")
    ap.add_argument("--rounds", type=int, default=10, help="slices the two measurements alternate in")
    ap.add_argument("--task", nargs="+", default=["reach", "pointmaze"], choices=["reach", "pointmaze"])
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    out = {task: measure(task, args.seconds, args.rounds) for task in args.task}
    out["rounds"] = args.rounds
    record.save("task_env_throughput", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
