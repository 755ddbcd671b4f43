"""Stage ``pretrain_bc``: behavioural cloning (imitation's BC) on the chosen demonstration set D^k.

    python stages/pretrain_bc.py --params params.yaml --demos data/demos --out models/bc \
        --metrics metrics/pretrain_bc.json --plots plots/pretrain_bc

One policy per seed of ``seeds`` (in parallel), each kept at its best validation epoch.
``pretrain_bc.demos = k`` picks ``data/demos/d0`` (k = 0) or ``data/demos/refined/d{k}``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import BCParams, EnvParams, ParamsError, load_section, load_seeds, read_params  # noqa: E402
from gcpo.files import staged_dir  # noqa: E402
from gcpo.stage_cli import parser, require_dir, run_stage  # noqa: E402


def demos_path(root: Path, k: int) -> Path:
    return root / "d0" if k == 0 else root / "refined" / f"d{k}"


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--demos", default="data/demos", help="root of the demonstration sets")
    ap.add_argument("--out", default="models/bc")
    ap.add_argument("--metrics", default="metrics/pretrain_bc.json")
    ap.add_argument("--plots", default="plots/pretrain_bc")
    args = ap.parse_args()
    raw = read_params(args.params)
    p = load_section(BCParams, "pretrain_bc", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    root = require_dir(args.demos, "--demos")
    src = demos_path(root, p.demos)
    if not src.exists():
        have = sorted(int(d.name[1:]) for d in [root / "d0", *sorted((root / "refined").glob("d*"))] if d.is_dir() and d.name[1:].isdigit())
        raise ParamsError(
            f"pretrain_bc.demos = {p.demos} names {src}, which does not exist; allowed: one of {have} "
            f"(0 = D^0, 1..refine_demos.iterations = the refined sets)"
        )
    from gcpo.demos.dataset import DemoSet

    n_total = DemoSet.load(src).n_trajectories  # checks the set before any work
    n_used = min(n_total, max(1, int(round(p.fraction * n_total)))) if n_total else 0
    if n_used < 2:
        raise ParamsError(
            f"pretrain_bc.fraction = {p.fraction} keeps {n_used} of the {n_total} demonstrations in {src}; "
            f"allowed: a fraction that keeps at least 2 (>= {2 / max(n_total, 1):.4g})"
        )
    with staged_dir(args.out) as tmp:
        jobs = [dict(demos_dir=str(src), p=p, env=env, replicate=s, out_dir=str(tmp / f"seed_{s}")) for s in seeds]
        results = pl.run_replicates(pl.pretrain_bc, jobs)
    rows = [dict(r, seed=res["metrics"]["seed"]) for res in results for r in res["history"]]
    pl.write_csv(Path(args.plots) / "loss.csv", rows, ["seed", "epoch", "train_loss", "val_loss"])
    from gcpo.figures import plot_bc_loss

    plot_bc_loss(rows, Path(args.plots) / "loss.png")
    per_seed = [res["metrics"] for res in results]
    pl.write_json(args.metrics, pl.flat_summary(per_seed, demos=p.demos, fraction=p.fraction))


if __name__ == "__main__":
    run_stage(main)
