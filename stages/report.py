"""Stage ``report``: ``reports/results.md``, our Table 2 beside the paper's, with the figures.

    python stages/report.py --params params.yaml --metrics metrics --plots plots --demos data/demos \
        --bc models/bc --experiments reports/experiments.json --out reports/results.md

The work: :func:`gcpo.pipeline.report.run`.
"""

from __future__ import annotations

import sys

from gcpo.config import BCParams, EnvParams, load_section, load_seeds, read_params
from gcpo.pipeline.ablations import experiment_runs, fill_missing_params, pool_seeds, workspace_run
from gcpo.pipeline.report import evaluation_rows, run
from gcpo.stage_cli import parser, require_dir, run_stage


def stage(argv: list[str] | None = None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--metrics", default="metrics")
    ap.add_argument("--plots", default="plots")
    ap.add_argument("--demos", default=None, help="the demonstration sets (d0/, refined/): the ablation tables' D^k")
    ap.add_argument("--bc", default=None, help="the BC models (seed_*/metrics.json): how many demonstrations BC used")
    ap.add_argument("--experiments", default=None,
                    help="the experiments file of python -m gcpo.experiments collect (the ablation tables' runs)")
    ap.add_argument("--out", default="reports/results.md")
    args = ap.parse_args(argv)
    raw = read_params(args.params)
    env = load_section(EnvParams, "env", params=raw)
    bc = load_section(BCParams, "pretrain_bc", params=raw)
    seeds = load_seeds(params=raw)
    require_dir(args.metrics, "--metrics")
    rows = evaluation_rows(args.metrics, bc.demos)
    runs = []
    if args.experiments is not None:
        runs = pool_seeds(fill_missing_params([workspace_run(raw, args.metrics, args.demos, args.bc, args.plots),
                                                *experiment_runs(args.experiments)]))
    run(rows, env=env, demos=bc.demos, seeds=seeds, plots=args.plots, out=args.out, runs=runs)


def main(argv: list[str] | None = None) -> int:
    """The stage's exit status (2 after one ``error:`` line for a bad parameter or input)."""
    return run_stage(stage, argv)


if __name__ == "__main__":
    sys.exit(main())
