"""Where a training step's time goes: KL-PPO + curriculum, one process, per agent step.

Trains ``params.yaml``'s ``train_gcpo`` learner (the budget below, its curriculum's evaluations
every ``eval_freq`` steps included) with timers around its parts, and prints per training step
(training steps / the parts' wall time, in microseconds):

- ``jsbsim``: JSBSim's ``run()`` calls and property reads and writes (``JSBSimF16.step_values``),
  in the training envs and in the curriculum's evaluation envs;
- ``vec_env_python``: the rest of the training vec env's step (the env's own Python, the
  ``Monitor`` and observation wrappers, the ``DummyVecEnv`` loop);
- ``rollout_forward``: the policy's forward pass in the rollouts (actions, values, log-probs);
- ``ppo_update``: ``KLRegularizedPPO.train`` (the epochs of minibatch gradient steps);
- ``curriculum_python``: the curriculum's evaluation rounds, mixture fits and goal sampling,
  less their JSBSim time;
- ``other``: the rest of SB3's ``collect_rollouts`` (buffer, callbacks, bookkeeping).

The JSBSim time is also given per ``step_values`` call, beside the same call's time in a single
env stepped alone in this process (the cost of 16 simulators and a learner sharing one core's
caches). The timers add about a microsecond per call. Prints JSON (also written to
``benchmarks/results/train_profile.json``, ``record.py``).

    python benchmarks/train_profile.py [--steps 200000]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import record


class _Timer:
    def __init__(self) -> None:
        self.s = 0.0
        self.calls = 0

    def wrap(self, fn):
        pc = time.perf_counter

        def timed(*a, **k):
            t = pc()
            try:
                return fn(*a, **k)
            finally:
                self.s += pc() - t
                self.calls += 1

        return timed


def single_env_jsbsim_us(steps: int = 20_000) -> float:
    """JSBSim's time per agent step of one env stepped alone (random actions, resets excluded)."""
    import numpy as np

    from gcpo.envs import VelocityVectorControlEnv

    env = VelocityVectorControlEnv("hard", "NMR")
    sim = env.sim
    t = _Timer()
    sim.step_values = t.wrap(sim.step_values)  # type: ignore[method-assign]
    env._step_values = sim.step_values
    rng = np.random.default_rng(0)
    acts = rng.uniform(env.action_space.low, env.action_space.high, size=(steps, 4)).astype(np.float32)
    env.reset(seed=0)
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return 1e6 * t.s / t.calls


def profile(steps: int, seed: int) -> dict:
    import torch

    import gcpo.rl.kl_ppo as kl_ppo
    import gcpo.rl.policies as policies
    from gcpo.config import EnvParams, TrainParams, load_section
    from gcpo.envs.sim import JSBSimF16
    from gcpo.pipeline.models import build_kl_ppo
    from gcpo.pipeline.train import make_curriculum
    from gcpo.rl import CurriculumCallback

    torch.set_num_threads(1)
    env = load_section(EnvParams, "env")
    tp = load_section(TrainParams, "train_gcpo")
    ppo = replace(tp.ppo, total_steps=steps)
    timers = {k: _Timer() for k in ("jsbsim", "vec_env", "forward", "update", "curriculum")}
    orig = {
        "step_values": JSBSimF16.step_values,
        "rollout_forward": policies.rollout_forward,
        "train": kl_ppo.KLRegularizedPPO.train,
        "evaluate_and_update": CurriculumCallback.evaluate_and_update,
    }
    JSBSimF16.step_values = timers["jsbsim"].wrap(orig["step_values"])  # type: ignore[method-assign]
    policies.rollout_forward = lambda p: (lambda f: None if f is None else timers["forward"].wrap(f))(
        orig["rollout_forward"](p)
    )
    kl_ppo.KLRegularizedPPO.train = timers["update"].wrap(orig["train"])  # type: ignore[method-assign]
    timed_round = timers["curriculum"].wrap(orig["evaluate_and_update"])
    CurriculumCallback.evaluate_and_update = timed_round  # type: ignore[method-assign]
    try:
        model = build_kl_ppo(env=env, ppo=ppo, seed=seed)
        venv = model.get_env()
        venv.step_wait = timers["vec_env"].wrap(venv.step_wait)  # type: ignore[method-assign]
        cur = make_curriculum(tp.curriculum, env, seed, None)
        callback = CurriculumCallback(
            curriculum=cur, env_kwargs=env.env_kwargs(), eval_freq=tp.curriculum.eval_freq,
            n_eval_goals=tp.curriculum.n_eval_goals, seed=seed,
        )  # fmt: skip
        jsb_in_vec = _Timer()  # JSBSim time inside the training vec env's steps
        vec_step = venv.step_wait

        def step_wait():
            before = timers["jsbsim"].s
            out = vec_step()
            jsb_in_vec.s += timers["jsbsim"].s - before
            return out

        venv.step_wait = step_wait  # type: ignore[method-assign]
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps, callback=[callback])
        wall = time.perf_counter() - t0
        n = model.num_timesteps
        if timers["forward"].calls == 0:
            raise RuntimeError("the rollouts did not use rollout_forward: SB3's own forward ran")
    finally:
        JSBSimF16.step_values = orig["step_values"]  # type: ignore[method-assign]
        policies.rollout_forward = orig["rollout_forward"]
        kl_ppo.KLRegularizedPPO.train = orig["train"]  # type: ignore[method-assign]
        CurriculumCallback.evaluate_and_update = orig["evaluate_and_update"]  # type: ignore[method-assign]

    def us(s: float) -> float:
        return round(1e6 * s / n, 1)

    jsb_eval = timers["jsbsim"].s - jsb_in_vec.s
    parts = {
        "jsbsim": us(timers["jsbsim"].s),
        "vec_env_python": us(timers["vec_env"].s - jsb_in_vec.s),
        "rollout_forward": us(timers["forward"].s),
        "ppo_update": us(timers["update"].s),
        "curriculum_python": us(timers["curriculum"].s - jsb_eval),
    }
    parts["other"] = round(us(wall) - sum(parts.values()), 1)
    return {
        "steps": n,
        "steps_per_s": round(n / wall, 1),
        "us_per_step": us(wall),
        "parts_us_per_step": parts,
        "parts_share": {k: round(v / us(wall), 3) for k, v in parts.items()},
        "jsbsim_us_per_call_in_training": round(1e6 * timers["jsbsim"].s / timers["jsbsim"].calls, 1),
        "jsbsim_calls_per_step": round(timers["jsbsim"].calls / n, 3),
        "curriculum_rounds": timers["curriculum"].calls,
        "ppo_updates": timers["update"].calls,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    out = profile(args.steps, args.seed)
    out["jsbsim_us_per_call_single_env"] = round(single_env_jsbsim_us(), 1)
    record.save("train_profile", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
