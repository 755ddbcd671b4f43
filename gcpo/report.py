"""The results report: our figures beside the paper's Table 2, mean +- std over seeds."""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

METHODS: tuple[str, ...] = ("sac_her_mega", "bc", "gcpo_no_pretrain", "gcpo_no_curriculum", "gcpo")
"""methods in the order of the paper's Table 2"""
METHOD_LABELS: dict[str, str] = {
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


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=0))


def fmt(ms: tuple[float, float], digits: int = 2, general: bool = False) -> str:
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
    return out


def ordering_checks(agg: Mapping[tuple[str, int], Mapping[str, tuple[float, float]]], demos: int = 0) -> list[str]:
    """The paper's ordering on NMR success, checked on our numbers, in words."""
    def get(m: str) -> tuple[float, float] | None:
        v = agg.get((m, demos))
        return None if v is None else v["success_rate_nmr"]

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
    if g is not None and gnc is not None:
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


def results_table(agg: Mapping[tuple[str, int], Mapping[str, tuple[float, float]]]) -> str:
    """A markdown table shaped like the paper's Table 2, with the paper's numbers beside ours."""
    demos_sets = sorted({d for (_, d) in agg})
    head = "| demonstrations | method | NMR success % (ours) | NMR success % (paper) | MR success % | I_l (steps) | I_s | seeds |"
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for d in demos_sets:
        for m in METHODS:
            if (m, d) not in agg:
                continue
            a = agg[(m, d)]
            paper = PAPER_TABLE2_NMR.get(m, {}).get(d)
            lines.append(
                f"| D_E^{d} | {METHOD_LABELS[m]} | {fmt(a['success_rate_nmr'])} | {fmt(paper) if paper else '–'} | "
                f"{fmt(a['success_rate_mr'])} | {fmt(a['mean_length'], 1)} | {fmt(a['mean_smoothness'], general=True)} | {int(a['n_seeds'][0])} |"
            )
    return "\n".join(lines)
