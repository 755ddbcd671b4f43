"""Stage ``train_sac_her_mega``: the SAC + HER + MEGA baseline (learns on the Markovian reward).

    python stages/train_sac_her_mega.py --params params.yaml --out models/sac_her_mega \
        --metrics metrics/train_sac_her_mega.json
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import EnvParams, SACParams, load_section, load_seeds, read_params  # noqa: E402
from gcpo.files import staged_dir  # noqa: E402
from gcpo.stage_cli import parser, run_stage  # noqa: E402


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--out", default="models/sac_her_mega")
    ap.add_argument("--metrics", default="metrics/train_sac_her_mega.json")
    args = ap.parse_args()
    raw = read_params(args.params)
    p = load_section(SACParams, "train_sac_her_mega", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    with staged_dir(args.out) as tmp:
        jobs = [dict(p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}")) for s in seeds]
        results = pl.run_replicates(pl.train_sac_her_mega, jobs)
    pl.write_json(args.metrics, pl.flat_summary([res["metrics"] for res in results]))


if __name__ == "__main__":
    run_stage(main)
