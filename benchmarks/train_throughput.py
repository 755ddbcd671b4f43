"""Training throughput: KL-regularised PPO + self-curriculum against plain SB3 PPO, same run.

Both learners train the same fresh 128x128 policy on the same env with the same PPO settings
(``params.yaml``'s ``train_gcpo.ppo``, with the budget below, exploration noise included: gSDE
when ``use_sde`` is on); runs alternate
(plain, gcpo, plain, gcpo, ...) so that the drift of a shared machine hits both alike. GCPO's
cost includes the KL term and the curriculum: its periodic online evaluations (N goals every
``eval_freq`` steps, from ``train_gcpo.curriculum``), the mixture fits and the goal sampling.
Between the trainings, the same run measures the env alone, as ``env_throughput.py`` does (one
env, random actions, resets included) and as the training steps it (``train_gcpo.ppo.n_envs``
envs in the training vec env, random actions), so the ratios compare figures of one sitting.
Prints JSON (also written to ``benchmarks/results/train_throughput.json`` with the machine,
``record.py``): env steps/s of each learner (training steps / wall time), the overhead of
KL-PPO + curriculum over plain PPO, and the ratios of training to env-only rates.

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


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--env-seconds", type=float, default=5.0, help="seconds per env-only measurement")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    from env_throughput import env_rate
    from train_scaling import env_rate as vec_env_rate  # the training's vec env, in this process

    from gcpo.config import TrainParams, load_section

    n_envs = load_section(TrainParams, "train_gcpo").ppo.n_envs

    rates: dict[str, list[float]] = {"plain": [], "gcpo": [], "env": [], "vec_env": []}
    for r in range(args.repeats):
        for kind in ("plain", "gcpo"):
            rates[kind].append(run_once(kind, args.steps, seed=r))
            print(f"{kind} run {r}: {rates[kind][-1]:.0f} steps/s", file=sys.stderr, flush=True)
        rates["env"].append(env_rate(args.env_seconds, seed=r)[0])
        rates["vec_env"].append(vec_env_rate(1, args.env_seconds, n_envs=n_envs))
        print(f"env-only {r}: {rates['env'][-1]:.0f} (one env), {rates['vec_env'][-1]:.0f} (vec env) steps/s",
              file=sys.stderr, flush=True)  # fmt: skip
    plain, gcpo = _mean(rates["plain"]), _mean(rates["gcpo"])
    env, vec = _mean(rates["env"]), _mean(rates["vec_env"])
    out = {
        "steps_per_run": args.steps,
        "plain_ppo_steps_per_s": [round(x, 1) for x in rates["plain"]],
        "kl_ppo_curriculum_steps_per_s": [round(x, 1) for x in rates["gcpo"]],
        "env_only_steps_per_s": [round(x, 1) for x in rates["env"]],
        "vec_env_only_steps_per_s": [round(x, 1) for x in rates["vec_env"]],
        "plain_ppo_mean": round(plain, 1),
        "kl_ppo_curriculum_mean": round(gcpo, 1),
        "env_only_mean": round(env, 1),
        "vec_env_only_mean": round(vec, 1),
        "overhead_pct": round(100.0 * (plain / gcpo - 1.0), 1),
        "limit_pct": 10.0,
        "ratio_kl_ppo_to_plain_ppo": round(gcpo / plain, 3),
        "ratio_kl_ppo_to_env": round(gcpo / env, 3),
        "ratio_kl_ppo_to_vec_env": round(gcpo / vec, 3),
        "target_ratio_kl_ppo_to_env": 0.7,
    }
    record.save("train_throughput", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
