"""The report's ablation tables: the paper's Table 2 at every demonstration level, its Table 3
(N x kappa per self-curriculum method), its Table 8 (demonstration quantity and goal
distribution), its appendix F (frame stacking) and its Table 7 (Reach and PointMaze), beside
GCPO against its demonstrator and GCPO's budget curve; each cell from a *run*: this workspace's
pipeline run, or an experiment that ``python -m gcpo.experiments collect`` kept in the
experiments file (``reports/experiments.json``).

A run fills a cell when its params have the cell's values and every param it changed against the
commit it was run from is one the cell names, or one that cannot change the cell's numbers
(:data:`FREE_KEYS`: the speed knobs, ``refine_demos.iterations``, since D^k is the same for any
number of iterations >= k, and ``train_gcpo.checkpoints``). A cell no run fills reads ``not
run``. The paper's figures stand beside ours in each cell (``ours (paper)``).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gcpo.config import SPEED_KNOBS
from gcpo.experiments import CURVE_COLUMNS, CURVE_FILES, read_curve
from gcpo.experiments import flatten_params as flatten
from gcpo.files import InputError, read_json
from gcpo.pipeline.common import DEMONSTRATOR, EVAL_METHODS, flat_summary
from gcpo.quality import success_interval

FREE_KEYS: tuple[str, ...] = ("refine_demos.iterations", "train_gcpo.checkpoints") + tuple(
    f"{section}.{key}" for section, keys in SPEED_KNOBS.items() for key in keys
)
"""params a run may have changed without leaving the cell it fills: the speed knobs
(:data:`gcpo.config.SPEED_KNOBS`), the number of refinement iterations and the checkpoints (a
training's final policy is the same with or without them)"""

PAPER_DEMOS: dict[int, dict[str, Any]] = {
    # the paper's Table 2 (demonstration columns) and appendix E: #traj, traj length, coverage %
    0: {"n": 10264, "length": (281.83, 149.48), "coverage": 20.24},
    1: {"n": 27021, "length": (119.64, 47.55), "coverage": None},
    2: {"n": 34952, "length": (115.76, 45.65), "coverage": None},
    3: {"n": 39835, "length": (116.56, 47.62), "coverage": 78.55},
}
"""the paper's demonstration sets D_E^0..D_E^3 (on its 50,715-goal grid)"""

PAPER_TABLE3: dict[str, dict[tuple[int, float], tuple[float, float]]] = {
    "rig": {(32, 0.9): (46.28, 1.10), (96, 0.9): (47.22, 1.51), (320, 0.9): (49.03, 1.54),
            (32, 0.99): (47.23, 0.88), (96, 0.99): (46.49, 2.97), (320, 0.99): (47.62, 1.34),
            (32, 0.995): (46.14, 4.79), (96, 0.995): (47.75, 1.70), (320, 0.995): (48.13, 2.01)},
    "discern": {(32, 0.9): (46.92, 3.54), (96, 0.9): (47.20, 2.49), (320, 0.9): (49.36, 1.91),
                (32, 0.99): (45.43, 1.52), (96, 0.99): (48.59, 3.94), (320, 0.99): (48.18, 2.51),
                (32, 0.995): (47.06, 2.51), (96, 0.995): (47.36, 1.98), (320, 0.995): (50.08, 1.07)},
    "mega": {(32, 0.9): (42.58, 1.69), (96, 0.9): (45.87, 3.09), (320, 0.9): (48.62, 2.35),
             (32, 0.99): (43.35, 1.00), (96, 0.99): (45.06, 1.30), (320, 0.99): (49.21, 2.23),
             (32, 0.995): (43.56, 0.63), (96, 0.995): (46.42, 2.42), (320, 0.995): (46.19, 4.27)},
}  # fmt: skip
"""the paper's Table 3: GCPO NMR success % per (N, kappa), on D_E^0 (its MEGA cell N = 96,
kappa = 0.9 is Table 2's GCPO on D_E^0)"""

TABLE3_DEMOS = 0
"""the demonstration level of the paper's Table 3"""
TABLE3_N = (32, 96, 320)
TABLE3_KAPPA = (0.9, 0.99, 0.995)
SAMPLER_LABELS = {"mega": "MEGA", "rig": "RIG", "discern": "DISCERN"}

PAPER_TABLE8: dict[str, tuple[tuple[float, float] | str, tuple[float, float] | str]] = {
    "10%": ((13.74, 0.99), (39.18, 2.64)),
    "50%": ("96.53 % of 100 %", "95.94 % of 100 %"),
    "100%": ((17.08, 0.57), (45.06, 1.30)),
    "1000": ("–", "–"),
    "chi90": ((1.18, 0.38), (3.34, 0.61)),
}
"""the paper's Table 8 (VVC rows: BC, GCPO NMR success %) and section 4.3.1 (50 %, relative)"""

_NO_GOALS = {"pretrain_bc.goals.v": None, "pretrain_bc.goals.mu": None, "pretrain_bc.goals.chi": None}
TABLE8_ROWS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("10%", "10 % of D_E^{k}", {"pretrain_bc.fraction": 0.1, "pretrain_bc.count": 0, **_NO_GOALS}),
    ("50%", "50 % of D_E^{k}", {"pretrain_bc.fraction": 0.5, "pretrain_bc.count": 0, **_NO_GOALS}),
    ("100%", "D_E^{k}", {"pretrain_bc.fraction": 1.0, "pretrain_bc.count": 0, **_NO_GOALS}),
    ("1000", "1000 of D_E^{k}", {"pretrain_bc.fraction": 1.0, "pretrain_bc.count": 1000, **_NO_GOALS}),
    ("chi90", "D_[chi=90] of D_E^{k}", {"pretrain_bc.fraction": 1.0, "pretrain_bc.count": 0,
                                        "pretrain_bc.goals.v": None, "pretrain_bc.goals.mu": None,
                                        "pretrain_bc.goals.chi": [90, 90]}),
)  # fmt: skip
"""Table 8's rows: key, label, the BC params that define it (with ``pretrain_bc.demos`` = the level)"""

LEVEL_METHODS = ("bc", "gcpo_no_curriculum", "gcpo")


@dataclass
class Run:
    """A pipeline run the tables can read: its name, the params it ran with (flattened to dotted
    keys), the ones it changed against its baseline, its metrics files (path -> data) and the
    training curves of its GCPO variants."""

    name: str
    params: dict[str, Any]
    changed: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    curves: dict[str, Any] = field(default_factory=dict)
    """its GCPO variants' training curves (variant -> columns, :func:`gcpo.experiments.read_curve`)"""


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) and not isinstance(b, bool):
        return float(a) == float(b)
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _free(key: str) -> bool:
    return key in FREE_KEYS


def fills(run: Run, spec: Mapping[str, Any]) -> bool:
    """Whether ``run`` fills the cell ``spec`` (dotted key -> value): it has every value, and
    changed nothing else but :data:`FREE_KEYS`. A run on another task (``env.task``) fills only
    cells that name that task."""
    if run.params.get("env.task", "vvc") != spec.get("env.task", "vvc"):
        return False
    if not all(k in run.params and _same(run.params[k], v) for k, v in spec.items()):
        return False
    return all(k in spec or _free(k) for k in run.changed)


def find_run(runs: Sequence[Run], spec: Mapping[str, Any], needs: str) -> Run | None:
    """The first run that fills ``spec`` and has the metrics file ``needs``."""
    for r in runs:
        if needs in r.metrics and fills(r, spec):
            return r
    return None


def experiment_runs(path: str | Path) -> list[Run]:
    """The finished experiments of an experiments file (``python -m gcpo.experiments collect``);
    a file that is not one is an :class:`InputError` naming it."""
    data = read_json(path, "experiments file", keys=["experiments"])
    recs = data["experiments"]
    if not isinstance(recs, list):
        raise InputError(f"{path}: 'experiments' is not a list of experiment records")
    runs = []
    for i, r in enumerate(recs):
        if not isinstance(r, Mapping) or not all(isinstance(r.get(k), Mapping) for k in ("params", "changed", "metrics")):
            raise InputError(f"{path}: experiments[{i}] is not a record with params, changed and metrics mappings")
        curves = r.get("curves", {})
        if not isinstance(curves, Mapping) or not all(_is_curve(c) for c in curves.values()):
            raise InputError(f"{path}: experiments[{i}]'s curves are not training curves per variant")
        if r.get("state") == "done":
            runs.append(Run(name=str(r.get("name")), params=dict(r["params"]), changed=dict(r["changed"]),
                            metrics=dict(r["metrics"]), curves=dict(curves)))  # fmt: skip
    return runs


def _is_curve(c: Any) -> bool:
    """Whether ``c`` is a training curve's columns (:data:`gcpo.experiments.CURVE_COLUMNS`, lists of one length)."""
    cols = tuple(CURVE_COLUMNS.values())
    return (isinstance(c, Mapping) and all(isinstance(c.get(k), list) for k in cols)
            and len({len(c[k]) for k in cols}) == 1)  # fmt: skip


