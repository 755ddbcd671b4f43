"""Stage ``refine_demos``: IRPO-style refinement D^0 -> D^1 -> ... -> D^K.

    python stages/refine_demos.py --params params.yaml --d0 data/demos/d0 --out data/demos/refined \
        --metrics metrics/refine_demos.json --plots plots/refine_demos

Each D^k is written as its own demonstration set, ``<out>/d{k}``. Work in progress (the
iteration's BC policy, warm-up, PPO policy, grid-rollout chunks, finished D^k) is kept under
``--cache`` (outside the DVC out), so a killed run resumes from its last finished step.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import CollectParams, EnvParams, RefineParams, load_section, make_grid, read_params  # noqa: E402
from gcpo.files import staged_dir  # noqa: E402
from gcpo.stage_cli import parser, require_dir, run_stage  # noqa: E402


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--d0", default="data/demos/d0")
    ap.add_argument("--out", default="data/demos/refined")
    ap.add_argument("--metrics", default="metrics/refine_demos.json")
    ap.add_argument("--plots", default="plots/refine_demos")
    ap.add_argument("--cache", default="data/.cache/refine_demos")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    raw = read_params(args.params)
    refine = load_section(RefineParams, "refine_demos", params=raw)
    collect_p = load_section(CollectParams, "collect_demos", params=raw)
    env = load_section(EnvParams, "env", params=raw)

    from gcpo.demos.dataset import DemoSet
    from gcpo.demos.irpo import d0_metrics, refine_demos, refine_key

    collect_p.env_kwargs(env)  # the demonstrations' env must be valid for this task's env section
    require_dir(args.d0, "--d0")
    d0 = DemoSet.load(args.d0)
    n_grid = len(make_grid(collect_p.grid))
    work = Path(args.cache) / refine_key(d0, refine, collect_p, env)
    results = refine_demos(
        d0, refine=refine, collect_params=collect_p, env=env, work_dir=work, progress=not args.no_progress, log=pl.log
    )
    with staged_dir(args.out) as tmp:
        for r in results:
            r.demos.save(tmp / f"d{r.k}")
        pl.write_json(tmp / "index.json", {"iterations": refine.iterations, "sets": [f"d{r.k}" for r in results]})
    rows = [d0_metrics(d0, n_grid)] + [r.metrics for r in results]
    pl.write_json(args.metrics, {f"d{row['iteration']}": row for row in rows})
    pl.write_csv(Path(args.plots) / "iterations.csv", rows, ["iteration", "n_trajectories", "coverage_pct", "length_mean", "smoothness_mean", "replaced", "added"])
    from gcpo.figures import plot_refinement

    plot_refinement(rows, Path(args.plots) / "iterations.png")


if __name__ == "__main__":
    run_stage(main)
