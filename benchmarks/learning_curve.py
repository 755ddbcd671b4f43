"""Learning curve of KL-PPO + curriculum from the pipeline's warmed-up models, two exploration
schemes side by side in the same run: per-dimension Gaussian noise (SB3's default) and gSDE.

    python benchmarks/learning_curve.py [--steps 1600000] [--chunk 400000] [--goals 200] [--seeds 0,1]
                                        [--schemes diagonal,gsde] [--models models]

Needs ``models/warmup/seed_<s>/model.zip`` (``dvc repro warmup_value``). For every seed and
scheme (all jobs in parallel, one per core) it builds the ``train_gcpo`` model from
``params.yaml`` (``use_sde`` switched per scheme, everything else as configured), loads the
warmed-up weights exactly as the stage does, trains in chunks, and after every chunk evaluates
the deterministic policy on the same ``--goals`` seeded hard goals (seed 777, not the
``evaluate`` stage's set). Prints one JSON object: per scheme and seed, the NMR success and
the termination reasons at step 0 and after every chunk. Nothing under ``models/`` is written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run(*, scheme: str, replicate: int, steps: int, chunk: int, n_goals: int, models: str) -> dict:
    import torch

    from gcpo import pipeline as pl
    from gcpo.config import EnvParams, EvaluateParams, TrainParams, load_section
    from gcpo.rl import CurriculumCallback, KLRegularizedPPO, evaluate_policy_on_goals, summarize

    torch.set_num_threads(1)
    params = ROOT / "params.yaml"
    env = load_section(EnvParams, "env", params)
    tp = load_section(TrainParams, "train_gcpo", params)
    ppo = replace(tp.ppo, use_sde=(scheme == "gsde"))
    goals = pl.evaluation_goals(replace(load_section(EvaluateParams, "evaluate", params), n_goals=n_goals, seed=777), env)
    seed = pl.stage_seed("train_gcpo", replicate)
    model = pl.build_kl_ppo(env=env, ppo=ppo, seed=seed)
    warm = KLRegularizedPPO.load(str(Path(models) / "warmup" / f"seed_{replicate}" / "model.zip"), device="cpu")
    model.load_pretrained(warm.policy.state_dict(), log_std=ppo.log_std)
    del warm
    cb = CurriculumCallback(
        curriculum=pl.make_curriculum(tp.curriculum, env, seed + 1, None), env_kwargs=env.env_kwargs(),
        eval_freq=tp.curriculum.eval_freq, n_eval_goals=tp.curriculum.n_eval_goals, seed=seed + 2, n_eval_envs=8,
    )
    curve = []

    def evaluate() -> None:
        s = summarize(evaluate_policy_on_goals(model.policy, goals, env_kwargs=env.env_kwargs(), n_envs=16))
        curve.append({"steps": int(model.num_timesteps), "success_nmr": s["success_rate_nmr"],
                      "termination_reasons": s["termination_reasons"]})
        print(f"{scheme} seed {replicate}: {curve[-1]}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    evaluate()
    while model.num_timesteps < steps:
        model.learn(total_timesteps=chunk, callback=[cb], reset_num_timesteps=False, progress_bar=False)
        evaluate()
    return {"scheme": scheme, "seed": replicate, "curve": curve, "final_kl_ref": model.last_kl_ref,
            "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=1_600_000)
    p.add_argument("--chunk", type=int, default=400_000)
    p.add_argument("--goals", type=int, default=200)
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--schemes", default="diagonal,gsde")
    p.add_argument("--models", default=str(ROOT / "models"), help="the pipeline's models folder")
    a = p.parse_args(argv)
    if a.steps < 1 or a.chunk < 1 or a.goals < 1:
        p.error("--steps, --chunk and --goals must be >= 1")
    schemes = a.schemes.split(",")
    bad = [s for s in schemes if s not in ("diagonal", "gsde")]
    if bad:
        p.error(f"--schemes: unknown {bad}; allowed: diagonal, gsde")
    from gcpo.pipeline import run_replicates

    jobs = [dict(scheme=s, replicate=int(r), steps=a.steps, chunk=a.chunk, n_goals=a.goals, models=a.models)
            for r in a.seeds.split(",") for s in schemes]
    results = run_replicates(run, jobs)
    out = {"steps": a.steps, "chunk": a.chunk, "goals": a.goals, "runs": results}
    for s in schemes:
        finals = [r["curve"][-1]["success_nmr"] - r["curve"][0]["success_nmr"] for r in results if r["scheme"] == s]
        out[f"{s}_final_minus_start_points"] = [round(100 * x, 1) for x in finals]
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
