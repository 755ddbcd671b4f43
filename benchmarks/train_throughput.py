"""Training throughput: KL-regularised PPO + self-curriculum against plain SB3 PPO, same run.

Both learners train the same fresh 128x128 policy on the same env with the same PPO settings
(``params.yaml``'s ``train_gcpo.ppo``, with the budget below, exploration noise included: gSDE
when ``use_sde`` is on); runs alternate
(plain, gcpo, plain, gcpo, ...) so that the drift of a shared machine hits both alike. GCPO's
cost includes the KL term and the curriculum: its periodic online evaluations (N goals every
``eval_freq`` steps, from ``train_gcpo.curriculum``), the mixture fits and the goal sampling.
Prints JSON (also written to ``benchmarks/results/train_throughput.json`` with the machine,
``record.py``): env steps/s of each (training steps / wall time) and the overhead.

    python benchmarks/train_throughput.py [--steps 200000] [--repeats 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import record


def run_once(kind: str, steps: int, seed: int) -> float:
    import torch
    from stable_baselines3 import PPO

    from gcpo.config import EnvParams, TrainParams, load_section
    from gcpo.pipeline.models import build_kl_ppo
    from gcpo.pipeline.train import make_curriculum
    from gcpo.rl import CurriculumCallback, make_policy_kwargs, make_vec_env

    torch.set_num_threads(1)
    env = load_section(EnvParams, "env")
    tp = load_section(TrainParams, "train_gcpo")
    ppo = replace(tp.ppo, total_steps=steps)
    if kind == "plain":
        venv = make_vec_env(env_kwargs=env.env_kwargs(), n_envs=ppo.n_envs, seed=seed, reward_scale=ppo.reward_scale)
        model = PPO(
            policy="MlpPolicy", env=venv, learning_rate=ppo.lr, n_steps=ppo.n_steps, batch_size=ppo.batch_size,
            n_epochs=ppo.n_epochs, gamma=env.gamma, gae_lambda=ppo.gae_lambda, clip_range=ppo.clip_range,
            ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef, max_grad_norm=ppo.max_grad_norm,
            policy_kwargs=make_policy_kwargs(log_std_init=ppo.log_std), use_sde=ppo.use_sde,
            sde_sample_freq=ppo.sde_sample_freq, seed=seed, device="cpu", verbose=0,
        )
        callbacks = []
    else:
        model = build_kl_ppo(env=env, ppo=ppo, seed=seed)
        cur = make_curriculum(tp.curriculum, env, seed, None)
        callbacks = [
            CurriculumCallback(
                curriculum=cur, env_kwargs=env.env_kwargs(), eval_freq=tp.curriculum.eval_freq,
                n_eval_goals=tp.curriculum.n_eval_goals, seed=seed,
            )
        ]
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=callbacks)
    return model.num_timesteps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=2)
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    rates: dict[str, list[float]] = {"plain": [], "gcpo": []}
    for r in range(args.repeats):
        for kind in ("plain", "gcpo"):
            rates[kind].append(run_once(kind, args.steps, seed=r))
            print(f"{kind} run {r}: {rates[kind][-1]:.0f} steps/s", file=sys.stderr, flush=True)
    plain = sum(rates["plain"]) / len(rates["plain"])
    gcpo = sum(rates["gcpo"]) / len(rates["gcpo"])
    out = {
        "steps_per_run": args.steps,
        "plain_ppo_steps_per_s": [round(x, 1) for x in rates["plain"]],
        "kl_ppo_curriculum_steps_per_s": [round(x, 1) for x in rates["gcpo"]],
        "plain_ppo_mean": round(plain, 1),
        "kl_ppo_curriculum_mean": round(gcpo, 1),
        "overhead_pct": round(100.0 * (plain / gcpo - 1.0), 1),
        "limit_pct": 15.0,
    }
    record.save("train_throughput", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
