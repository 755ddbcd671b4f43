"""Stage ``evaluate``: one method's policies (every seed) on the fixed, seeded evaluation goals.

    python stages/evaluate.py --method gcpo --params params.yaml --models models/gcpo \
        --metrics metrics/evaluate/gcpo.json --plots plots/evaluate/gcpo

MR and NMR success both come from one NMR rollout per goal (MR: the first step within delta).
Writes flat metrics (mean and std over seeds, and per seed), the achieved goals of successful
episodes (``achieved.csv``) and their histogram (``achieved_goals.png``, paper fig. 3b). A
training's checkpoints (``train_gcpo.checkpoints``) are evaluated too, into the metrics' ``budget``.
The work: :func:`gcpo.pipeline.evaluate.run`.
"""

from __future__ import annotations

import sys

from gcpo.compute import start
from gcpo.config import ComputeParams, EnvParams, EvaluateParams, load_section, load_seeds, read_params
from gcpo.files import InputError
from gcpo.pipeline.common import EVAL_METHODS, checkpoint_path, checkpoint_steps
from gcpo.pipeline.evaluate import ACTOR_FILES, load_actor, run
from gcpo.stage_cli import parser, require_seed_dirs, run_stage


def stage(argv: list[str] | None = None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--method", required=True, choices=EVAL_METHODS)
    ap.add_argument("--models", required=True, help="the method's model directory (seed_<s>/ inside)")
    ap.add_argument("--metrics", required=True)
    ap.add_argument("--plots", required=True)
    args = ap.parse_args(argv)
    raw = read_params(args.params)
    p = load_section(EvaluateParams, "evaluate", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    compute = load_section(ComputeParams, "compute", params=raw)
    dirs = require_seed_dirs(args.models, seeds, "--models", [ACTOR_FILES[args.method]])
    for d in dirs:
        load_actor(args.method, d)  # a corrupt model stops the stage here, before any work
    if args.method != "sac_her_mega":
        from gcpo.rl.policies import load_policy

        steps = [checkpoint_steps(d) for d in dirs]
        if any(s != steps[0] for s in steps):
            raise InputError(f"--models {args.models}: the seeds hold different checkpoints "
                             f"({dict(zip(seeds, steps))}); allowed: the same budgets in every seed")
        for d in dirs:
            for n in steps[0]:
                load_policy(checkpoint_path(d, n))  # a corrupt checkpoint too
    start(compute)  # ray: join the cluster now; no Ray or no cluster is one error line, before any work
    run(method=args.method, model_dirs=dirs, p=p, env=env, seeds=seeds, metrics=args.metrics, plots=args.plots,
        compute=compute)


def main(argv: list[str] | None = None) -> int:
    """The stage's exit status (2 after one ``error:`` line for a bad parameter or input)."""
    return run_stage(stage, argv)


if __name__ == "__main__":
    sys.exit(main())
