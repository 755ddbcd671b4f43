"""Stage ``report``: ``reports/results.md``, our Table 2 (mean +- std over seeds) beside the
paper's, the paper's ordering checked on our numbers, and the figures (the stages' own, and the
budget curve of the runs that kept checkpoints)."""

from __future__ import annotations

import math
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence


from gcpo.config import EnvParams
from gcpo.files import InputError, atomic_write, read_json
from gcpo.pipeline.ablations import (
    BudgetPoint, CourseArm, Run, ablation_sections, budget_curves, budget_label, course_arms, fmt_ci,
    intervals_overlap, mean_std, running_means,
)
from gcpo.pipeline.common import DEMONSTRATOR, EVAL_METHODS
from gcpo.quality import success_interval

METHODS: tuple[str, ...] = ("demonstrator", "sac_her_mega", "bc", "gcpo_no_pretrain", "gcpo_no_curriculum", "gcpo")
"""methods in the order of the paper's Table 2, after the demonstrator (not in the paper's table)"""
METHOD_LABELS: dict[str, str] = {
    "demonstrator": "Demonstrator",
    "sac_her_mega": "SAC+HER+MEGA",
    "bc": "BC",
    "gcpo_no_pretrain": "GCPO w/o pre-training",
    "gcpo_no_curriculum": "GCPO w/o curriculum",
    "gcpo": "GCPO",
}

PAPER_TABLE2_NMR: dict[str, dict[int, tuple[float, float]]] = {
    # success % (mean, std) over 5 seeds, hard version, NMR; the paper gives SAC+HER+MEGA and
    # GCPO w/o pre-training once for all demonstration sets
    "sac_her_mega": {k: (8.22, 1.86) for k in range(4)},
    "bc": {0: (17.08, 0.57), 1: (36.54, 1.97), 2: (41.79, 0.44), 3: (42.77, 1.35)},
    "gcpo_no_pretrain": {k: (0.04, 0.03) for k in range(4)},
    "gcpo_no_curriculum": {0: (31.28, 8.97), 1: (43.49, 3.85), 2: (51.28, 2.07), 3: (53.51, 3.18)},
    "gcpo": {0: (45.87, 3.09), 1: (49.12, 1.67), 2: (57.45, 2.49), 3: (59.90, 1.78)},
}
"""the paper's Table 2 (hard version, NMR success %)"""

METRIC_KEYS = ("success_rate_nmr", "success_rate_mr", "mean_length", "mean_smoothness")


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
"""the report's figures: the file under the plots folder, and its caption"""


def fmt(ms: tuple[float, float], digits: int = 2, general: bool = False) -> str:
    """``mean ± std``, or a dash for a NaN mean."""
    m, s = ms
    if math.isnan(m):
        return "–"
    if general:
        return f"{m:.3g} ± {s:.2g}"
    return f"{m:.{digits}f} ± {s:.{digits}f}"


def aggregate(rows: Iterable[Mapping[str, Any]]) -> dict[tuple[str, int], dict[str, tuple[float, float]]]:
    """Group evaluation rows (method, demos, seed, metrics...) into mean +- std per (method, demos)."""
    groups: dict[tuple[str, int], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["method"], int(r.get("demos", 0)))].append(r)
    out = {}
    for key, rs in groups.items():
        out[key] = {m: mean_std([float(r[m]) * (100.0 if m.startswith("success") else 1.0) for r in rs if r.get(m) is not None]) for m in METRIC_KEYS}
        out[key]["n_seeds"] = (float(len(rs)), 0.0)
        scored = [r for r in rs if r.get("success_rate_nmr") is not None and r.get("n_goals")]
        if scored and len(scored) == len(rs):
            lo, hi = success_interval([float(r["success_rate_nmr"]) for r in scored], [int(r["n_goals"]) for r in scored])
            out[key]["ci_nmr"] = (100.0 * lo, 100.0 * hi)
    return out


def _ci(v: Mapping[str, tuple[float, float]] | None) -> tuple[float, float] | None:
    return None if v is None else v.get("ci_nmr")


