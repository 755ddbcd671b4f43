"""Stage ``train_gcpo``: KL-regularised PPO with the online self-curriculum (paper Algorithm 1).

    python stages/train_gcpo.py --variant gcpo --params params.yaml --init models/warmup \
        --demos data/demos/d0 --out models/gcpo --metrics metrics/train_gcpo/gcpo.json \
        --plots plots/train_gcpo/gcpo

``--variant``: ``gcpo``; ``gcpo_no_curriculum`` (behavioural goals uniform on the desired space);
``gcpo_no_pretrain`` (PPO from a random policy, no KL term, no ``--init``). One run per seed of
``seeds``, in parallel. Writes ``final_policy.pt`` and ``best_policy.pt`` (best online
evaluation) per seed, the success-rate and goal-difficulty curves (``curve.csv``), the sampled
behavioural goals over training (``goals.csv``, paper fig. 3c) and their PNGs.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import EnvParams, ParamsError, TrainParams, load_section, load_seeds, read_params  # noqa: E402
from gcpo.files import InputError, staged_dir  # noqa: E402
from gcpo.stage_cli import parser, require_seed_dirs, run_stage  # noqa: E402


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--variant", default="gcpo", choices=pl.TRAIN_VARIANTS)
    ap.add_argument("--init", default=None, help="warmed-up models (models/warmup); not for gcpo_no_pretrain")
    ap.add_argument("--demos", default=None, help="D^0, whose achieved goals the 'expert' sampler draws from")
    ap.add_argument("--out", required=True)
    ap.add_argument("--metrics", required=True)
    ap.add_argument("--plots", required=True)
    args = ap.parse_args()
    raw = read_params(args.params)
    p = load_section(TrainParams, "train_gcpo", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    if (args.variant == "gcpo_no_pretrain") != (args.init is None):
        raise InputError("--init is required for gcpo and gcpo_no_curriculum, and refused for gcpo_no_pretrain")
    init_dirs: list = [None] * len(seeds)
    if args.init is not None:
        from gcpo.rl.policies import load_sb3_model
        from gcpo.rl import KLRegularizedPPO

        init_dirs = require_seed_dirs(args.init, seeds, "--init", ["model.zip"])
        for d in init_dirs:
            load_sb3_model(KLRegularizedPPO, d / "model.zip")  # a corrupt model stops the stage before any work
    expert = None
    if pl.variant_params(args.variant, p).curriculum.sampler == "expert":
        if args.demos is None:
            raise ParamsError("train_gcpo.curriculum.sampler = 'expert' needs the demonstrations (--demos)")
        from gcpo.demos.dataset import DemoSet

        d0 = DemoSet.load(args.demos)
        expert = np.asarray(d0.tried_goal)[np.asarray(d0.tried_success)]
        if len(expert) == 0:
            raise InputError(f"--demos {args.demos}: holds no successful demonstration, so the 'expert' sampler has no goals")
    with staged_dir(args.out) as tmp:
        jobs = [
            dict(
                variant=args.variant, init_dir=None if d is None else str(d),
                p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}"), expert_goals=expert,
            )
            for s, d in zip(seeds, init_dirs)
        ]
        results = pl.run_replicates(pl.train_gcpo, jobs)
    from gcpo.figures import training_figures

    training_figures([res["history"] for res in results], Path(args.plots), env.goal_space, title=args.variant)
    pl.write_json(args.metrics, pl.flat_summary([res["metrics"] for res in results], variant=args.variant))


if __name__ == "__main__":
    run_stage(main)
