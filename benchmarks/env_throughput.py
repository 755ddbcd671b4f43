"""Env throughput against the raw JSBSim ceiling, measured in the same run.

Prints JSON (also written to ``benchmarks/results/env_throughput.json`` with the machine,
``record.py``): raw F-16 ``run()`` calls/s, the ceiling in agent steps/s (calls/s / substeps), the
env's agent steps/s with random actions *including* resets, and their ratio.

    python benchmarks/env_throughput.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import record


def raw_run_rate(seconds: float) -> float:
    from gcpo.envs.sim import JSBSimF16

    sim = JSBSimF16()
    sim.reset()
    for node, v in zip(sim._action_nodes, sim.trim_action):
        node.set_double_value(float(v))
    run = sim.fdm.run
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(600):
            run()
        n += 600
    return n / (time.perf_counter() - t0)


def env_rate(seconds: float, seed: int = 0) -> tuple[float, int]:
    from gcpo.envs import VelocityVectorControlEnv

    env = VelocityVectorControlEnv("hard", "NMR")
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, size=(100_000, 4))
    env.reset(seed=seed)
    n = episodes = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(200):
            _, _, term, trunc, _ = env.step(actions[n % len(actions)])
            n += 1
            if term or trunc:
                env.reset()
                episodes += 1
    return n / (time.perf_counter() - t0), episodes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0, help="seconds per measurement")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    raw = raw_run_rate(args.seconds)
    ceiling = raw / 6.0
    env, episodes = env_rate(args.seconds)
    raw2 = raw_run_rate(args.seconds / 2)  # again, to see the drift of a shared machine
    ceiling = (raw + raw2) / 2 / 6.0
    out = {
        "raw_jsbsim_run_calls_per_s": round((raw + raw2) / 2, 1),
        "ceiling_agent_steps_per_s": round(ceiling, 1),
        "env_agent_steps_per_s": round(env, 1),
        "env_episodes_reset": episodes,
        "ratio_env_to_ceiling": round(env / ceiling, 3),
        "reference_flycraft_steps_per_s": [700, 1050],
    }
    record.save("env_throughput", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