def ordering_checks(agg: Mapping[tuple[str, int], Mapping[str, tuple[float, float]]], demos: int = 0) -> list[str]:
    """The paper's ordering on NMR success, checked on our numbers, in words."""
    def get(m: str) -> tuple[float, float] | None:
        v = agg.get((m, demos))
        return None if v is None else v["success_rate_nmr"]

    ci_g, ci_n = _ci(agg.get(("gcpo", demos))), _ci(agg.get(("gcpo_no_curriculum", demos)))

    lines = []
    bc, g, gnc, gnp, sac = (get(m) for m in ("bc", "gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain", "sac_her_mega"))
    for name, v in (("GCPO", g), ("GCPO w/o curriculum", gnc)):
        if v is not None and bc is not None:
            diff = v[0] - bc[0]
            verdict = "holds" if diff >= 10.0 else "does not hold"
            lines.append(f"{name} above BC by >= 10 points: {verdict} ({diff:+.2f} points)")
    if bc is not None and sac is not None:
        lines.append(f"BC above SAC+HER+MEGA: {'holds' if bc[0] > sac[0] else 'does not hold'} ({bc[0]:.2f} vs {sac[0]:.2f})")
    if gnp is not None:
        lines.append(f"GCPO w/o pre-training near zero (< 5 %): {'holds' if gnp[0] < 5.0 else 'does not hold'} ({gnp[0]:.2f})")
    if g is not None and gnc is not None and ci_g is not None and ci_n is not None:
        diff = abs(g[0] - gnc[0])
        both = f"GCPO {fmt_ci(ci_g)}, GCPO w/o curriculum {fmt_ci(ci_n)}"
        if intervals_overlap(ci_g, ci_n):
            lines.append(f"GCPO and GCPO w/o curriculum differ by {diff:.2f} points; their 95 % intervals overlap ({both}): not ranked")
        else:
            better = "GCPO" if g[0] > gnc[0] else "GCPO w/o curriculum"
            lines.append(f"{better} ranks higher, by {diff:.2f} points; the 95 % intervals separate ({both})")
    elif g is not None and gnc is not None:
        spread = max(g[1], gnc[1])
        if abs(g[0] - gnc[0]) <= spread:
            lines.append(
                f"GCPO and GCPO w/o curriculum differ by {abs(g[0] - gnc[0]):.2f} points, less than their seed "
                f"spread ({spread:.2f}): not ranked"
            )
        else:
            better = "GCPO" if g[0] > gnc[0] else "GCPO w/o curriculum"
            lines.append(f"{better} ranks higher, by {abs(g[0] - gnc[0]):.2f} points (seed spread {spread:.2f})")
    return lines


def results_table(agg: Mapping[tuple[str, int], Mapping[str, tuple[float, float]]], paper_column: bool = True,
                  demonstrator: str | None = None) -> str:
    """A markdown table shaped like the paper's Table 2, with the paper's numbers beside ours
    (``paper_column`` False: dashes, for a task whose paper figures are Table 7's); the
    demonstrator's row names the PID ``demonstrator`` when given."""
    labels = dict(METHOD_LABELS, **({"demonstrator": f"PID demonstrator ({demonstrator})"} if demonstrator else {}))
    demos_sets = sorted({d for (_, d) in agg})
    head = ("| demonstrations | method | NMR success % (ours) | 95 % interval | NMR success % (paper) | MR success % "
            "| I_l (steps) | I_s | seeds |")  # fmt: skip
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    for d in demos_sets:
        for m in METHODS:
            if (m, d) not in agg:
                continue
            a = agg[(m, d)]
            paper = PAPER_TABLE2_NMR.get(m, {}).get(d) if paper_column else None
            lines.append(
                f"| D_E^{d} | {labels[m]} | {fmt(a['success_rate_nmr'])} | {fmt_ci(a.get('ci_nmr'))} | "
                f"{fmt(paper) if paper else '–'} | "
                f"{fmt(a['success_rate_mr'])} | {fmt(a['mean_length'], 1)} | {fmt(a['mean_smoothness'], general=True)} | {int(a['n_seeds'][0])} |"
            )
    return "\n".join(lines)


BUDGET_FIGURE = "budget_curve"
"""the report's own figure (``.png``) and its plot data (``.csv``, for ``dvc plots``) in ``figures/``"""


