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
from gcpo.stage_cli import parser, run_stage  # noqa: E402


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
    out = Path(args.out)
    tmp = pl.atomic_dir(out)
    jobs = [
        dict(bc_dir=str(Path(args.bc) / f"seed_{s}"), p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}"))
        for s in seeds
    ]
    results = pl.run_replicates(pl.warmup_value, jobs)
    pl.commit_dir(tmp, out)
    rows = [dict(r, seed=res["metrics"]["seed"]) for res in results for r in res["history"]]
    pl.write_csv(Path(args.plots) / "explained_variance.csv", rows, ["seed", "round", "steps", "explained_variance", "value_loss"])
    pl.write_json(args.metrics, pl.flat_summary([res["metrics"] for res in results]))


if __name__ == "__main__":
    run_stage(main)
