"""How fast a KL-PPO training step can be on one core: the learner's arithmetic against the env.

The training's per-step cost is the env's (16 simulators in a ``DummyVecEnv``) plus the
learner's: the policy's forward pass in the rollouts and the PPO update (``n_epochs`` passes of
minibatch gradient steps over every transition, the KL term's forward pass of the frozen
reference policy included). This benchmark measures, in one process and one sitting:

- the learner's floating-point work per agent step, counted by ``torch.utils.flop_counter``
  while ``KLRegularizedPPO.train`` runs on a real rollout buffer (``params.yaml``'s
  ``train_gcpo.ppo``: its nets, epochs and batch size), and the rollout forward's per row;
- this core's single-threaded fp32 matrix-multiply rate: a large square product (the core's
  practical peak) and the update's own largest shape (a minibatch through a 128 x 128 layer);
- the update's and the rollout forward's measured time per agent step in a short training
  (``model.learn`` on the real env, no curriculum: that only adds time);
- the env alone: one env (the denominator of ``train_throughput.py``'s ratio) and the training's
  vec env (random actions, resets included).

From these it derives two bounds that no implementation of the same update on one core can
beat: the update's time if every FLOP ran at the peak matrix rate, and so the highest
training / one-env rate ratio (every other learner cost taken as zero); and, for a training split
over two cores (env workers), Amdahl's bound with the learner on one core, and with the update
itself split perfectly over both. Prints JSON (also written to
``benchmarks/results/learner_bound.json``, ``record.py``).

    python benchmarks/learner_bound.py [--rollouts 12] [--env-seconds 5]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import record
from train_profile import _Timer


def matmul_gflops(m: int, k: int, n: int, *, seconds: float = 1.0) -> float:
    """The best fp32 rate [GFLOP/s] of ``(m x k) @ (k x n)`` on this thread over ``seconds``."""
    import torch

    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(m, k, generator=g), torch.randn(k, n, generator=g)
    out = torch.empty(m, n)
    reps = max(1, int(2e8 // (2 * m * k * n)))  # ~0.2 GFLOP per timed slice
    best = 0.0
    t_end = time.perf_counter() + seconds
    torch.mm(a, b, out=out)
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b, out=out)
        best = max(best, 2.0 * m * k * n * reps / (time.perf_counter() - t0) / 1e9)
    return best


def learner(rollouts: int, seed: int) -> dict:
    """The update's and the rollout forward's FLOPs and measured time per agent step."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    import gcpo.rl.kl_ppo as kl_ppo
    import gcpo.rl.policies as policies
    from gcpo.config import EnvParams, TrainParams, load_section
    from gcpo.pipeline.models import build_kl_ppo

    torch.set_num_threads(1)
    env = load_section(EnvParams, "env")
    ppo = load_section(TrainParams, "train_gcpo").ppo
    per_rollout = ppo.n_envs * ppo.n_steps
    steps = rollouts * per_rollout
    ppo = replace(ppo, total_steps=steps)
    update, forward = _Timer(), _Timer()
    orig_train, orig_forward = kl_ppo.KLRegularizedPPO.train, policies.rollout_forward
    kl_ppo.KLRegularizedPPO.train = update.wrap(orig_train)  # type: ignore[method-assign]
    policies.rollout_forward = lambda p: (lambda f: None if f is None else forward.wrap(f))(orig_forward(p))
    try:
        model = build_kl_ppo(env=env, ppo=ppo, seed=seed)
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps)
        wall = time.perf_counter() - t0
        n = model.num_timesteps
        if forward.calls == 0:
            raise RuntimeError("the rollouts did not use rollout_forward: SB3's own forward ran")
    finally:
        kl_ppo.KLRegularizedPPO.train = orig_train  # type: ignore[method-assign]
        policies.rollout_forward = orig_forward
    # the arithmetic of one more update on the last rollout, and of one rollout step's forward
    with FlopCounterMode(display=False) as fc:
        model.train()
    update_flops = fc.get_total_flops() / per_rollout
    fast = policies.rollout_forward(model.policy)
    obs_all = model.rollout_buffer.observations  # flattened to (n_steps * n_envs, obs) by the update
    obs = torch.as_tensor(obs_all.reshape(-1, obs_all.shape[-1])[: ppo.n_envs], dtype=torch.float32)
    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        fast(obs)
    forward_flops = fc.get_total_flops() / ppo.n_envs
    model.env.close()
    return {
        "steps": n,
        "training_us_per_step": round(1e6 * wall / n, 1),
        "update_us_per_step": round(1e6 * update.s / n, 1),
        "forward_us_per_step": round(1e6 * forward.s / n, 1),
        "update_flops_per_step": round(update_flops),
        "forward_flops_per_step": round(forward_flops),
        "ppo": {"n_envs": ppo.n_envs, "n_steps": ppo.n_steps, "batch_size": ppo.batch_size,
                "n_epochs": ppo.n_epochs, "kl_coef": ppo.kl_coef, "use_sde": ppo.use_sde},  # fmt: skip
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rollouts", type=int, default=12, help="rollouts (n_envs x n_steps steps each) of the training")
    ap.add_argument("--env-seconds", type=float, default=5.0, help="seconds per env-only measurement")
    ap.add_argument("--seed", type=int, default=0)
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    import torch
    from env_throughput import env_rate
    from train_scaling import env_rate as vec_env_rate

    torch.set_num_threads(1)
    lr = learner(args.rollouts, args.seed)
    n_envs, batch = lr["ppo"]["n_envs"], lr["ppo"]["batch_size"]
    peak = matmul_gflops(1024, 1024, 1024)
    layer = matmul_gflops(batch, 128, 128)
    env_us = 1e6 / env_rate(args.env_seconds, seed=args.seed)[0]
    vec_us = 1e6 / vec_env_rate(1, args.env_seconds, n_envs=n_envs)
    target = 0.7
    update_floor = lr["update_flops_per_step"] / (peak * 1e3)  # us per step at the peak rate
    learner_us = lr["update_us_per_step"] + lr["forward_us_per_step"]
    s = learner_us / lr["training_us_per_step"]  # the serial share with the learner on one core
    s_fwd = lr["forward_us_per_step"] / lr["training_us_per_step"]
    out = {
        **lr,
        "matmul_gflops_peak_1024": round(peak, 1),
        f"matmul_gflops_{batch}x128x128": round(layer, 1),
        "update_gflops_achieved": round(lr["update_flops_per_step"] / (lr["update_us_per_step"] * 1e3), 1),
        "update_us_per_step_at_peak": round(update_floor, 1),
        "env_only_us_per_step": round(env_us, 1),
        "vec_env_only_us_per_step": round(vec_us, 1),
        "target_ratio_training_to_env": target,
        "target_training_us_per_step": round(env_us / target, 1),
        "learner_budget_us_per_step": round(env_us / target - vec_us, 1),
        "ratio_training_to_env_measured": round(env_us / lr["training_us_per_step"], 3),
        "ratio_bound_no_learner": round(env_us / vec_us, 3),
        "ratio_bound_update_at_peak": round(env_us / (vec_us + update_floor), 3),
        "two_core_learner_share": round(s, 3),
        "two_core_speedup_bound_learner_serial": round(1.0 / (s + (1.0 - s) / 2.0), 3),
        "two_core_speedup_bound_update_split": round(1.0 / (s_fwd + (1.0 - s_fwd) / 2.0), 3),
        "two_core_target_speedup": 1.7,
    }
    record.save("learner_bound", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
