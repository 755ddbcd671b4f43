"""Stage ``warmup_value``: train only the value net on online rollouts, the BC policy frozen.

    python stages/warmup_value.py --params params.yaml --bc models/bc --out models/warmup \
        --metrics metrics/warmup_value.json --plots plots/warmup_value
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import EnvParams, WarmupParams, load_section, load_seeds, read_params  # noqa: E402
from gcpo.files import staged_dir  # noqa: E402
from gcpo.stage_cli import parser, require_seed_dirs, run_stage  # noqa: E402


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--bc", default="models/bc")
    ap.add_argument("--out", default="models/warmup")
    ap.add_argument("--metrics", default="metrics/warmup_value.json")
    ap.add_argument("--plots", default="plots/warmup_value")
    args = ap.parse_args()
    raw = read_params(args.params)
    p = load_section(WarmupParams, "warmup_value", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    from gcpo.rl.policies import load_policy

    bc_dirs = require_seed_dirs(args.bc, seeds, "--bc", ["policy.pt"])
    for d in bc_dirs:
        load_policy(d / "policy.pt")  # a corrupt policy stops the stage here, before any work
    with staged_dir(args.out) as tmp:
        jobs = [
            dict(bc_dir=str(d), p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}"))
            for s, d in zip(seeds, bc_dirs)
        ]
        results = pl.run_replicates(pl.warmup_value, jobs)
    rows = [dict(r, seed=res["metrics"]["seed"]) for res in results for r in res["history"]]
    pl.write_csv(Path(args.plots) / "explained_variance.csv", rows, ["seed", "round", "steps", "explained_variance", "value_loss"])
    pl.write_json(args.metrics, pl.flat_summary([res["metrics"] for res in results]))


if __name__ == "__main__":
    run_stage(main)
