"""Stage ``collect_demos``: the PID demonstrator flies the goal grid -> D_E^0.

    python stages/collect_demos.py --params params.yaml --out data/demos/d0 \
        --metrics metrics/collect_demos.json --plots plots/collect_demos

Reads the ``collect_demos`` section (:class:`gcpo.config.CollectParams`), validated before
anything is written (a bad value: one line ``error: ...`` on stderr, exit status 2). Finished
chunks of the grid are kept under ``--cache`` (default ``data/.cache/collect_demos/<key>``,
outside the DVC out, which DVC deletes before a rerun), so a killed run resumes.

Writes the demonstration set (:mod:`gcpo.demos.dataset`) to ``--out``, flat metrics to
``--metrics``, and ``lengths.csv`` (for ``dvc plots``), ``lengths.png`` and ``coverage.png`` to
``--plots``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo.config import (  # noqa: E402
    CollectParams,
    EnvParams,
    ParamsError,
    grid_axis,
    load_section,
    make_grid,
    outcome_dict,
    read_params,
    to_dict,
)
from gcpo.files import InputError, write_json  # noqa: E402
from gcpo.stage_cli import exit_status, parser  # noqa: E402

SECTION = "collect_demos"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = parser(__doc__)
    p.add_argument("--out", required=True, help="output directory of the demonstration set")
    p.add_argument("--metrics", required=True, help="metrics JSON file")
    p.add_argument("--plots", required=True, help="directory for lengths.csv, lengths.png, coverage.png")
    p.add_argument("--cache", default="data/.cache/collect_demos", help="resume directory (outside the DVC out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def validate(params_path: str):
    """The parsed section, the task's env section and the grid; raises :class:`ParamsError`
    naming the bad key."""
    raw = read_params(params_path)
    params = load_section(CollectParams, SECTION, params=raw)
    env = load_section(EnvParams, "env", params=raw)
    params.env_kwargs(env)  # cross-section checks
    for axis in ("v", "mu", "chi"):
        lo, hi, step = getattr(params.grid, axis)
        if not grid_axis(lo, hi, step):
            raise ParamsError(f"{SECTION}.grid.{axis} = {[lo, hi, step]} holds no grid point; the grid is empty")
    goals = make_grid(params.grid)
    if len(goals) == 0:
        raise ParamsError(f"{SECTION}.grid = {to_dict(params.grid)} holds no goals; the grid is empty")
    return params, env, goals


def check_out(out: Path) -> None:
    """``--out`` may be absent or a previous demonstration set (replaced); anything else is
    refused rather than overwritten."""
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder; refusing to replace it with a demonstration set")
    if any(out.iterdir()) and not (out / "demos.npz").exists():
        raise InputError(
            f"--out {out}: is a folder that holds no demonstration set (no demos.npz); refusing to replace it"
        )


def run(args: argparse.Namespace, params: CollectParams, env: EnvParams, goals) -> dict:
    from gcpo import plotting
    from gcpo.demos.collect import LAST_STATS, collect
    from gcpo.demos.dataset import DemoSet
    from gcpo.demos.mirror import mirror_demos

    t0 = time.perf_counter()
    env_kwargs = params.env_kwargs(env)
    episodes = collect(
        goals,
        ("pid", params.demonstrator),
        env_kwargs=env_kwargs,
        seed=params.seed,
        n_workers=params.n_workers,
        chunk_size=params.chunk_size,
        resume_dir=args.cache,
        progress=not args.no_progress,
        desc=f"collect_demos ({params.demonstrator})",
    )
    stats = dict(LAST_STATS)
    pid = DemoSet.from_episodes(episodes, source="pid", iteration=0, meta={"stage": SECTION, "params": outcome_dict(params, SECTION), "env": env_kwargs})
    pid_summary = pid.summary()
    demos = pid
    mirror_stats = None
    t1 = time.perf_counter()
    if params.mirror:
        demos, mirror_stats = mirror_demos(pid, env_kwargs=env_kwargs, seed=params.seed, n_workers=params.n_workers)
    t_mirror = time.perf_counter() - t1
    demos.save(args.out)  # atomic: the previous set, or the complete new one

    s = demos.summary()
    steps = int(sum(e.length for e in episodes))
    metrics = {
        "goals_tried": pid_summary["goals_tried"],
        "pid_successes": pid_summary["successes"],
        "pid_success_pct": pid_summary["coverage_pct"],
        "pid_length_mean": pid_summary["length_mean"],
        "pid_length_std": pid_summary["length_std"],
        "n_trajectories": s["n_trajectories"],
        "n_transitions": s["n_transitions"],
        "covered_goals": s["successes"],
        "coverage_pct": s["coverage_pct"],
        "length_mean": s["length_mean"],
        "length_std": s["length_std"],
        "smoothness_mean": s["smoothness_mean"],
        "smoothness_std": s["smoothness_std"],
        "mirror_candidates": mirror_stats.candidates if mirror_stats else 0,
        "mirror_succeeded": mirror_stats.succeeded if mirror_stats else 0,
        "mirror_success_pct": 100.0 * mirror_stats.success_fraction if mirror_stats else 0.0,
        "mirror_added": mirror_stats.added if mirror_stats else 0,
        "mirror_replaced": mirror_stats.replaced if mirror_stats else 0,
        "env_steps": steps,
        "flown_steps": stats["flown_steps"],
        "collect_wall_s": stats["wall_s"],
        "mirror_wall_s": t_mirror,
        "wall_s": time.perf_counter() - t0,
        "steps_per_s": stats["flown_steps"] / stats["wall_s"] if stats["wall_s"] > 0 else 0.0,
        "n_workers": stats["n_workers"],
        "reused_chunks": stats["reused_chunks"],
        "content_hash": demos.content_hash(),
    }
    write_json(Path(args.metrics), metrics)

    plots = Path(args.plots)
    plotting.write_length_csv(plots / "lengths.csv", demos.length, bin_width=20, max_length=params.max_episode_steps)
    plotting.plot_length_histogram(plots / "lengths.png", demos.length, title="D_E^0 lengths")
    plotting.plot_coverage(plots / "coverage.png", demos.tried_goal, demos.tried_success, title="D_E^0 coverage")
    return metrics


def main(argv: list[str] | None = None) -> int:
    """The stage; its exit status (2 after one ``error:`` line for a bad parameter or input)."""
    return exit_status(_main, argv)


def _main(argv: list[str] | None) -> None:
    args = parse_args(argv)
    params, env, goals = validate(args.params)
    check_out(Path(args.out))
    m = run(args, params, env, goals)
    print(
        f"collect_demos: {m['pid_successes']}/{m['goals_tried']} goals flown successfully by the PID, "
        f"{m['n_trajectories']} demonstrations ({m['coverage_pct']:.1f} % coverage, "
        f"{m['mirror_added']} from mirroring), length {m['length_mean']:.0f} ± {m['length_std']:.0f}, "
        f"{m['steps_per_s']:.0f} steps/s -> {args.out}"
    )


if __name__ == "__main__":
    sys.exit(main())