def workspace_run(params: Mapping[str, Any], metrics_dir: str | Path, demos_dir: str | Path | None = None,
                  bc_dir: str | Path | None = None, plots_dir: str | Path | None = None) -> Run:  # fmt: skip
    """This workspace's run: ``params`` (the params file's data), the evaluation metrics under
    ``metrics_dir``, what the tables read of its demonstration sets (each set's summary in
    ``demos_dir``: ``d0/`` and ``refined/d<k>/``) and of its BC models (``bc_dir/seed_*/``), and
    its GCPO variants' training curves under ``plots_dir`` (the files of
    :data:`gcpo.experiments.CURVE_FILES` below ``plots/``). Those are read from the outputs
    themselves, which hold no timings, so that a forced re-run of a stage that writes the same
    bytes leaves the report up to date."""
    curves = {}
    for variant, rel in CURVE_FILES.items() if plots_dir is not None else ():
        f = Path(plots_dir) / Path(rel).relative_to("plots")
        if f.exists():
            curve = read_curve(f.read_text())
            if curve is None:
                raise InputError(f"{f}: not a training curve (columns seed, timesteps, eval_success_rate, "
                                 "behaviour_goal_difficulty)")  # fmt: skip
            curves[variant] = curve
    mdir = Path(metrics_dir)
    metrics: dict[str, Any] = {}
    for m in EVAL_METHODS:
        f = mdir / "evaluate" / f"{m}.json"
        if f.exists():
            metrics[f"metrics/evaluate/{m}.json"] = read_json(f, "metrics")
    if demos_dir is not None:
        sets: dict[str, Any] = {}
        d0 = Path(demos_dir) / "d0" / "meta.json"
        if d0.exists():
            sets["d0"] = read_json(d0, "demonstration set", keys=["summary"])["summary"]
        index = Path(demos_dir) / "refined" / "index.json"
        if index.exists():
            for name in read_json(index, "refined sets index", keys=["sets"])["sets"]:
                meta = Path(demos_dir) / "refined" / str(name) / "meta.json"
                sets[str(name)] = read_json(meta, "demonstration set", keys=["summary"])["summary"]
        if sets:
            metrics["metrics/refine_demos.json"] = sets
    if bc_dir is not None:
        used = [read_json(f, "BC metrics").get("n_demos_used") for f in sorted(Path(bc_dir).glob("seed_*/metrics.json"))]
        used = [u for u in used if isinstance(u, (int, float))]
        if used:
            metrics["metrics/pretrain_bc.json"] = {"n_demos_used": sum(used) / len(used)}
    return Run(name="this run (params.yaml)", params=flatten(params), metrics=metrics, curves=curves)


def fill_missing_params(runs: Sequence[Run]) -> list[Run]:
    """``runs`` with the params an experiment's record lacks taken from the first run's (this
    checkout's ``params.yaml``): a key added to the params after the experiment ran came with the
    value that keeps what ran before (``env.task`` vvc, ``env.frame_stack`` 1, MEGA's candidates
    from the mixture, ...), so the experiment ran with it. The first run is left as it is."""
    if not runs:
        return []
    base = runs[0]
    return [base, *(Run(name=r.name, params={**base.params, **r.params}, changed=r.changed, metrics=r.metrics,
                        curves=r.curves) for r in runs[1:])]  # fmt: skip


SEEDS_KEY = "seeds"
"""the param that lists a run's seeds: runs that differ only in it are pooled (:func:`pool_seeds`)"""


def _seed_set(run: Run) -> frozenset[int] | None:
    """``run``'s seeds, or None where its ``seeds`` param is not a list of distinct integers."""
    s = run.params.get(SEEDS_KEY)
    if not isinstance(s, list) or not s or not all(isinstance(x, int) and not isinstance(x, bool) for x in s):
        return None
    return frozenset(s) if len(set(s)) == len(s) else None


def _dumps(x: Any) -> str:
    return json.dumps(x, sort_keys=True)


def _own_per_seed(run: Run, path: str, seeds: frozenset[int], outside: Sequence[Run]) -> Mapping[str, Any] | None:
    """``run``'s per-seed results in the metrics file ``path`` when they are its own: one entry per
    seed of ``seeds`` and none of the ``outside`` runs' file (DVC hands an experiment the file of
    the commit it ran from for every stage it did not run: the first run's files are in every
    experiment of this commit, and they are the first run's own); else None."""
    m = run.metrics.get(path)
    per_seed = m.get("per_seed") if isinstance(m, Mapping) else None
    if not isinstance(per_seed, Mapping) or set(per_seed) != {str(s) for s in seeds}:
        return None
    mine = _dumps(per_seed)
    for q in outside:
        theirs = q.metrics.get(path)
        if isinstance(theirs, Mapping) and _dumps(theirs.get("per_seed")) == mine:
            return None
    return per_seed


def pool_seeds(runs: Sequence[Run]) -> list[Run]:
    """``runs``, then one run per class of them that ran the same params but their seeds
    (``seeds``; the same checkpoints; :data:`FREE_KEYS` aside): the class's seeds as one run, named
    ``a + b`` after the runs it drew on, so that an experiment repeated on other seeds
    (``-S 'seeds=[2,3]'``) widens the tables' figures and intervals instead of only standing beside
    them. Per metrics file (an evaluation, BC), the per-seed results of every run whose results
    there are its own (an entry per seed it ran, and no other run's file: DVC hands an experiment
    the file of the commit it ran from for each stage it did not run), the first run for a seed
    kept where seeds repeat; a file is pooled when two runs or more add to it, and kept when it then
    covers every pooled seed. A file no seed keys, the same in every run of the class (the
    demonstrator's evaluation, the demonstration sets), is kept as it is. A class with nothing to
    pool adds no run."""
    base_seeds = _seed_set(runs[0]) if runs else None
    classes: list[list[Run]] = []
    for r in runs:
        if _seed_set(r) is None:
            continue
        for c in classes:
            if _same_params(c[0], r, but=(SEEDS_KEY,)) and _same(
                    c[0].params.get("train_gcpo.checkpoints"), r.params.get("train_gcpo.checkpoints")):  # fmt: skip
                c.append(r)
                break
        else:
            classes.append([r])
    pooled = []
    for c in (c for c in classes if len(c) > 1):
        outside = [q for q in runs if all(q is not m for m in c)]
        owners: dict[str, list[tuple[Run, Mapping[str, Any]]]] = {}
        for path in sorted(set().union(*(m.metrics for m in c))):
            found: list[tuple[Run, Mapping[str, Any]]] = []
            taken: set[int] = set()
            for m in c:
                seeds = _seed_set(m) or frozenset()  # never empty: the classes hold runs with seeds
                own = _own_per_seed(m, path, seeds, () if m is runs[0] else outside)  # the first run's are its own
                if own is not None and not taken & seeds:
                    found.append((m, own))
                    taken |= seeds
            if len(found) > 1:
                owners[path] = found
        if not owners:
            continue
        seeds = sorted({int(k) for found in owners.values() for _, own in found for k in own})
        metrics: dict[str, Any] = {}
        for path in sorted(set.intersection(*(set(m.metrics) for m in c))):
            files = [m.metrics[path] for m in c]
            keyed = isinstance(files[0], Mapping) and "per_seed" in files[0]
            if all(_dumps(f) == _dumps(files[0]) for f in files) and (not keyed or path.endswith(f"/{DEMONSTRATOR}.json")):
                metrics[path] = files[0]
        drawn: set[int] = set()  # id() of the runs a kept file draws on
        for path, found in owners.items():
            merged = {int(k): v for _, own in found for k, v in own.items()}
            if sorted(merged) == seeds:
                metrics[path] = flat_summary([dict(merged[s], seed=s) for s in seeds])
                drawn.update(id(m) for m, _ in found)
        used = [m for m in c if id(m) in drawn]
        if not used:
            continue
        changed: dict[str, Any] = {}
        for m in used:
            changed.update(m.changed)
        changed.pop(SEEDS_KEY, None)
        if base_seeds is None or set(seeds) != base_seeds:
            changed[SEEDS_KEY] = seeds
        pooled.append(Run(name=" + ".join(m.name for m in used), params=dict(c[0].params, **{SEEDS_KEY: seeds}),
                          changed=changed, metrics=metrics))  # fmt: skip
    return [*runs, *pooled]


def mean_std(values: Sequence[float | None]) -> tuple[float, float]:
    """Mean and (population) std of ``values`` without None and NaN; NaN, NaN when none is left."""
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=0))


def fmt_ci(ci: tuple[float, float] | None) -> str:
    """``[lo, hi]`` of a 95 % interval in percent, or a dash."""
    return "–" if ci is None else f"[{ci[0]:.1f}, {ci[1]:.1f}]"


