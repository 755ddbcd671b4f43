"""Stage ``collect_demos``: the PID demonstrator flies the goal grid -> D_E^0.

    python stages/collect_demos.py --params params.yaml --out data/demos/d0 \
        --metrics metrics/collect_demos.json --plots plots/collect_demos

Reads the ``collect_demos`` section (:class:`gcpo.config.CollectParams`) and the task's ``env``
section, validated before anything is written (a bad value: one line ``error: ...`` on stderr,
exit status 2). Finished chunks of the grid are kept under ``--cache`` (default
``data/.cache/collect_demos/<key>``, outside the DVC out, which DVC deletes before a rerun), so a
killed run resumes. The work: :func:`gcpo.pipeline.collect.run`; on a task of :mod:`gcpo.tasks`
(``env.task`` reach or pointmaze), :func:`gcpo.pipeline.collect.run_task`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from gcpo.compute import start
from gcpo.config import CollectParams, ComputeParams, EnvParams, load_section, read_params
from gcpo.pipeline.collect import check_grid, check_out, run, run_task
from gcpo.stage_cli import parser, run_stage


def stage(argv: list[str] | None = None) -> None:
    ap = parser(__doc__)
    ap.add_argument("--out", required=True, help="output directory of the demonstration set")
    ap.add_argument("--metrics", required=True, help="metrics JSON file")
    ap.add_argument("--plots", required=True, help="directory for lengths.csv, lengths.png, coverage.png")
    ap.add_argument("--cache", default="data/.cache/collect_demos", help="resume directory (outside the DVC out)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    raw = read_params(args.params)
    params = load_section(CollectParams, "collect_demos", params=raw)
    env = load_section(EnvParams, "env", params=raw)
    compute = load_section(ComputeParams, "compute", params=raw)
    params.env_kwargs(env)  # cross-section checks
    if not env.is_vvc:  # a task of gcpo.tasks: its demonstrator on its desired goals
        check_out(Path(args.out))
        run_task(params, env, out=args.out, metrics=args.metrics, plots=args.plots, progress=not args.no_progress)
        return
    goals = check_grid(params)
    check_out(Path(args.out))
    start(compute)  # ray: join the cluster now; no Ray or no cluster is one error line, before any work
    run(params, env, goals, out=args.out, metrics=args.metrics, plots=args.plots, cache=args.cache,
        progress=not args.no_progress, compute=compute)


def main(argv: list[str] | None = None) -> int:
    """The stage's exit status (2 after one ``error:`` line for a bad parameter or input)."""
    return run_stage(stage, argv)


if __name__ == "__main__":
    sys.exit(main())
