"""Stage ``pretrain_bc``: behavioural cloning (imitation's BC) on the chosen demonstration set D^k.

    python stages/pretrain_bc.py --params params.yaml --demos data/demos --out models/bc \
        --metrics metrics/pretrain_bc.json --plots plots/pretrain_bc

One policy per seed of ``seeds`` (in parallel), each kept at its best validation epoch.
``pretrain_bc.demos = k`` picks ``data/demos/d0`` (k = 0) or ``data/demos/refined/d{k}``. The
work: :func:`gcpo.pipeline.bc.run`.
"""

from __future__ import annotations

import sys

from gcpo.compute import start
from gcpo.config import BCParams, ComputeParams, EnvParams, load_section, load_seeds, read_params
from gcpo.pipeline.bc import check_demos, run
from gcpo.stage_cli import parser, require_dir, run_stage


def stage(argv: list[str] | None = None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--demos", default="data/demos", help="root of the demonstration sets")
    ap.add_argument("--out", default="models/bc")
    ap.add_argument("--metrics", default="metrics/pretrain_bc.json")
    ap.add_argument("--plots", default="plots/pretrain_bc")
    args = ap.parse_args(argv)
    raw = read_params(args.params)
    p = load_section(BCParams, "pretrain_bc", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    seeds = load_seeds(params=raw)
    compute = load_section(ComputeParams, "compute", params=raw)
    src = check_demos(require_dir(args.demos, "--demos"), p, env)
    start(compute)  # ray: join the cluster now; no Ray or no cluster is one error line, before any work
    run(src=src, p=p, env=env, seeds=seeds, out=args.out, metrics=args.metrics, plots=args.plots,
        compute=compute)


def main(argv: list[str] | None = None) -> int:
    """The stage's exit status (2 after one ``error:`` line for a bad parameter or input)."""
    return run_stage(stage, argv)


if __name__ == "__main__":
    sys.exit(main())