def intervals_overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether two intervals ``(lo, hi)`` share a point: two methods whose 95 % intervals overlap
    are not ranked."""
    return a[0] <= b[1] and b[0] <= a[1]


def seed_stat(run: Run, method: str, key: str = "success_rate_nmr") -> tuple[float, float, int] | None:
    """Mean, population std and count over the seeds of ``run``'s evaluation of ``method``
    (success rates in %); None when it has none."""
    vals = [v for v, _ in _per_seed(run, method, key)]
    if not vals:
        return None
    scale = 100.0 if key.startswith("success") else 1.0
    mean, std = mean_std([v * scale for v in vals])
    return mean, std, len(vals)


def _per_seed(run: Run, method: str, key: str) -> list[tuple[float, int | None]]:
    m = run.metrics.get(f"metrics/evaluate/{method}.json")
    per_seed = m.get("per_seed") if isinstance(m, Mapping) else None
    if not isinstance(per_seed, Mapping):
        return []
    out = []
    for r in per_seed.values():
        if isinstance(r, Mapping) and isinstance(r.get(key), (int, float)) and not math.isnan(float(r[key])):
            n = r.get("n_goals")
            out.append((float(r[key]), int(n) if isinstance(n, (int, float)) and n > 0 else None))
    return out


def success_ci(run: Run | None, method: str) -> tuple[float, float] | None:
    """The 95 % bootstrap interval of ``run``'s NMR success of ``method`` in %
    (:func:`gcpo.quality.success_interval`); None without per-seed goal counts."""
    rows = _per_seed(run, method, "success_rate_nmr") if run is not None else []
    if not rows or any(n is None for _, n in rows):
        return None
    lo, hi = success_interval([v for v, _ in rows], [n for _, n in rows])
    return 100.0 * lo, 100.0 * hi


def _ours(run: Run | None, method: str) -> str:
    """``mean ± std [lo, hi]`` of ``run``'s NMR success of ``method``, or ``not run``."""
    stat = seed_stat(run, method) if run is not None else None
    if stat is None:
        return "not run"
    ci = success_ci(run, method)
    return f"{stat[0]:.2f} ± {stat[1]:.2f}" + ("" if ci is None else f" {fmt_ci(ci)}")


def _paper(v: tuple[float, float] | str | None) -> str:
    if v is None:
        return "–"
    return v if isinstance(v, str) else f"{v[0]:.2f} ± {v[1]:.2f}"


def _used(runs: Sequence[Run | None]) -> str:
    names = []
    for r in runs:
        if r is not None and r.name not in names:
            names.append(r.name)
    return "Runs: " + (", ".join(f"`{n}`" for n in names) if names else "none yet") + "."


