"""Stage ``report``: ``reports/results.md``, our Table 2 beside the paper's, with the figures.

    python stages/report.py --params params.yaml --metrics metrics --plots plots --out reports/results.md
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcpo import pipeline as pl  # noqa: E402
from gcpo.config import BCParams, EnvParams, load_section, load_seeds, read_params  # noqa: E402
from gcpo.files import InputError, atomic_write, read_json  # noqa: E402
from gcpo.stage_cli import parser, require_dir, run_stage  # noqa: E402

FIGURES = [
    ("collect_demos/coverage.png", "PID demonstrations: success over (mu, chi) per speed band"),
    ("collect_demos/lengths.png", "PID demonstration lengths"),
    ("refine_demos/iterations.png", "IRPO refinement: coverage and mean length of D^k"),
    ("pretrain_bc/loss.png", "BC loss curves"),
    ("train_gcpo/gcpo/success.png", "GCPO: online evaluation success over training"),
    ("train_gcpo/gcpo/difficulty.png", "GCPO: difficulty of the behavioural goals over training (eq. 7)"),
    ("train_gcpo/gcpo/goals.png", "GCPO: behavioural goals over training (paper fig. 3c)"),
    ("train_gcpo/gcpo_no_curriculum/success.png", "GCPO w/o curriculum: online evaluation success"),
    ("train_gcpo/gcpo_no_pretrain/success.png", "GCPO w/o pre-training: online evaluation success"),
    ("evaluate/gcpo/achieved_goals.png", "GCPO: achieved goals (paper fig. 3b)"),
    ("evaluate/bc/achieved_goals.png", "BC: achieved goals"),
    ("evaluate/sac_her_mega/achieved_goals.png", "SAC+HER+MEGA: achieved goals"),
]


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--metrics", default="metrics")
    ap.add_argument("--plots", default="plots")
    ap.add_argument("--out", default="reports/results.md")
    args = ap.parse_args()
    raw = read_params(args.params)
    env = load_section(EnvParams, "env", params=raw)
    bc = load_section(BCParams, "pretrain_bc", params=raw)
    seeds = load_seeds(params=raw)

    from gcpo.report import aggregate, ordering_checks, results_table

    require_dir(args.metrics, "--metrics")
    rows = []
    for method in pl.EVAL_METHODS:
        f = Path(args.metrics) / "evaluate" / f"{method}.json"
        if not f.exists():
            continue
        m = read_json(f, "evaluation metrics", keys=["per_seed"])
        if not isinstance(m["per_seed"], dict):
            raise InputError(f"{f}: per_seed is not a mapping of seeds to metrics")
        for seed, r in m["per_seed"].items():
            if not isinstance(r, dict) or not str(seed).isdigit():
                raise InputError(f"{f}: per_seed[{seed!r}] is not a seed's metrics")
            rows.append(dict(r, method=method, demos=bc.demos, seed=int(seed)))
    if not rows:
        raise InputError(f"--metrics {args.metrics}: holds no evaluation metrics (evaluate/<method>.json); run the evaluate stages first")
    agg = aggregate(rows)
    out = Path(args.out)
    figdir = out.parent / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    links = []
    for rel, caption in FIGURES:  # only the report's own figures are written or removed
        src = Path(args.plots) / rel
        dst = figdir / rel.replace("/", "__")
        if src.exists():
            atomic_write(dst, lambda tmp, src=src: shutil.copyfile(src, tmp), suffix=".png")
            links.append(f"![{caption}](figures/{dst.name})\n\n*{caption}*\n")
        else:
            dst.unlink(missing_ok=True)
    n_goals = rows[0]["n_goals"] if rows else 0
    text = [
        "# Results",
        "",
        f"Goal space **{env.goal_space}**, reward **{env.reward_type}** (delta {env.delta}, N_r {env.n_r}, "
        f"T_max {env.max_episode_steps}); every method evaluated by `stages/evaluate.py` on the same {n_goals} seeded "
        f"goals; mean ± std over seeds {seeds}; demonstrations D_E^{bc.demos}. "
        "The paper's numbers are its Table 2 (hard version, NMR, 5 seeds, 2·10^8 steps on its own simulator); "
        "ours come from this pipeline's budgets in `params.yaml`.",
        "",
        results_table(agg),
        "",
        "## The paper's ordering, checked on our numbers (NMR success)",
        "",
        *[f"- {line}" for line in ordering_checks(agg, demos=bc.demos)],
        "",
        "I_l: mean length of successful episodes [steps]; I_s: control smoothness after Mysore et al. "
        "(lower is smoother).",
        "",
        "## Figures",
        "",
        *links,
    ]
    body = "\n".join(text) + "\n"
    atomic_write(out, lambda tmp: tmp.write_text(body))
    print("\n".join(text[:12]))


if __name__ == "__main__":
    run_stage(main)