def budget_figure(found: Sequence[tuple[Run, str, Sequence[BudgetPoint]]], figdir: Path) -> str | None:
    """GCPO's NMR success against the training budget, a line per ``(run, method, curve)`` of
    :func:`~gcpo.pipeline.ablations.budget_curves` (its seeds' mean, each seed thin; GCPO w/o
    curriculum's drawn dashed), named by :func:`~gcpo.pipeline.ablations.budget_label`, as
    ``figdir/budget_curve.png`` with its rows in ``budget_curve.csv``; its Markdown link, or None
    (and both files removed) when no run kept checkpoints."""
    from gcpo.figures import plot_budget_curve
    from gcpo.files import write_csv

    png, csv = figdir / f"{BUDGET_FIGURE}.png", figdir / f"{BUDGET_FIGURE}.csv"
    if not found:
        png.unlink(missing_ok=True)
        csv.unlink(missing_ok=True)
        return None
    curves = [(budget_label(r.name, m), c) for r, m, c in found]
    rows = [{"run": name, "seed": i, "steps": pt.steps, "success_rate_nmr": v}
            for name, curve in curves for pt in curve for i, v in enumerate(pt.success)]  # fmt: skip
    write_csv(csv, rows, ["run", "seed", "steps", "success_rate_nmr"])
    plot_budget_curve([(name, [pt.steps for pt in c], [pt.success for pt in c]) for name, c in curves], png,
                      dashed=[m != "gcpo" for _, m, _ in found])
    caption = ("GCPO (solid) and GCPO w/o curriculum (dashed): NMR success against the training budget "
               "(runs that kept checkpoints)")
    return f"![{caption}](figures/{png.name})\n\n*{caption}*\n"


COURSE_FIGURE = "curriculum_course"
"""the report's figure of the training curves per recipe and source of behavioural goals (and its ``.csv``)"""
COURSE_PANELS = 4
"""at most this many recipes in that figure: those with the most seeds (then in the report's order)"""


def _seeds_mean(series: Sequence[tuple[Sequence[int], Sequence[float], Sequence[float]]]) -> tuple[list[int], list[float], list[float]]:
    """The seeds' mean online success (each seed's :func:`~gcpo.pipeline.ablations.running_means`)
    and difficulty, over the evaluations every seed has."""
    n = min(len(t) for t, _, _ in series)
    steps = list(series[0][0][:n])
    smooth = [running_means(ok[:n]) for _, ok, _ in series]
    success = [sum(s[i] for s in smooth) / len(smooth) for i in range(n)]
    difficulty = [sum(d[i] for _, _, d in series) / len(series) for i in range(n)]
    return steps, success, difficulty


def course_figure(groups: Sequence[Sequence[CourseArm]], figdir: Path) -> str | None:
    """The training curves of :func:`~gcpo.pipeline.ablations.course_arms` (up to :data:`COURSE_PANELS`
    recipes, those with the most seeds) as ``figdir/curriculum_course.png``, their rows in
    ``curriculum_course.csv``; its Markdown link, or None (both files removed) when no recipe
    trained two sources of behavioural goals."""
    from gcpo.figures import plot_course
    from gcpo.files import write_csv

    png, csv = figdir / f"{COURSE_FIGURE}.png", figdir / f"{COURSE_FIGURE}.csv"
    if not groups:
        png.unlink(missing_ok=True)
        csv.unlink(missing_ok=True)
        return None
    order = sorted(range(len(groups)), key=lambda i: (-sum(len(a.seeds) for a in groups[i]), i))[:COURSE_PANELS]
    panels, rows = [], []
    for i in sorted(order):
        arms = []
        for arm in groups[i]:
            steps, success, difficulty = _seeds_mean([arm.seeds[s] for s in sorted(arm.seeds)])
            arms.append((f"{arm.label} ({len(arm.seeds)} seeds)", steps, success, difficulty))
            recipe, label = (x.replace(",", ";") for x in (groups[i][0].recipe, arm.label))  # CSV cells: no commas
            rows += [{"recipe": recipe, "arm": label, "timesteps": t, "online_success": ok, "difficulty": d}
                     for t, ok, d in zip(steps, success, difficulty)]  # fmt: skip
        panels.append((groups[i][0].recipe, arms))
    write_csv(csv, rows, ["recipe", "arm", "timesteps", "online_success", "difficulty"])
    plot_course(panels, png)
    caption = ("Online success (mean of 3 evaluations) and behavioural-goal difficulty over training, per recipe "
               "and source of behavioural goals")
    return f"![{caption}](figures/{png.name})\n\n*{caption}*\n"


def evaluation_rows(metrics_dir: str | Path, demos: int) -> list[dict[str, Any]]:
    """One row per (method, seed) of the evaluation metrics under ``metrics_dir`` (``evaluate/<method>.json``;
    a method without one is left out), labelled with the demonstration level ``demos``; a corrupt
    file, or none at all, is an :class:`InputError`."""
    rows = []
    for method in EVAL_METHODS:
        f = Path(metrics_dir) / "evaluate" / f"{method}.json"
        if not f.exists():
            continue
        m = read_json(f, "evaluation metrics", keys=["per_seed"])
        if not isinstance(m["per_seed"], dict):
            raise InputError(f"{f}: per_seed is not a mapping of seeds to metrics")
        for seed, r in m["per_seed"].items():
            if not isinstance(r, dict) or not str(seed).isdigit():
                raise InputError(f"{f}: per_seed[{seed!r}] is not a seed's metrics")
            rows.append(dict(r, method=method, demos=demos, seed=int(seed)))
    if not rows:
        raise InputError(f"--metrics {metrics_dir}: holds no evaluation metrics (evaluate/<method>.json); run the evaluate stages first")
    return rows


