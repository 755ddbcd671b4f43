"""Stage ``evaluate_demonstrator``: the demonstrator itself on the fixed, seeded evaluation goals,
flown by the same evaluator as every learned policy (``stages/evaluate.py``).

    python stages/evaluate_demonstrator.py --params params.yaml \
        --metrics metrics/evaluate/demonstrator.json --plots plots/evaluate/demonstrator

The demonstrator is the PID that flew D^0 (``collect_demos.demonstrator``), one controller per
evaluation env, reset at each episode; on a task of ``gcpo.tasks``, the task's own. It is
deterministic, so it is flown once (replicate 0 of the metrics). The same metrics and plots as
``evaluate``, under the method name ``demonstrator``. The work: :func:`gcpo.pipeline.evaluate.run`.
"""

from __future__ import annotations

import sys

from gcpo.compute import start
from gcpo.config import CollectParams, ComputeParams, EnvParams, EvaluateParams, load_section, read_params
from gcpo.pipeline.common import DEMONSTRATOR
from gcpo.pipeline.evaluate import run
from gcpo.stage_cli import parser, run_stage


def stage(argv: list[str] | None = None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--metrics", required=True)
    ap.add_argument("--plots", required=True)
    args = ap.parse_args(argv)
    raw = read_params(args.params)
    p = load_section(EvaluateParams, "evaluate", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    demonstrator = load_section(CollectParams, "collect_demos", params=raw).demonstrator
    compute = load_section(ComputeParams, "compute", params=raw)
    start(compute)  # ray: join the cluster now; no Ray or no cluster is one error line, before any work
    run(method=DEMONSTRATOR, model_dirs=[], p=p, env=env, seeds=[0], metrics=args.metrics, plots=args.plots,
        compute=compute, demonstrator=demonstrator)


def main(argv: list[str] | None = None) -> int:
    """The stage's exit status (2 after one ``error:`` line for a bad parameter or input)."""
    return run_stage(stage, argv)


if __name__ == "__main__":
    sys.exit(main())
