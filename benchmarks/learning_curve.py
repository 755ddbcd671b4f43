"""Learning curve of KL-PPO + curriculum from the pipeline's warmed-up models, several
``train_gcpo`` configurations side by side in the same run (default: SB3's per-dimension
Gaussian noise against gSDE).

    python benchmarks/learning_curve.py [--steps N] [--chunk 400000] [--goals 200] [--seeds 0,1]
                                        [--config NAME=KEY=VALUE[,KEY=VALUE...]]... [--models models]
                                        [--record-name learning_curve] [--dry-run]

``--config`` (repeatable) names a configuration and its overrides of the ``train_gcpo`` section
of ``params.yaml``, keys relative to it, values in YAML (``--config lr1e-4=ppo.lr=0.0001``;
``--config base=`` for the file as it is); every configuration is validated like the stage's
params. Needs ``models/warmup/seed_<s>/model.zip`` (``dvc repro warmup_value``). For every seed
and configuration (all jobs in parallel, one per core) it builds the model exactly as the
``train_gcpo`` stage does (``gcpo.pipeline.train.gcpo_model``), trains it in one ``learn`` call for
``--steps`` (default: the configuration's ``ppo.total_steps``, so a learning-rate schedule runs
as in the stage), and every ``--chunk`` steps and at the end evaluates the deterministic policy
on the same ``--goals`` seeded goals of the desired space (seed 777, not the ``evaluate``
stage's set). Prints one JSON object (also written to ``benchmarks/results/learning_curve.json``
with the machine, ``record.py``; ``--record-name NAME`` writes ``NAME.json`` instead, so that a
tuning run keeps the baseline's record): per configuration and seed, the NMR success and the termination
reasons at step 0 and after every chunk. Nothing under ``models/`` is written. ``--dry-run``
validates the configurations and prints each one's ``train_gcpo`` section as JSON, running
nothing (no models needed).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import record

PARAMS = record.REPO / "params.yaml"

DEFAULT_CONFIGS = ("diagonal=ppo.use_sde=false", "gsde=ppo.use_sde=true")


def parse_config(text: str) -> tuple[str, dict[str, object]]:
    """``NAME=KEY=VALUE,KEY=VALUE`` -> (name, {dotted key: YAML value})."""
    import yaml

    name, _, rest = text.partition("=")
    if not name:
        raise ValueError(f"--config {text!r}: expected NAME=KEY=VALUE[,KEY=VALUE...]")
    overrides = {}
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--config {text!r}: {item!r} is not KEY=VALUE")
        overrides[key] = yaml.safe_load(value)
    return name, overrides


def train_section(overrides: dict[str, object]):
    """The validated ``train_gcpo`` params with dotted-key ``overrides`` applied."""
    from gcpo.config import TrainParams, parse, read_params

    raw = copy.deepcopy(read_params(PARAMS)["train_gcpo"])
    for key, value in overrides.items():
        node = raw
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return parse(TrainParams, raw, prefix="train_gcpo", complete=True)


def run(
    *, config: str, overrides: dict, replicate: int, steps: int | None, chunk: int, n_goals: int, models: str
) -> dict:
    import torch

    from gcpo.config import EnvParams, EvaluateParams, load_section
    from gcpo.pipeline.evaluate import evaluation_goals
    from gcpo.pipeline.train import gcpo_model
    from gcpo.rl import evaluate_policy_on_goals, summarize

    torch.set_num_threads(1)
    params = PARAMS
    env = load_section(EnvParams, "env", params)
    tp = train_section(overrides)
    steps = tp.ppo.total_steps if steps is None else steps
    eval_p = replace(load_section(EvaluateParams, "evaluate", params), n_goals=n_goals, seed=777)
    goals = evaluation_goals(eval_p, env)
    model, cb, _ = gcpo_model(variant="gcpo", init_dir=str(Path(models) / "warmup" / f"seed_{replicate}"),
                              p=tp, env=env, replicate=replicate)
    curve = []

    def evaluate() -> None:
        s = summarize(evaluate_policy_on_goals(model.policy, goals, env_kwargs=env.env_kwargs(), n_envs=16))
        curve.append({"steps": int(model.num_timesteps), "success_nmr": s["success_rate_nmr"],
                      "termination_reasons": s["termination_reasons"]})
        print(f"{config} seed {replicate}: {curve[-1]}", file=sys.stderr, flush=True)

    from stable_baselines3.common.callbacks import BaseCallback

    class EveryChunk(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = chunk

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at += chunk
                evaluate()
            return True

    t0 = time.perf_counter()
    evaluate()
    model.learn(total_timesteps=steps, callback=[cb, EveryChunk()], progress_bar=False)  # one run, as the stage
    if curve[-1]["steps"] != model.num_timesteps:
        evaluate()
    return {"config": config, "overrides": overrides, "seed": replicate, "curve": curve,
            "final_kl_ref": model.last_kl_ref, "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=None, help="default: train_gcpo.ppo.total_steps")
    p.add_argument("--chunk", type=int, default=400_000)
    p.add_argument("--goals", type=int, default=200)
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--config", action="append", default=None,
                   help="NAME=KEY=VALUE[,KEY=VALUE...] overrides of train_gcpo (repeatable)")
    p.add_argument("--models", default=str(record.REPO / "models"), help="the pipeline's models folder")
    record.add_record_name(p, "learning_curve")
    p.add_argument("--dry-run", action="store_true",
                   help="print each configuration's validated train_gcpo section as JSON and stop")
    record.add_arguments(p)
    a = p.parse_args(argv)
    if (a.steps is not None and a.steps < 1) or a.chunk < 1 or a.goals < 1:
        p.error("--steps, --chunk and --goals must be >= 1")
    record.check_record_name(p, a.record_name, "learning_curve")
    from gcpo.config import ParamsError, to_dict

    try:
        configs = dict(parse_config(c) for c in (a.config or DEFAULT_CONFIGS))
        sections = {name: train_section(ov) for name, ov in configs.items()}  # all checked before anything runs
    except (ValueError, ParamsError) as e:
        p.error(str(e))
    if a.dry_run:
        print(json.dumps({name: to_dict(s) for name, s in sections.items()}, indent=2))
        return 0
    from gcpo.pipeline.common import run_replicates
    jobs = [dict(config=name, overrides=ov, replicate=int(r), steps=a.steps, chunk=a.chunk, n_goals=a.goals,
                 models=a.models) for r in a.seeds.split(",") for name, ov in configs.items()]
    results = run_replicates(run, jobs)
    out = {"steps": a.steps, "chunk": a.chunk, "goals": a.goals, "runs": results}
    for name in configs:
        finals = [r["curve"][-1]["success_nmr"] - r["curve"][0]["success_nmr"] for r in results if r["config"] == name]
        out[f"{name}_final_minus_start_points"] = [round(100 * x, 1) for x in finals]
    record.save(a.record_name, out, a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