def run(rows: Sequence[Mapping[str, Any]], *, env: EnvParams, demos: int, seeds: Sequence[int], plots: str, out: str,
        runs: Sequence[Run] = ()) -> None:  # fmt: skip
    """The stage: the report of the evaluation ``rows`` (:func:`evaluation_rows`) as ``out``, with
    the ablation tables of ``runs`` (:mod:`gcpo.pipeline.ablations`: this run first, then the
    experiments kept in the experiments file; none: no ablation tables) and the figures of
    :data:`FIGURES` found under ``plots`` copied beside it (``figures/``); only the report's own
    figures are written or removed there."""
    agg = aggregate(rows)
    out_path = Path(out)
    figdir = out_path.parent / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    links = []
    for rel, caption in FIGURES:
        src = Path(plots) / rel
        dst = figdir / rel.replace("/", "__")
        if src.exists():
            atomic_write(dst, lambda tmp, src=src: shutil.copyfile(src, tmp), suffix=".png")
            links.append(f"![{caption}](figures/{dst.name})\n\n*{caption}*\n")
        else:
            dst.unlink(missing_ok=True)
    budget = budget_figure(budget_curves(runs), figdir)
    if budget is not None:
        links.append(budget)
    course = course_figure(course_arms(runs), figdir)
    if course is not None:
        links.append(course)
    n_goals = rows[0]["n_goals"] if rows else 0
    names = {r["demonstrator"] for r in rows if r["method"] == DEMONSTRATOR and r.get("demonstrator")}
    pid = next(iter(names)) if len(names) == 1 else None  # the F-16's PID (a task's demonstrator has no name)
    tail = [*([*ablation_sections(runs, METHOD_LABELS, PAPER_TABLE2_NMR), ""] if runs else []), "## Figures", "", *links]
    if not env.is_vvc:  # a task of gcpo.tasks: its success under its own reward; the paper's figures are Table 7's
        text = [
            "# Results",
            "",
            f"Task **{env.task}**, reward **{env.reward_type}** (T_max {env.max_episode_steps}); every method evaluated "
            f"by `stages/evaluate.py` on the same {n_goals} seeded goals of the task, success under its "
            f"{env.reward_type} (the other reward's column is empty); mean ± std over seeds {seeds}; demonstrations "
            "D_E^0. The paper's figures for this task are its Table 7 (below, with the experiments of every task).",
            "",
            results_table(agg, paper_column=False),
            "",
        ]
        _write(out_path, text, tail, 6)
        return
    text = [
        "# Results",
        "",
        f"Goal space **{env.goal_space}**, reward **{env.reward_type}** (delta {env.delta}, N_r {env.n_r}, "
        f"T_max {env.max_episode_steps}); every method evaluated by `stages/evaluate.py` on the same {n_goals} seeded "
        f"goals; mean ± std over seeds {seeds}; demonstrations D_E^{demos}. "
        "The paper's numbers are its Table 2 (hard version, NMR, 5 seeds, 2·10^8 steps on its own simulator); "
        "ours come from this pipeline's budgets in `params.yaml`.",
        "",
        results_table(agg, demonstrator=pid),
        "",
        "## The paper's ordering, checked on our numbers (NMR success)",
        "",
        *[f"- {line}" for line in ordering_checks(agg, demos=demos)],
        "",
        "The demonstrator row is the PID that flew D_E^0 (`collect_demos.demonstrator`), flown once by the same "
        "evaluator on the same goals (`evaluate_demonstrator`). "
        "I_l: mean length of successful episodes [steps]; I_s: control smoothness after Mysore et al. "
        "(lower is smoother). 95 % interval: a percentile bootstrap over the seeds and, within each, its "
        "evaluation goals (`gcpo.quality.success_interval`); two methods are ranked only when their "
        "intervals separate.",
        "",
    ]
    _write(out_path, text, tail, 12)


def _write(out_path: Path, head: list[str], tail: list[str], shown: int) -> None:
    """The report ``head + tail`` written atomically; its first ``shown`` lines printed."""
    body = "\n".join([*head, *tail]) + "\n"
    atomic_write(out_path, lambda tmp: tmp.write_text(body))
    print("\n".join(head[:shown]))
