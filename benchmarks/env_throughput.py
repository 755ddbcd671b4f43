"""Env throughput against the raw JSBSim ceiling, measured in the same run.

The two measurements alternate in ``--rounds`` short slices, so that the drift of a shared
machine hits both alike. Prints JSON (also written to ``benchmarks/results/env_throughput.json``
with the machine, ``record.py``): raw F-16 ``run()`` calls/s, the ceiling in agent steps/s
(calls/s / substeps) with the F-16 holding its trim, the env's agent steps/s with random actions
*including* resets, their ratio (over all rounds, and the median and range of the rounds'
ratios), and a second ceiling: JSBSim alone flying the same kind of random actions (commands
written, ``run()`` called, resets not timed), which costs the simulator more than level flight.

    python benchmarks/env_throughput.py [--seconds 10] [--rounds 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import record


class RawRun:
    """The ceiling: one F-16 holding its trim, ``run()`` called in a tight loop."""

    def __init__(self) -> None:
        from gcpo.envs.sim import JSBSimF16

        self.sim = JSBSimF16()
        self.sim.reset()
        for node, v in zip(self.sim._action_nodes, self.sim.trim_action):
            node.set_double_value(float(v))

    def run_for(self, seconds: float) -> tuple[int, float]:
        """(``run()`` calls, seconds) of about ``seconds`` of calls."""
        run = self.sim.fdm.run
        n = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(600):
                run()
            n += 600
        return n, time.perf_counter() - t0


class RawRunRandom(RawRun):
    """JSBSim flying the env's random actions: the commands written and ``run()`` called
    ``substeps`` times per action, nothing else (resets excluded from the time); what the
    simulator alone costs on the flights the env measurement flies."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        from gcpo.envs.props import ACTION_HIGH, ACTION_LOW

        rng = np.random.default_rng(seed)
        actions = rng.uniform(ACTION_LOW, ACTION_HIGH, size=(100_000, 4)).astype(np.float32)
        self.actions = actions.astype(np.float64).tolist()
        self.k = 0
        self.steps = 0

    def run_for(self, seconds: float) -> tuple[int, float]:
        sim = self.sim
        run, nodes, substeps = sim.fdm.run, sim._action_nodes, sim.substeps
        n, spent = 0, 0.0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            if self.steps >= 400:  # the env's T_max: a fresh flight, outside the timing
                spent += _timed(sim.reset)
                self.steps = 0
            a = self.actions[self.k % len(self.actions)]
            self.k += 1
            self.steps += 1
            for node, v in zip(nodes, a):
                node.set_double_value(v)
            for _ in range(substeps):
                run()
            n += substeps
        return n, time.perf_counter() - t0 - spent


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


class RandomStepper:
    """An env on pre-drawn random actions, resetting when an episode ends; ``batch`` steps between
    clock reads."""

    def __init__(self, env, actions: np.ndarray, seed: int = 0, batch: int = 200) -> None:
        self.env, self.actions, self.batch = env, actions, batch
        self.env.reset(seed=seed)
        self.k = 0
        self.episodes = 0

    def run_for(self, seconds: float) -> tuple[int, float]:
        """(agent steps, seconds) of about ``seconds`` of steps, resets included."""
        env, acts = self.env, self.actions
        n = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(self.batch):
                _, _, term, trunc, _ = env.step(acts[self.k % len(acts)])
                self.k += 1
                n += 1
                if term or trunc:
                    env.reset()
                    self.episodes += 1
        return n, time.perf_counter() - t0


class EnvRun(RandomStepper):
    """The env on random actions (uniform in the action box), resetting when an episode ends."""

    def __init__(self, seed: int = 0) -> None:
        from gcpo.envs import VelocityVectorControlEnv

        env = VelocityVectorControlEnv("hard", "NMR")
        rng = np.random.default_rng(seed)
        actions = rng.uniform(env.action_space.low, env.action_space.high, size=(100_000, 4)).astype(np.float32)
        super().__init__(env, actions, seed)


def env_rate(seconds: float, seed: int = 0) -> tuple[float, int]:
    """(agent steps/s, episodes reset) of the env alone for ``seconds``."""
    e = EnvRun(seed)
    n, t = e.run_for(seconds)
    return n / t, e.episodes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of each measurement, in all")
    ap.add_argument("--rounds", type=int, default=10, help="slices the two measurements alternate in")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    raw, rand, env = RawRun(), RawRunRandom(), EnvRun()
    raw.run_for(0.2), rand.run_for(0.2), env.run_for(0.2)  # warm them up
    # interleaved in short slices, so that the drift of a shared machine hits all alike
    slice_s = args.seconds / args.rounds
    raw_n = raw_t = env_n = env_t = rand_n = rand_t = 0.0
    ratios = []
    for _ in range(args.rounds):
        rn, rt = raw.run_for(slice_s)
        en, et = env.run_for(slice_s)
        qn, qt = rand.run_for(slice_s / 2)
        raw_n, raw_t, env_n, env_t = raw_n + rn, raw_t + rt, env_n + en, env_t + et
        rand_n, rand_t = rand_n + qn, rand_t + qt
        ratios.append((en / et) / (rn / rt / 6.0))
    ceiling = raw_n / raw_t / 6.0
    ceiling_random = rand_n / rand_t / 6.0
    rate = env_n / env_t
    out = {
        "raw_jsbsim_run_calls_per_s": round(raw_n / raw_t, 1),
        "ceiling_agent_steps_per_s": round(ceiling, 1),
        "env_agent_steps_per_s": round(rate, 1),
        "env_episodes_reset": env.episodes,
        "ratio_env_to_ceiling": round(rate / ceiling, 3),
        "ratio_per_round_median": round(float(np.median(ratios)), 3),
        "ratio_per_round_min_max": [round(min(ratios), 3), round(max(ratios), 3)],
        "ceiling_random_actions_agent_steps_per_s": round(ceiling_random, 1),
        "ratio_env_to_random_actions_ceiling": round(rate / ceiling_random, 3),
        "rounds": args.rounds,
        "target_ratio_env_to_ceiling": 0.8,
        "reference_flycraft_steps_per_s": [700, 1050],
    }
    record.save("env_throughput", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
