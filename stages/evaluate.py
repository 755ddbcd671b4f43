"""Stage ``evaluate``: one method's policies (every seed) on the fixed, seeded evaluation goals.

    python stages/evaluate.py --method gcpo --params params.yaml --models models/gcpo \
        --metrics metrics/evaluate/gcpo.json --plots plots/evaluate/gcpo

MR and NMR success both come from one NMR rollout per goal (MR: the first step within delta).
Writes flat metrics (mean and std over seeds, and per seed), the achieved goals of successful
episodes (``achieved.csv``) and their histogram (``achieved_goals.png``, paper fig. 3b).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import EnvParams, EvaluateParams, load_section, load_seeds, read_params  # noqa: E402
from gcpo.stage_cli import parser, require_seed_dirs, run_stage  # noqa: E402


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--method", required=True, choices=pl.EVAL_METHODS)
    ap.add_argument("--models", required=True, help="the method's model directory (seed_<s>/ inside)")
    ap.add_argument("--metrics", required=True)
    ap.add_argument("--plots", required=True)
    args = ap.parse_args()
    raw = read_params(args.params)
    p = load_section(EvaluateParams, "evaluate", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    dirs = require_seed_dirs(args.models, seeds, "--models", [pl.ACTOR_FILES[args.method]])
    for d in dirs:
        pl.load_actor(args.method, d)  # a corrupt model stops the stage here, before any work
    jobs = [dict(method=args.method, model_dir=str(d), p=p, env=env, replicate=s) for s, d in zip(seeds, dirs)]
    results = pl.run_replicates(pl.evaluate, jobs)
    rows = [
        {"seed": res["metrics"]["seed"], "v": g[0], "mu": g[1], "chi": g[2]}
        for res in results
        for g in res["achieved"]
    ]
    pl.write_csv(Path(args.plots) / "achieved.csv", rows, ["seed", "v", "mu", "chi"])
    from gcpo.figures import plot_achieved_goals

    plot_achieved_goals(results, Path(args.plots) / "achieved_goals.png", env.goal_space, title=args.method)
    pl.write_json(args.metrics, pl.flat_summary([res["metrics"] for res in results], method=args.method))


if __name__ == "__main__":
    run_stage(main)