def levels_section(runs: Sequence[Run], labels: Mapping[str, str],
                   paper: Mapping[str, Mapping[int, tuple[float, float]]]) -> list[str]:  # fmt: skip
    """Table 2 at D_E^0..D_E^3: BC, GCPO w/o curriculum and GCPO per level (ours, ``paper``'s),
    and the demonstration sets themselves (count, coverage of our grid, mean length)."""
    used: list[Run | None] = []
    head = "| method | " + " | ".join(f"D_E^{k}" for k in range(4)) + " |"
    lines = [head, "|---|" + "---|" * 4]
    for m in LEVEL_METHODS:
        cells = []
        for k in range(4):
            r = find_run(runs, {"pretrain_bc.demos": k, "pretrain_bc.fraction": 1.0, "pretrain_bc.count": 0, **_NO_GOALS},
                         f"metrics/evaluate/{m}.json")  # fmt: skip
            used.append(r)
            cells.append(f"{_ours(r, m)} ({_paper(paper.get(m, {}).get(k))})")
        lines.append(f"| {labels[m]} | " + " | ".join(cells) + " |")
    demo_lines = ["| set | #traj (ours) | #traj (paper) | coverage % (ours) | coverage % (paper) "
                  "| traj length (ours) | traj length (paper) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for k in range(4):
        key = f"d{k}"
        r = next((x for x in runs if isinstance(x.metrics.get("metrics/refine_demos.json"), Mapping)
                  and key in x.metrics["metrics/refine_demos.json"]
                  and all(c.startswith(("pretrain_bc.", "warmup_value.", "train_gcpo.", "train_sac_her_mega.",
                                        "evaluate.")) or _free(c) for c in x.changed)), None)  # fmt: skip
        used.append(r)
        p = PAPER_DEMOS[k]
        if r is None:
            ours_n = ours_c = ours_l = "not run"
        else:
            d = r.metrics["metrics/refine_demos.json"][key]
            ours_n = str(int(d.get("n_trajectories", 0)))
            ours_c = f"{float(d.get('coverage_pct', float('nan'))):.2f}"
            ours_l = f"{float(d.get('length_mean', float('nan'))):.2f} ± {float(d.get('length_std', float('nan'))):.2f}"
        paper_c = "–" if p["coverage"] is None else f"{p['coverage']:.2f}"
        demo_lines.append(f"| D_E^{k} | {ours_n} | {p['n']} | {ours_c} | {paper_c} | {ours_l} | {_paper(p['length'])} |")
    return [
        "## Table 2 at every demonstration level",
        "",
        "NMR success % over seeds, ours (mean ± std, then the 95 % bootstrap interval) with the paper's "
        "Table 2 in brackets, each method trained on D_E^k "
        "(`dvc exp run -S refine_demos.iterations=3 -S pretrain_bc.demos=k`); the rest of each run is "
        "this run's params.",
        "",
        *lines,
        "",
        "The demonstration sets (IRPO, `stages/refine_demos.py`; coverage: of our goal grid, the paper's of its "
        "50,715-goal grid):",
        "",
        *demo_lines,
        "",
        _used(used),
    ]


def table3_section(runs: Sequence[Run]) -> list[str]:
    """Table 3: GCPO's NMR success per (N, kappa) and self-curriculum method, on D_E^0."""
    out = [
        "## Table 3: N × κ",
        "",
        f"GCPO NMR success % over seeds on D_E^{TABLE3_DEMOS}, ours (mean ± std [95 % interval]) with the "
        "paper's Table 3 in brackets: "
        "N goals per online evaluation (`train_gcpo.curriculum.n_eval_goals`), κ the decay of the "
        "achieved-goal weights (`train_gcpo.curriculum.kappa`), per self-curriculum method "
        "(`train_gcpo.curriculum.sampler`).",
        "",
    ]
    used: list[Run | None] = []
    for sampler, label in SAMPLER_LABELS.items():
        lines = [f"| {label}: κ \\ N | " + " | ".join(str(n) for n in TABLE3_N) + " |", "|---|" + "---|" * len(TABLE3_N)]
        sums: dict[int, list[float]] = {n: [] for n in TABLE3_N}
        for kappa in TABLE3_KAPPA:
            cells = []
            for n in TABLE3_N:
                spec = {"pretrain_bc.demos": TABLE3_DEMOS, "train_gcpo.curriculum.sampler": sampler,
                        "train_gcpo.curriculum.n_eval_goals": n, "train_gcpo.curriculum.kappa": kappa}  # fmt: skip
                r = find_run(runs, spec, "metrics/evaluate/gcpo.json")
                used.append(r)
                ours = seed_stat(r, "gcpo") if r is not None else None
                if ours is not None:
                    sums[n].append(ours[0])
                cells.append(f"{_ours(r, 'gcpo')} ({_paper(PAPER_TABLE3[sampler][(n, kappa)])})")
            lines.append(f"| {kappa} | " + " | ".join(cells) + " |")
        avg = []
        for n in TABLE3_N:
            paper_avg = sum(PAPER_TABLE3[sampler][(n, k)][0] for k in TABLE3_KAPPA) / len(TABLE3_KAPPA)
            ours_avg = f"{sum(sums[n]) / len(sums[n]):.2f}" if len(sums[n]) == len(TABLE3_KAPPA) else "–"
            avg.append(f"{ours_avg} ({paper_avg:.2f})")
        lines.append("| avg. | " + " | ".join(avg) + " |")
        out += [*lines, ""]
    out.append(_used(used))
    return out


def table8_section(runs: Sequence[Run]) -> list[str]:
    """Table 8: BC and GCPO on part of the demonstrations (a fraction, a count, one heading)."""
    lines = ["| demonstrations | #demos used | BC (ours) | BC (paper) | GCPO (ours) | GCPO (paper) |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    used: list[Run | None] = []
    for level in (0, 1):
        for key, label, spec in TABLE8_ROWS:
            spec = {"pretrain_bc.demos": level, **spec}
            r_bc = find_run(runs, spec, "metrics/evaluate/bc.json")
            r_g = find_run(runs, spec, "metrics/evaluate/gcpo.json")
            used += [r_bc, r_g]
            n_used = "–"
            src = r_bc or r_g
            if src is not None and isinstance(src.metrics.get("metrics/pretrain_bc.json"), Mapping):
                v = src.metrics["metrics/pretrain_bc.json"].get("n_demos_used")
                n_used = str(int(v)) if isinstance(v, (int, float)) else "–"
            paper = PAPER_TABLE8[key] if level == 0 else ("–", "–")
            lines.append(f"| {label.format(k=level)} | {n_used} | {_ours(r_bc, 'bc')} | {_paper(paper[0])} | "
                         f"{_ours(r_g, 'gcpo')} | {_paper(paper[1])} |")  # fmt: skip
    return [
        "## Table 8: demonstration quantity and goal distribution",
        "",
        "NMR success % over seeds of BC and GCPO pre-trained on part of D_E^k: a fraction "
        "(`pretrain_bc.fraction`), a number drawn at random (`pretrain_bc.count`), or the goals of one "
        "heading (`pretrain_bc.goals.chi=[90,90]`). The paper's rows are on its D_E = D_E^0 "
        "(10,264 demonstrations, 1000 for its 10 %, 144 at chi = 90).",
        "",
        *lines,
        "",
        _used(used),
    ]


FRAME_STACKS = (1, 4)
"""the frame-stacking rows the report always shows (others appear when a run has them)"""
FRAME_STACK_METHODS = ("bc", "gcpo", "sac_her_mega")


def framestack_section(runs: Sequence[Run], labels: Mapping[str, str]) -> list[str]:
    """Appendix F: BC, GCPO and SAC+HER+MEGA with the policy's input extended to the last k
    states (``env.frame_stack``), on this run's demonstration level."""
    level = runs[0].params.get("pretrain_bc.demos", 1) if runs else 1
    ks = sorted({*FRAME_STACKS, *(int(r.params["env.frame_stack"]) for r in runs if isinstance(r.params.get("env.frame_stack"), int))})
    head = "| states seen (k) | " + " | ".join(labels[m] for m in FRAME_STACK_METHODS) + " |"
    lines = [head, "|---|" + "---|" * len(FRAME_STACK_METHODS)]
    used: list[Run | None] = []
    for k in ks:
        cells = []
        for m in FRAME_STACK_METHODS:
            r = find_run(runs, {"env.frame_stack": k, "pretrain_bc.demos": level}, f"metrics/evaluate/{m}.json")
            used.append(r)
            cells.append(_ours(r, m))
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return [
        "## Frame stacking (appendix F)",
        "",
        f"NMR success % over seeds (mean ± std [95 % interval]) with the policy's input extended to the last k "
        f"states (`dvc exp run -S env.frame_stack=k`), on D_E^{level}. The paper gives no table, only its figure 8: "
        "every method lost some success with the stacked input.",
        "",
        *lines,
        "",
        _used(used),
    ]


PAPER_TABLE7: dict[tuple[str, str], dict[str, tuple[float, float]]] = {
    ("reach", "MR"): {"sac_her_mega": (100.0, 0.0), "bc": (70.63, 2.99), "gcpo": (100.0, 0.0)},
    ("reach", "NMR"): {"sac_her_mega": (0.72, 1.34), "bc": (10.52, 11.70), "gcpo": (80.26, 17.01)},
    ("pointmaze", "MR"): {"sac_her_mega": (100.0, 0.0), "bc": (75.96, 5.34), "gcpo": (93.33, 3.06)},
    ("pointmaze", "NMR"): {"sac_her_mega": (4.17, 0.93), "bc": (22.8, 3.71), "gcpo": (47.50, 8.06)},
}
"""the paper's Table 7: success % on Reach and PointMaze per reward (5 seeds)"""

TABLE7_METHODS = ("sac_her_mega", "bc", "gcpo")
TASK_LABELS = {"reach": "Reach", "pointmaze": "PointMaze"}


def task_run(runs: Sequence[Run], task: str, reward_type: str, demos: str = "MR") -> Run | None:
    """The first run on ``task`` (``env.task``) under ``reward_type`` whose demonstrations flew
    under ``demos`` (``collect_demos.reward_type``; the paper's are the Markovian goal's under both
    rewards) and that evaluated GCPO. A task's run changes the budgets that fit its simulator's
    speed, so any other change is allowed; the table says which budgets each cell had."""
    for r in runs:
        if (r.params.get("env.task") == task and r.params.get("env.reward_type") == reward_type
                and r.params.get("collect_demos.reward_type") == demos and "metrics/evaluate/gcpo.json" in r.metrics):
            return r
    return None


def _task_cell(run: Run | None, method: str, reward_type: str, paper: tuple[float, float]) -> str:
    stat = seed_stat(run, method, f"success_rate_{reward_type.lower()}") if run is not None else None
    ours = "not run" if stat is None else f"{stat[0]:.2f} ± {stat[1]:.2f}"
    return f"{ours} ({_paper(paper)})"


def _budget(run: Run | None) -> str:
    if run is None:
        return "–"
    p = run.params
    return (f"{p.get('collect_demos.task_goals')} goals, PPO {p.get('train_gcpo.ppo.total_steps')}, "
            f"SAC {p.get('train_sac_her_mega.total_steps')}, T_max {p.get('env.max_episode_steps')}, "
            f"seeds {p.get('seeds')}, {p.get('evaluate.n_goals')} eval goals")


def table7_section(runs: Sequence[Run]) -> list[str]:
    """The paper's Table 7: SAC + HER + MEGA, BC and GCPO on Reach and PointMaze under MR and NMR,
    each row from a run of that task and reward (:func:`task_run`), and the paper's ordering checked."""
    rows, checks, used = [], [], []
    for task in ("reach", "pointmaze"):
        for rt in ("MR", "NMR"):
            run = task_run(runs, task, rt)
            used.append(run)
            paper = PAPER_TABLE7[(task, rt)]
            cells = [_task_cell(run, m, rt, paper[m]) for m in TABLE7_METHODS]
            rows.append(f"| {TASK_LABELS[task]} | {rt} | " + " | ".join(cells) + f" | {_budget(run)} |")
            if rt == "NMR" and (extra := task_run(runs, task, rt, demos="NMR")) is not None:
                used.append(extra)  # an ablation: demonstrations that show the path condition
                cells = [_task_cell(extra, m, rt, paper[m]) for m in TABLE7_METHODS]
                rows.append(f"| {TASK_LABELS[task]} | NMR, NMR demonstrations | " + " | ".join(cells)
                            + f" | {_budget(extra)} |")
            key = f"success_rate_{rt.lower()}"
            g = seed_stat(run, "gcpo", key) if run is not None else None
            sac = seed_stat(run, "sac_her_mega", key) if run is not None else None
            if g is None or sac is None:
                continue
            gap = g[0] - sac[0]
            if rt == "MR":
                verdict = "close to" if abs(gap) <= 10.0 else ("above" if gap > 0 else "below")
                checks.append(f"{TASK_LABELS[task]}, MR: GCPO {g[0]:.1f} % is {verdict} SAC + HER + MEGA "
                              f"{sac[0]:.1f} % (paper: about equal)")
            else:
                verdict = "above" if gap > 0 else "not above"
                checks.append(f"{TASK_LABELS[task]}, NMR: GCPO {g[0]:.1f} % is {verdict} SAC + HER + MEGA "
                              f"{sac[0]:.1f} % by {gap:+.1f} points (paper: far above, +{paper['gcpo'][0] - paper['sac_her_mega'][0]:.1f})")
    return [
        "## Table 7: Reach and PointMaze",
        "",
        "Success % under each task's own reward, ours (paper); the paper: 5 seeds, its budgets. A row comes from a "
        "run with `env.task` and `env.reward_type` set (`scripts/table7.sh`); its budgets are in the last column. "
        "As the paper's, the demonstrations fly to the goal (`collect_demos.reward_type` MR) under both rewards, so "
        "under NMR the path condition is learnt from the reward; a row \"NMR, NMR demonstrations\" (`DEMOS=same`) "
        "has demonstrations that meet it.",
        "",
        "| Task | Reward | SAC + HER + MEGA | BC | GCPO | our budget |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        *([f"- {c}" for c in checks] or ["- no task run yet"]),
        "",
        _used(used),
    ]


DEMONSTRATOR_KEYS = ("collect_demos.demonstrator", "pretrain_bc.demos")
"""what a run of the demonstrator table may have changed (besides :data:`FREE_KEYS` and GCPO's
PPO settings, :data:`PPO_PREFIX`)"""
PPO_PREFIX = "train_gcpo.ppo."
"""GCPO's PPO settings (its budget among them): a run of the demonstrator table may change them,
and its row says which it changed"""
CURRICULUM_PREFIX = "train_gcpo.curriculum."
"""the keys the curriculum section's arms may differ in"""
TRAINED_PREFIXES = (PPO_PREFIX, CURRICULUM_PREFIX)
"""how GCPO trained: its PPO settings and its curriculum's (the source of its behavioural goals);
a run of the demonstrator table may change them, and its row names what it changed"""
OUT_FLY_LENGTH = 0.8
"""a policy out-flies its demonstrator when, on every seed, it succeeds on at least as many
evaluation goals and its successes take at most this fraction of the demonstrator's mean length"""
DEMONSTRATOR_EVAL_PARAMS = ("collect_demos.demonstrator", "evaluate.seed", "evaluate.n_goals", "env")
"""the params of the ``evaluate_demonstrator`` stage (``dvc.yaml``; a section name stands for all
of its keys): two runs with the same values flew the same PID on the same goals, so a run that
did not fly its PID itself can read another's flight"""


def _demonstrator_params(run: Run) -> dict[str, Any]:
    return {k: v for k, v in run.params.items()
            if any(k == p or k.startswith(f"{p}.") for p in DEMONSTRATOR_EVAL_PARAMS)}  # fmt: skip


def _demonstrator_donor(run: Run, flown: Sequence[tuple[Run, dict[str, Any]]]) -> Run | None:
    """The first other run of ``flown`` (the runs that flew their demonstrator themselves, each with
    its :func:`_demonstrator_params`) with ``run``'s :data:`DEMONSTRATOR_EVAL_PARAMS`."""
    mine = _demonstrator_params(run)
    for d, theirs in flown:
        if d is not run and set(theirs) == set(mine) and all(_same(theirs[k], v) for k, v in mine.items()):
            return d
    return None


def _mean_length(run: Run, method: str) -> list[float]:
    return [v for v, _ in _per_seed(run, method, "mean_length")]


def _success_and_length(run: Run, method: str) -> list[tuple[float, float | None]]:
    """Per seed of ``method``'s evaluation: (NMR success %, mean length of successes, None
    where it had none)."""
    m = run.metrics.get(f"metrics/evaluate/{method}.json")
    per_seed = m.get("per_seed") if isinstance(m, Mapping) else None
    out = []
    for r in per_seed.values() if isinstance(per_seed, Mapping) else ():
        v, n = (r.get("success_rate_nmr"), r.get("mean_length")) if isinstance(r, Mapping) else (None, None)
        if isinstance(v, (int, float)) and not math.isnan(float(v)):
            ok = isinstance(n, (int, float)) and not math.isnan(float(n))
            out.append((100.0 * float(v), float(n) if ok else None))
    return out


def _per_seed_results(run: Run, method: str) -> str:
    m = run.metrics.get(f"metrics/evaluate/{method}.json")
    return json.dumps(m.get("per_seed") if isinstance(m, Mapping) else None, sort_keys=True)


def _shared_uniform(runs: Sequence[Run]) -> list[Run]:
    """The runs other than the first whose GCPO w/o curriculum results another run has too: DVC's
    copy of a baseline's metrics file for an experiment that did not run that stage (the first
    run's, or an older commit's shared by several experiments), not their own."""
    files = [_per_seed_results(r, "gcpo_no_curriculum") for r in runs]
    return [r for r, f in zip(runs[1:], files[1:]) if files.count(f) > 1]


def _baseline_copy(run: Run, base: Run | None, method: str, affects) -> bool:
    """Whether ``run``'s evaluation of ``method`` is ``base``'s file, as DVC reports it for an
    experiment that did not run that stage although it changed a key (``affects(key)``) the
    stage depends on: not ``run``'s own result."""
    if base is None or run is base or not any(affects(k) for k in run.changed if not _free(k)):
        return False
    return _per_seed_results(run, method) == _per_seed_results(base, method) != "null"


def demonstrator_section(runs: Sequence[Run]) -> list[str]:
    """GCPO against the demonstrator it learnt from, per run on the F-16 that evaluated both
    (``evaluate_demonstrator``) and changed at most the demonstrator, the demonstration level and
    GCPO's PPO settings (and its curriculum's on another demonstrator's route: :data:`TRAINED_PREFIXES`,
    named in the row): NMR success and mean length of
    successes of the PID, BC and GCPO (per seed), and whether GCPO out-flies the PID on every seed
    (:data:`OUT_FLY_LENGTH`); a run's GCPO w/o curriculum (uniform goals) is a row of its own. A run
    that did not fly its PID itself (an experiment that ran only GCPO's stages) reads the flight of
    another run on the same :data:`DEMONSTRATOR_EVAL_PARAMS` (the PID cell marked †, a note names
    both runs)."""
    rows, used = [], []
    base = runs[0] if runs else None
    affected_by = {DEMONSTRATOR: lambda k: k == "collect_demos.demonstrator",
                   "bc": lambda k: k in DEMONSTRATOR_KEYS, "gcpo": lambda k: True}  # fmt: skip
    copied = _shared_uniform(runs)
    flown = [(r, _demonstrator_params(r)) for r in runs
             if not _baseline_copy(r, base, DEMONSTRATOR, affected_by[DEMONSTRATOR])
             and seed_stat(r, DEMONSTRATOR) is not None and _mean_length(r, DEMONSTRATOR)]  # fmt: skip
    own_pid = {r.name for r, _ in flown}
    donors: list[tuple[Run, Run]] = []
    for r in runs:
        # a change to the curriculum only on another demonstrator's route (the curriculum's ablations
        # on this run's demonstrations are the curriculum section's)
        prefixes = TRAINED_PREFIXES if "collect_demos.demonstrator" in r.changed else (PPO_PREFIX,)
        allowed = (k in DEMONSTRATOR_KEYS or k.startswith(prefixes) or _free(k) for k in r.changed)
        if r.params.get("env.task", "vvc") != "vvc" or not all(allowed):
            continue
        methods = (DEMONSTRATOR, "bc")
        pid_run = r if r.name in own_pid else _demonstrator_donor(r, flown)
        if pid_run is None:
            continue
        stats = {DEMONSTRATOR: seed_stat(pid_run, DEMONSTRATOR),
                 "bc": None if _baseline_copy(r, base, "bc", affected_by["bc"]) else seed_stat(r, "bc")}  # fmt: skip
        lengths = {DEMONSTRATOR: _mean_length(pid_run, DEMONSTRATOR),
                   "bc": _mean_length(r, "bc") if stats["bc"] is not None else []}  # fmt: skip
        budget = r.params.get(f"{PPO_PREFIX}total_steps")
        trained = [_steps_label(int(budget)) if isinstance(budget, (int, float)) else "?"] + [
            f"{k.split('.')[-1]} {r.changed[k]}" for k in sorted(r.changed)
            if k.startswith(TRAINED_PREFIXES) and k != f"{PPO_PREFIX}total_steps"]  # fmt: skip
        for variant, label in (("gcpo", []), ("gcpo_no_curriculum", ["uniform goals (w/o curriculum)"])):
            stat = seed_stat(r, variant)
            if stat is None or _baseline_copy(r, base, variant, affected_by["gcpo"]):
                continue
            if variant != "gcpo" and r in copied:
                continue
            if r not in used:
                used.append(r)
            length = _mean_length(r, variant)
            if pid_run is not r and (r, pid_run) not in donors:
                donors.append((r, pid_run))
            mark = "" if pid_run is r else " †"
            cells = [*("not run" if stats[m] is None else f"{stats[m][0]:.2f} ± {stats[m][1]:.2f} / "
                       + (f"{mean_std(lengths[m])[0]:.1f}" if lengths[m] else "–")
                       + (mark if m == DEMONSTRATOR else "") for m in methods),
                     f"{stat[0]:.2f} ± {stat[1]:.2f} / " + (f"{mean_std(length)[0]:.1f}" if length else "–")]  # fmt: skip
            pairs = _success_and_length(r, variant)
            seeds = ", ".join(f"{v:.1f} / " + ("–" if n is None else f"{n:.1f}") for v, n in pairs)
            ratio = [None if n is None else n / lengths[DEMONSTRATOR][0] for _, n in pairs]
            out = bool(pairs) and all(v >= stats[DEMONSTRATOR][0] for v, _ in pairs) and all(
                x is not None and x <= OUT_FLY_LENGTH for x in ratio)
            line = (f"| {r.params.get('collect_demos.demonstrator')} | D_E^{r.params.get('pretrain_bc.demos')} | "
                    + f"{', '.join(trained + label)} | " + " | ".join(cells) + f" | {seeds} | "
                    + f"{', '.join('–' if x is None else f'{x:.2f}' for x in ratio)} | " + ("yes" if out else "no") + " |")
            if line not in rows:  # two runs on the same params (one of them trained another arm too)
                rows.append(line)
    return [
        "## GCPO against the demonstrator it learnt from",
        "",
        "NMR success % / mean length of successes (steps) on the evaluation goals: the PID that flew D_E^0 "
        "(`collect_demos.demonstrator`, flown once by `evaluate_demonstrator`), BC and GCPO (mean ± std over seeds). "
        f"GCPO out-flies its demonstrator when every seed succeeds at least as often and its successes take at most "
        f"{OUT_FLY_LENGTH} of the PID's mean length. Runs: this one, and experiments that changed only the "
        "demonstrator, the demonstration level (`pretrain_bc.demos`) and GCPO's PPO settings (`train_gcpo.ppo`: "
        "its budget and the settings a row names beside it), and its curriculum's (`train_gcpo.curriculum`) on "
        "another demonstrator's route (on this run's, the curriculum's arms are in the self-curriculum section); "
        "GCPO w/o curriculum (uniform behavioural goals) is a "
        "row of its own where a run evaluated it.",
        "",
        "| PID | BC on | GCPO trained | PID | BC | GCPO | GCPO per seed | GCPO length / PID's | out-flies the PID |",
        "|---|---|---|---|---|---|---|---|---|",
        *(rows or ["| – | – | – | not run | not run | not run | – | – | – |"]),
        "",
        _used(used),
        *([] if not donors else [
            "",
            "† The PID flown by another run with the same demonstrator, evaluation goals and env "
            "(`evaluate_demonstrator`'s params): "
            + "; ".join(f"`{r.name}`'s by `{d.name}`" for r, d in donors) + "."]),
    ]


def _only_curriculum_differs(run: Run, base: Run) -> bool:
    """Whether ``run`` ran with ``base``'s params but for ``train_gcpo.curriculum`` and
    :data:`FREE_KEYS` (a key only one of them has differs)."""
    for k in set(run.params) | set(base.params):
        if k.startswith(CURRICULUM_PREFIX) or _free(k):
            continue
        if k not in run.params or k not in base.params or not _same(run.params[k], base.params[k]):
            return False
    return True


def _arm_label(run: Run) -> str:
    """The behavioural goals of ``run``'s GCPO, from its curriculum params."""
    p = run.params
    sampler = str(p.get(f"{CURRICULUM_PREFIX}sampler", "mega"))
    if sampler == "none":
        return "uniform (sampler none)"
    if sampler == "expert":  # uniform over D^0's achieved goals: no mixture, N and κ unused
        return "expert (the goals D^0's demonstrator achieved)"
    label = SAMPLER_LABELS.get(sampler, sampler)
    if sampler == "mega":
        label += f", candidates from the {p.get(f'{CURRICULUM_PREFIX}candidates', 'mixture')}"
    return f"{label}, N {p.get(f'{CURRICULUM_PREFIX}n_eval_goals')}, κ {p.get(f'{CURRICULUM_PREFIX}kappa')}"


def _against(ci: tuple[float, float] | None, mean: float, ref_ci: tuple[float, float] | None, ref: float) -> str:
    """An arm against the reference arm: ranked only when the 95 % intervals separate."""
    if ci is None or ref_ci is None:
        return "not ranked (no interval)"
    if intervals_overlap(ci, ref_ci):
        return f"not ranked ({mean - ref:+.2f} points; the intervals overlap)"
    return f"{'above' if mean > ref else 'below'} ({mean - ref:+.2f} points; the intervals separate)"


def curriculum_section(runs: Sequence[Run]) -> list[str]:
    """GCPO's NMR success per source of behavioural goals: the first run's GCPO and GCPO w/o
    curriculum (uniform goals), and every other run on the F-16 that differs from the first only in
    ``train_gcpo.curriculum`` (and :data:`FREE_KEYS`); each arm against uniform goals, ranked only
    when the 95 % intervals separate. Then every other run on the F-16 that evaluated both GCPO and
    GCPO w/o curriculum (another demonstration set, budget, ...): its pair, its GCPO ranked against
    its own uniform goals. A run that evaluated only GCPO w/o curriculum is paired with a GCPO run on
    the same params, or else with one on the same params but :data:`BUDGET_KEYS`, at each budget
    both evaluated (checkpoints and final policies, :func:`_points`). Every pair of the last two
    kinds is shown again at each checkpoint both of its runs kept (``train_gcpo.checkpoints``)."""
    head = ["## Self-curriculum arms", "",
            "GCPO's NMR success % on the evaluation goals per source of behavioural goals (mean ± std over seeds "
            "[95 % interval]): this run's GCPO and GCPO w/o curriculum (uniform goals on the desired space), and "
            "the experiments that differ from this run only in `train_gcpo.curriculum` (the sampler, MEGA's "
            "candidates, N, κ, the mixture). Each arm is ranked against uniform goals only when the two "
            "intervals separate. Below them, the experiments that trained GCPO w/o curriculum too on other "
            "params (named by what they changed), each GCPO against its own run's uniform goals; a run that trained "
            "only the uniform arm is paired with a GCPO run on the same params, or on the same params but the budget "
            "at every budget both evaluated (a checkpoint of the longer run is the policy a run of that budget ends "
            "with). Then every other source of goals against the uniform goals of a run on its params but "
            "`train_gcpo.curriculum`. A pair whose runs both kept checkpoints is shown again at each of them (the "
            "curriculum can pay before the arms meet at the end). With this many arms, a pair of intervals that separates on two seeds can "
            "be chance (at 95 % each, about one comparison in twenty): repeat it on other seeds "
            "(`-S 'seeds=[2,3]'`; the report pools the runs) before reading it as a ranking.", "",
            "| behavioural goals | run | GCPO NMR % | per seed | against uniform goals |", "|---|---|---|---|---|"]
    base = runs[0] if runs and runs[0].params.get("env.task", "vvc") == "vvc" else None
    ref = seed_stat(base, "gcpo_no_curriculum") if base is not None else None
    if base is None or ref is None:
        return [*head, "| – | – | not run | – | – |", "", _used([])]
    ref_ci = success_ci(base, "gcpo_no_curriculum")

    def row(label: str, run: Run, method: str, verdict: str) -> str:
        per_seed = " / ".join(f"{100.0 * v:.1f}" for v, _ in _per_seed(run, method, "success_rate_nmr"))
        return f"| {label} | `{run.name}` | {_ours(run, method)} | {per_seed} | {verdict} |"

    lines, used = [row("uniform (GCPO w/o curriculum)", base, "gcpo_no_curriculum", "–")], [base]
    for r in runs:
        stat = seed_stat(r, "gcpo")
        if stat is None or (r is not base and not _only_curriculum_differs(r, base)):
            continue
        used.append(r)
        lines.append(row(_arm_label(r), r, "gcpo", _against(success_ci(r, "gcpo"), stat[0], ref_ci, ref[0])))
    copied = _shared_uniform(runs)

    def point_row(label: str, run: Run, pt: BudgetPoint, verdict: str) -> str:
        _, cell, per_seed = _point_cells(pt)
        return f"| {label} | `{run.name}` | {cell} | {per_seed} | {verdict} |"

    def own_gcpo(r: Run) -> bool:
        return seed_stat(r, "gcpo") is not None and not _baseline_copy(r, base, "gcpo", lambda k: True)

    def budget_rows(arm: Run, arm_points: Sequence[BudgetPoint], uniform: Run, uniform_points: Sequence[BudgetPoint],
                    label: str, ulabel: str, at: str, skip: set = frozenset()) -> list[str]:  # fmt: skip
        """A pair at every budget both lists of points hold (but ``skip``): the uniform arm's row, then
        the other arm's, ranked against it; ``at`` names the budget (``{}`` for its steps)."""
        g_at, u_at = {pt.steps: pt for pt in arm_points}, {pt.steps: pt for pt in uniform_points}
        out = []
        for steps in sorted(set(g_at) & set(u_at) - skip):
            g, u, where = g_at[steps], u_at[steps], at.format(_steps_label(steps))
            out.append(point_row(f"{ulabel}, {where}", uniform, u, "–"))
            out.append(point_row(f"{label}, {where}", arm, g,
                                 _against(_budget_ci(g), _point_cells(g)[0], _budget_ci(u), _point_cells(u)[0])))
        return out

    def checkpoint_rows(arm: Run, uniform: Run, label: str, ulabel: str) -> list[str]:
        """The pair again at every checkpoint both runs evaluated (not their final budget, shown
        already): where the curriculum pays before the arms meet at the end."""
        final = {arm.params.get("train_gcpo.ppo.total_steps"), uniform.params.get("train_gcpo.ppo.total_steps")}
        return budget_rows(arm, budget_curve(arm, "gcpo"), uniform, budget_curve(uniform, "gcpo_no_curriculum"),
                           label, ulabel, "at the {} checkpoint", final)

    for r in runs:  # pairs within other runs; GCPO from r, or from a run on the same params
        own = seed_stat(r, "gcpo_no_curriculum")
        if r in used or own is None or r.params.get("env.task", "vvc") != "vvc":
            continue
        if r in copied:
            continue
        mega = r if own_gcpo(r) else next((q for q in runs if q is not base and q is not r and own_gcpo(q)
                                           and _same_params(q, r)), None)  # fmt: skip
        if mega is None:  # a GCPO run on the same params but its budget: the budgets both evaluated
            longer = next((q for q in runs if q is not base and q is not r and own_gcpo(q)
                           and _same_but_budget(q, r)), None)  # fmt: skip
            if longer is None:
                continue
            pair = budget_rows(longer, _points(longer, "gcpo"), r, _points(r, "gcpo_no_curriculum"),
                               f"{_arm_label(longer)}; {_changed(longer, BUDGET_KEYS)}",
                               f"uniform (GCPO w/o curriculum); {_changed(r, BUDGET_KEYS)}", "at {} steps")
            if not pair:
                continue
            used.extend(x for x in (r, longer) if x not in used)
            lines.extend(pair)
            continue
        used.extend(x for x in (r, mega) if x not in used)
        changed = _changed(r)
        stat = seed_stat(mega, "gcpo")
        lines.append(row(f"uniform (GCPO w/o curriculum); {changed}", r, "gcpo_no_curriculum", "–"))
        lines.append(row(f"{_arm_label(mega)}; {changed}", mega, "gcpo",
                         _against(success_ci(mega, "gcpo"), stat[0], success_ci(r, "gcpo_no_curriculum"), own[0])))
        lines.extend(checkpoint_rows(mega, r, f"{_arm_label(mega)}; {changed}", f"uniform (GCPO w/o curriculum); {changed}"))

    def own_uniform(q: Run) -> bool:
        return (seed_stat(q, "gcpo_no_curriculum") is not None and q not in copied
                and not _baseline_copy(q, base, "gcpo_no_curriculum", lambda k: True))  # fmt: skip

    for r in runs:  # another source of goals, against the uniform goals of a run on its params but the curriculum
        if r in used or r is base or not own_gcpo(r) or r.params.get("env.task", "vvc") != "vvc":
            continue
        if any(_success_and_length(u, "gcpo") == _success_and_length(r, "gcpo") for u in used):
            continue  # the same results shown already (another record of the same training)
        q = next((q for q in runs if q is not r and own_uniform(q) and _same_but_curriculum(q, r)), None)
        if q is None:
            continue
        ref, changed = seed_stat(q, "gcpo_no_curriculum"), _changed(q)
        if q not in used:
            used.append(q)
            lines.append(row(f"uniform (GCPO w/o curriculum); {changed}", q, "gcpo_no_curriculum", "–"))
        used.append(r)
        stat = seed_stat(r, "gcpo")
        lines.append(row(f"{_arm_label(r)}; {changed} (against `{q.name}`'s uniform goals)", r, "gcpo",
                         _against(success_ci(r, "gcpo"), stat[0], success_ci(q, "gcpo_no_curriculum"), ref[0])))
        lines.extend(checkpoint_rows(r, q, f"{_arm_label(r)}; {changed} (against `{q.name}`'s uniform goals)",
                                     f"uniform (GCPO w/o curriculum); {changed}"))
    return [*head, *lines, "", _used(used)]


def _same_but_curriculum(a: Run, b: Run) -> bool:
    """Whether two runs ran with the same params but ``train_gcpo.curriculum`` (and :data:`FREE_KEYS`)."""
    keys = [k for k in set(a.params) | set(b.params) if k.startswith(CURRICULUM_PREFIX)]
    return _same_params(a, b, but=keys)


COURSE_LEVELS = (0.5, 0.8)
"""the online success levels whose first crossing :func:`course_section` times"""
COURSE_WINDOW = 3
"""online evaluations averaged before a level counts as crossed (each of N goals: 3 N together)"""


@dataclass
class CourseArm:
    """One source of behavioural goals in one recipe (:func:`course_arms`): its label, the runs
    it draws on and, per seed, the training curve's ``(timesteps, online success, difficulty)``."""

    recipe: str
    label: str
    runs: list[Run]
    seeds: dict[int, tuple[list[int], list[float], list[float]]]


def _by_seed(curve: Mapping[str, Sequence[Any]]) -> dict[int, tuple[list[int], list[float], list[float]]]:
    out: dict[int, tuple[list[int], list[float], list[float]]] = {}
    for seed, t, ok, diff in zip(curve["seed"], curve["timesteps"], curve["success"], curve["difficulty"]):
        ts, oks, diffs = out.setdefault(int(seed), ([], [], []))
        ts.append(int(t))
        oks.append(float(ok))
        diffs.append(float(diff))
    return out


def _own_curve(run: Run, variant: str, base: Run, counts: Mapping[str, int]) -> Mapping[str, Any] | None:
    """``run``'s training curve of ``variant`` when it is its own: the first run's always; another
    run's when its evaluation of the variant is not a copy of the first run's (:func:`_baseline_copy`)
    and no other run has the same curve (``counts``: how many runs have each curve, by its JSON;
    DVC hands an experiment the files of the commit it ran from for every stage it did not run)."""
    curve = run.curves.get(variant)
    if curve is None or run is base:
        return curve
    if _baseline_copy(run, base, variant, lambda k: True) or counts[_dumps(curve)] > 1:
        return None
    return curve


def _in_recipe(key: str) -> bool:
    """Whether ``key`` makes a recipe: not the behavioural goals, the seeds, the checkpoints or :data:`FREE_KEYS`."""
    return not _free(key) and key not in (SEEDS_KEY, "train_gcpo.checkpoints") and not key.startswith(CURRICULUM_PREFIX)


def _recipe(run: Run) -> str:
    """What a run changed of its recipe (:func:`_in_recipe`)."""
    return ", ".join(f"{k} {run.changed[k]}" for k in sorted(filter(_in_recipe, run.changed))) or "this run's params"


def _recipe_key(run: Run) -> str:
    return _dumps({k: v for k, v in run.params.items() if _in_recipe(k)})


def course_arms(runs: Sequence[Run]) -> list[list[CourseArm]]:
    """The runs' own training curves (:func:`_own_curve`) on the F-16, grouped by recipe (the
    params but the behavioural goals, the seeds, the checkpoints and :data:`FREE_KEYS`) and, in a
    recipe, by source of behavioural goals (GCPO's curriculum, :func:`_arm_label`, or uniform goals:
    GCPO w/o curriculum, with its N); each seed once (its first run's). Only the recipes that
    trained two sources or more, in the runs' order."""
    base = runs[0] if runs else None
    variants = ("gcpo", "gcpo_no_curriculum")
    counts = {v: Counter(_dumps(q.curves[v]) for q in runs if v in q.curves) for v in variants}
    recipes: dict[str, dict[str, CourseArm]] = {}
    for r in runs:
        if base is None or r.params.get("env.task", "vvc") != "vvc":
            continue
        for variant in variants:
            curve = _own_curve(r, variant, base, counts[variant])
            if curve is None:
                continue
            label = (_arm_label(r) if variant == "gcpo" else
                     f"uniform (GCPO w/o curriculum), N {r.params.get(f'{CURRICULUM_PREFIX}n_eval_goals')}")  # fmt: skip
            arms = recipes.setdefault(_recipe_key(r), {})
            arm = arms.setdefault(label, CourseArm(recipe=_recipe(r), label=label, runs=[], seeds={}))
            added = False
            for seed, series in _by_seed(curve).items():
                if seed not in arm.seeds:
                    arm.seeds[seed] = series
                    added = True
            if added and r not in arm.runs:
                arm.runs.append(r)
    return [list(arms.values()) for arms in recipes.values() if len(arms) > 1]


def running_means(values: Sequence[float], window: int = COURSE_WINDOW) -> list[float]:
    """Per evaluation, the mean of it and the ``window - 1`` before it (fewer at the start)."""
    return [sum(values[max(0, i - window + 1) : i + 1]) / (i + 1 - max(0, i - window + 1)) for i in range(len(values))]


def steps_to_level(timesteps: Sequence[int], success: Sequence[float], level: float,
                   window: int = COURSE_WINDOW) -> int | None:  # fmt: skip
    """The first online evaluation's steps at which the mean of it and the ``window - 1`` before it
    reaches ``level``; None if none does."""
    means = running_means(success, window)
    return next((int(timesteps[i]) for i in range(window - 1, len(means)) if means[i] >= level - 1e-12), None)


def _level_cell(arm: CourseArm, level: float) -> str:
    hits = [steps_to_level(t, ok, level) for t, ok, _ in arm.seeds.values()]
    reached = [h for h in hits if h is not None]
    if not reached:
        return f"not reached (0/{len(hits)})"
    return f"{sum(reached) / len(reached) / 1e6:.2f}M ({len(reached)}/{len(hits)})"


def _halves(arm: CourseArm) -> str:
    """The behavioural goals' mean difficulty over the first and the second half of training."""
    first, second = [], []
    for t, _, diff in arm.seeds.values():
        mid = t[-1] / 2
        first += [d for ti, d in zip(t, diff) if ti <= mid]
        second += [d for ti, d in zip(t, diff) if ti > mid]
    return " / ".join(f"{sum(x) / len(x):.4f}" if x else "–" for x in (first, second))


def _last(arm: CourseArm) -> str:
    ends = [running_means(ok)[-1] for _, ok, _ in arm.seeds.values() if ok]
    return f"{100.0 * sum(ends) / len(ends):.1f}" if ends else "–"


def course_section(runs: Sequence[Run]) -> list[str]:
    """What the curriculum changes over training: per recipe that trained two sources of
    behavioural goals or more (:func:`course_arms`), each source's online success over training
    (the steps at which the mean of :data:`COURSE_WINDOW` consecutive online evaluations first
    reaches each of :data:`COURSE_LEVELS`, averaged over the seeds that reach it; the last such mean)
    and the difficulty of its behavioural goals (eq. 7, over the first and the second half of
    training)."""
    levels = " | ".join(f"steps to {100 * lv:.0f} % online" for lv in COURSE_LEVELS)
    head = ["## What the curriculum changes over training", "",
            "From the training curves (the online evaluations of N goals every `eval_freq` steps, "
            "`plots/train_gcpo/<variant>/curve.csv`) of every recipe that trained GCPO with two sources of "
            "behavioural goals or more (the experiments keep theirs, `python -m gcpo.experiments collect`): the "
            f"steps at which the mean of {COURSE_WINDOW} consecutive online evaluations first reaches a success "
            "level (mean over the seeds that reach it; how many do), that mean at the end of training, and the "
            "difficulty of the behavioural goals drawn after each evaluation (the paper's eq. 7: per goal, the "
            "product over its axes of 0.1 + 0.9 × its distance from the start over the axis' range; the mean "
            "over the goals), over the first and the second half of training; uniform goals' the same way.", "",
            f"| recipe | behavioural goals | seeds | {levels} | last online % | goal difficulty (1st / 2nd half) |",
            "|---|---|---|" + "---|" * len(COURSE_LEVELS) + "---|---|"]
    groups = course_arms(runs)
    if not groups:
        return [*head, "| – | – | – | " + "– | " * len(COURSE_LEVELS) + "– | – |", "", _used([])]
    lines, used = [], []
    for arms in groups:
        for arm in arms:
            cells = " | ".join(_level_cell(arm, lv) for lv in COURSE_LEVELS)
            seeds = ", ".join(str(s) for s in sorted(arm.seeds))
            lines.append(f"| {arm.recipe} | {arm.label} | {seeds} | {cells} | {_last(arm)} | {_halves(arm)} |")
            used.extend(r for r in arm.runs if r not in used)
    return [*head, *lines, "", _used(used)]


def _same_params(a: Run, b: Run, but: Sequence[str] = ()) -> bool:
    """Whether two runs ran with the same params but for :data:`FREE_KEYS` (and ``but``)."""
    return all(_free(k) or k in but or (k in a.params and k in b.params and _same(a.params[k], b.params[k]))
               for k in set(a.params) | set(b.params))  # fmt: skip


BUDGET_KEYS = ("train_gcpo.ppo.total_steps", "train_gcpo.checkpoints")
"""the keys of a training's budget: a run and a longer one that kept a checkpoint at its budget
trained the same policy up to there"""


def _same_but_budget(a: Run, b: Run) -> bool:
    return _same_params(a, b, but=BUDGET_KEYS)


def _changed(run: Run, but: Sequence[str] = ()) -> str:
    """What ``run`` changed (but :data:`FREE_KEYS` and ``but``), as ``key value, ...``."""
    return ", ".join(f"{k} {v}" for k, v in sorted(run.changed.items()) if not _free(k) and k not in but) or "no change"


def _points(run: Run, method: str) -> list["BudgetPoint"]:
    """``run``'s evaluations of ``method`` per budget: its checkpoints and final policy
    (:func:`budget_curve`), or only the final policy where it kept no checkpoints."""
    curve = budget_curve(run, method)
    total = run.params.get("train_gcpo.ppo.total_steps")
    if curve or not isinstance(total, int):
        return curve
    m = run.metrics.get(f"metrics/evaluate/{method}.json")
    rows = [r for r in (m.get("per_seed") or {}).values() if isinstance(r, Mapping)] if isinstance(m, Mapping) else []
    return [_budget_point(total, rows, rows)] if rows else []


BUDGET_TARGETS: tuple[tuple[int, float], ...] = ((4_000_000, 85.0), (10_000_000, 95.0))
"""the sample-efficiency targets the budget section checks: (budget [steps], NMR success % that
every seed must reach at that budget or a smaller one)"""


@dataclass
class BudgetPoint:
    """GCPO's evaluation at one budget of one run: per seed (in the run's order), the NMR success
    rate (a fraction), its number of evaluation goals and the mean length of successes."""

    steps: int
    success: list[float]
    n_goals: list[int | None]
    length: list[float | None]


def budget_curve(run: Run, method: str = "gcpo") -> list[BudgetPoint]:
    """The budget curve of ``run``'s ``method``: a point per checkpoint its evaluation measured
    (``budget`` in each seed's metrics, ``train_gcpo.checkpoints``), then its final policy at
    ``train_gcpo.ppo.total_steps``; empty when the run kept no checkpoints."""
    m = run.metrics.get(f"metrics/evaluate/{method}.json")
    per_seed = m.get("per_seed") if isinstance(m, Mapping) else None
    if not isinstance(per_seed, Mapping) or not per_seed:
        return []
    seeds = [r for r in per_seed.values() if isinstance(r, Mapping)]
    budgets = [r.get("budget") for r in seeds]
    if not all(isinstance(b, Mapping) and b for b in budgets):
        return []
    keys = sorted((k for k in budgets[0] if str(k).isdigit()), key=int)

    curve = [_budget_point(int(k), [b.get(k, {}) for b in budgets], seeds) for k in keys]
    total = run.params.get("train_gcpo.ppo.total_steps")
    if isinstance(total, int):
        curve.append(_budget_point(total, seeds, seeds))
    return curve


def _budget_point(steps: int, rows: Sequence[Mapping[str, Any]], seeds: Sequence[Mapping[str, Any]]) -> BudgetPoint:
    """The point at ``steps`` from each seed's evaluation there (``rows``); the goal counts come
    from the seeds' own metrics (``seeds``), which a checkpoint's entry does not repeat."""
    return BudgetPoint(
        steps=steps, success=[float(r.get("success_rate_nmr", float("nan"))) for r in rows],
        n_goals=[int(r["n_goals"]) if isinstance(r.get("n_goals"), (int, float)) else None for r in seeds],
        length=[float(r["mean_length"]) if isinstance(r.get("mean_length"), (int, float)) else None for r in rows],
    )


def _point_cells(pt: BudgetPoint) -> tuple[float, str, str]:
    """A point's mean NMR success %, its ``mean ± std [lo, hi]`` cell and its per-seed cell."""
    mean, std = mean_std([100.0 * v for v in pt.success])
    return mean, f"{mean:.2f} ± {std:.2f} {fmt_ci(_budget_ci(pt))}", " / ".join(f"{100.0 * v:.1f}" for v in pt.success)


def _budget_ci(pt: BudgetPoint) -> tuple[float, float] | None:
    if any(n is None for n in pt.n_goals) or any(math.isnan(v) for v in pt.success):
        return None
    lo, hi = success_interval(pt.success, [int(n) for n in pt.n_goals if n is not None])
    return 100.0 * lo, 100.0 * hi


def _steps_label(steps: int) -> str:
    return f"{steps / 1e6:g}M"


def budget_curves(runs: Sequence[Run]) -> list[tuple[Run, str, list[BudgetPoint]]]:
    """Every ``(run, method, curve)`` of the budget curve, in ``runs``' order: GCPO's per run
    (:func:`budget_curve`), then GCPO w/o curriculum's where the run evaluated that arm itself (not
    a baseline's copy, :func:`_shared_uniform`); a run without a curve is left out."""
    copied = _shared_uniform(runs)
    out = []
    for r, method in ((r, m) for r in runs for m in ("gcpo", "gcpo_no_curriculum")):
        curve = budget_curve(r, method) if method == "gcpo" or r not in copied else []
        if curve:
            out.append((r, method, curve))
    return out


def budget_label(name: str, method: str) -> str:
    """A budget curve's name: its run's ``name``, with " (w/o curriculum)" for the uniform arm."""
    return name + ("" if method == "gcpo" else " (w/o curriculum)")


def budget_section(runs: Sequence[Run]) -> list[str]:
    """GCPO's NMR success against its training budget, per run that kept checkpoints
    (:func:`budget_curves`: GCPO w/o curriculum too where a run evaluated its checkpoints), with
    :data:`BUDGET_TARGETS` checked on every seed."""
    lines = ["| run | budget | GCPO NMR % | per seed | mean length of successes |", "|---|---|---|---|---|"]
    checks, used = [], []
    for r, method, curve in budget_curves(runs):
        if r not in used:
            used.append(r)
        name = budget_label(f"`{r.name}`", method)
        for pt in curve:
            _, cell, per_seed = _point_cells(pt)
            lines.append(f"| {name} | {_steps_label(pt.steps)} | {cell} | {per_seed} | {mean_std(pt.length)[0]:.1f} |")
        last = max(pt.steps for pt in curve)  # where the run stopped
        for steps, target in BUDGET_TARGETS:
            reached = [pt for pt in curve if pt.steps <= steps]
            best = max((min(100.0 * v for v in pt.success) for pt in reached), default=None)
            if best is None:
                checks.append(f"- {name}: ≥ {target:g} % on every seed by {_steps_label(steps)} steps: not measured "
                              f"(no budget ≤ {_steps_label(steps)})")
            elif best < target and last < steps:  # below the target where it stopped, short of the budget
                checks.append(f"- {name}: ≥ {target:g} % on every seed by {_steps_label(steps)} steps: not measured "
                              f"(the run stopped at {_steps_label(last)}; the weakest seed's best there: {best:.1f} %)")
            else:
                checks.append(f"- {name}: ≥ {target:g} % on every seed by {_steps_label(steps)} steps: "
                              f"{'yes' if best >= target else 'no'} (the weakest seed's best: {best:.1f} %)")
    return [
        "## Budget curve",
        "",
        "GCPO's NMR success % on the evaluation goals against its training budget, from runs that kept "
        "checkpoints (`train_gcpo.checkpoints`; the policy kept at S steps is the policy a run with "
        "`train_gcpo.ppo.total_steps = S` ends with): mean ± std over seeds [95 % interval], then per seed; "
        "GCPO w/o curriculum (uniform behavioural goals) where a run kept its checkpoints too.",
        "",
        *(lines if used else [*lines, "| – | – | not run | – | – |"]),
        "",
        *checks,
        *([""] if checks else []),
        _used(used),
    ]


def ablation_sections(runs: Sequence[Run], labels: Mapping[str, str],
                      paper_table2: Mapping[str, Mapping[int, tuple[float, float]]]) -> list[str]:  # fmt: skip
    """The report's ablation sections, in its order, separated by blank lines."""
    return [*demonstrator_section(runs), "", *budget_section(runs), "", *curriculum_section(runs), "",
            *course_section(runs), "",
            *levels_section(runs, labels, paper_table2), "",
            *table3_section(runs), "",
            *table8_section(runs), "", *framestack_section(runs, labels), "", *table7_section(runs)]
