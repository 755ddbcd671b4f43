"""The stages' figures and plot data: CSV for ``dvc plots`` (one header row, comma separated),
PNG for people (matplotlib, Agg backend: no display needed). Every file is written atomically
(:func:`gcpo.files.atomic_write`): a killed stage leaves the old file or the new one, never half
of one."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gcpo.files import atomic_write, write_csv


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path, **savefig: Any) -> Path:
    """``fig`` as ``path`` (atomically), then closed; ``savefig``: ``Figure.savefig``'s keywords."""
    path = Path(path)
    # the temporary name keeps the suffix: matplotlib picks the format from it
    atomic_write(path, lambda tmp: fig.savefig(tmp, **savefig), suffix=path.suffix)
    _plt().close(fig)
    return path


def _save_tight(fig, path: Path) -> None:
    _save(fig, path, dpi=110, bbox_inches="tight")


def plot_bc_loss(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """BC train and validation loss per epoch, one line per seed."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for seed in sorted({r["seed"] for r in rows}):
        rs = [r for r in rows if r["seed"] == seed]
        ep = [r["epoch"] for r in rs]
        ax.plot(ep, [r["train_loss"] for r in rs], label=f"train (seed {seed})")
        if any(r.get("val_loss") is not None for r in rs):
            ax.plot(ep, [r.get("val_loss") for r in rs], "--", label=f"validation (seed {seed})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("BC loss (neg. log-likelihood - entropy bonus)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save_tight(fig, path)


GoalAxes = Sequence[tuple[str, str, float, float]]
"""a goal's axes: ``(column, label, low, high)`` per coordinate"""


def _goal_axes(goal_space: "str | GoalAxes") -> list[tuple[str, str, float, float]]:
    """The axes of the F-16's goal space named ``goal_space`` (v, mu, chi), or the given ones (a task's)."""
    if not isinstance(goal_space, str):
        return [tuple(a) for a in goal_space]  # type: ignore[misc]
    from gcpo.envs import get_goal_space

    space = get_goal_space(goal_space)
    names = (("v", "v [m/s]"), ("mu", "mu [deg]"), ("chi", "chi [deg]"))
    return [(c, lab, space.low[j], space.high[j]) for j, (c, lab) in enumerate(names)]


def training_figures(histories: Sequence[Sequence[Mapping[str, Any]]], out: Path, goal_space: "str | GoalAxes",
                     title: str) -> None:
    """``curve.csv`` / ``success.png`` / ``difficulty.png`` and ``goals.csv`` / ``goals.png``;
    ``goal_space``: the F-16's goal space, or a task's goal axes (:func:`gcpo.tasks.goal_axes`)."""
    axes_spec = _goal_axes(goal_space)
    cols = [a[0] for a in axes_spec]
    curve, goals = [], []
    for hist in histories:
        for h in hist:
            curve.append(
                {
                    "seed": h["seed"],
                    "timesteps": h["timesteps"],
                    "eval_success_rate": h.get("eval_success_rate"),
                    "eval_success_rate_mr": h.get("eval_success_rate_mr"),
                    "behaviour_goal_difficulty": h.get("behaviour_goal_difficulty"),
                }
            )
            for g in h.get("behaviour_goals") or []:
                goals.append({"seed": h["seed"], "timesteps": h["timesteps"], **{c: g[j] for j, c in enumerate(cols)}})
    write_csv(out / "curve.csv", curve, ["seed", "timesteps", "eval_success_rate", "eval_success_rate_mr", "behaviour_goal_difficulty"])
    write_csv(out / "goals.csv", goals, ["seed", "timesteps", *cols])
    plt = _plt()
    for key, fname, ylabel in (
        ("eval_success_rate", "success.png", "online evaluation success rate"),
        ("behaviour_goal_difficulty", "difficulty.png", "mean difficulty of behavioural goals (eq. 7)"),
    ):
        fig, ax = plt.subplots(figsize=(6, 4))
        for seed in sorted({r["seed"] for r in curve}):
            rs = [r for r in curve if r["seed"] == seed and r[key] is not None]
            ax.plot([r["timesteps"] for r in rs], [r[key] for r in rs], marker=".", label=f"seed {seed}")
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        _save_tight(fig, out / fname)
    # the sampled behavioural goals over training (paper fig. 3c): one histogram per stage of training
    if goals:
        g = np.array([[r["timesteps"], *(r[c] for c in cols)] for r in goals], dtype=float)
        t = g[:, 0]
        edges = np.quantile(t, [0, 1 / 3, 2 / 3, 1])
        fig, axes = plt.subplots(1, len(cols), figsize=(13 if len(cols) == 3 else 9, 3.6))
        for j, ax in enumerate(axes):
            _, label, lo, hi = axes_spec[j]
            for k, lab in enumerate(("early", "middle", "late")):
                sel = (t >= edges[k]) & ((t <= edges[k + 1]) if k == 2 else (t < edges[k + 1]))
                if sel.any():
                    ax.hist(g[sel, j + 1], bins=20, range=(lo, hi), histtype="step", label=lab, density=True)
            ax.set_xlabel(label)
        axes[0].set_ylabel("density of behavioural goals")
        axes[-1].legend(fontsize=8)
        fig.suptitle(f"{title}: behavioural goals over training")
        _save_tight(fig, out / "goals.png")


def plot_achieved_goals(results: Sequence[Mapping[str, Any]], path: Path, goal_space: "str | GoalAxes",
                        title: str) -> None:
    """Histogram of achieved goals of successful evaluation episodes (paper fig. 3b), all seeds;
    ``goal_space`` as in :func:`training_figures`."""
    axes_spec = _goal_axes(goal_space)
    d = len(axes_spec)
    plt = _plt()
    fig, axes = plt.subplots(1, d, figsize=(13 if d == 3 else 9, 3.6))
    goals = np.concatenate([np.asarray(r["goals"]) for r in results[:1]])
    for j, ax in enumerate(axes):
        _, label, lo, hi = axes_spec[j]
        ax.hist(goals[:, j], bins=20, range=(lo, hi), histtype="step", color="grey", label="desired (all)")
        for r in results:
            a = np.asarray(r["achieved"]).reshape(-1, d)
            ax.hist(a[:, j], bins=20, range=(lo, hi), alpha=0.5, label=f"achieved, seed {r['metrics']['seed']}")
        ax.set_xlabel(label)
    axes[0].set_ylabel("goals")
    axes[-1].legend(fontsize=8)
    fig.suptitle(f"{title}: achieved goals of successful evaluation episodes")
    _save_tight(fig, path)


def plot_refinement(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Coverage and mean length of D^0..D^K over the refinement iterations."""
    plt = _plt()
    fig, ax1 = plt.subplots(figsize=(6, 4))
    it = [r["iteration"] for r in rows]
    ax1.plot(it, [r["coverage_pct"] for r in rows], "o-", color="tab:blue")
    ax1.set_xlabel("refinement iteration k (D^k)")
    ax1.set_ylabel("goals covered [% of grid]", color="tab:blue")
    ax2 = ax1.twinx()
    ax2.plot(it, [r["length_mean"] for r in rows], "s--", color="tab:red")
    ax2.set_ylabel("mean demonstration length [steps]", color="tab:red")
    ax1.set_xticks(it)
    ax1.grid(alpha=0.3)
    _save_tight(fig, path)


# ------------------------------------------------------------------ demonstration sets
def length_histogram(lengths: Sequence[int] | np.ndarray, bin_width: int = 20, max_length: int | None = None):
    """Counts of trajectory lengths in bins ``[k w, (k+1) w)``; returns ``(bin_starts, counts)``."""
    if bin_width < 1:
        raise ValueError(f"bin_width={bin_width} must be >= 1")
    x = np.asarray(lengths, dtype=np.int64).reshape(-1)
    top = int(max_length if max_length is not None else (x.max() if x.size else 0))
    n_bins = top // bin_width + 1
    counts = np.bincount(np.clip(x // bin_width, 0, n_bins - 1), minlength=n_bins) if x.size else np.zeros(n_bins)
    return np.arange(n_bins, dtype=np.int64) * bin_width, counts.astype(np.int64)


def write_length_csv(
    path: str | Path, lengths: Sequence[int] | np.ndarray, bin_width: int = 20, max_length: int | None = None
) -> Path:
    """``length,count`` rows of :func:`length_histogram` (``length`` = a bin's first step count)."""
    path = Path(path)
    starts, counts = length_histogram(lengths, bin_width, max_length)
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(["length", "count"])
    for s, c in zip(starts, counts):
        w.writerow([int(s), int(c)])
    text = buf.getvalue()
    atomic_write(path, lambda tmp: tmp.write_bytes(text.encode()))
    return path


def plot_length_histogram(
    path: str | Path, lengths: Sequence[int] | np.ndarray, *, bin_width: int = 20, title: str = "demonstration lengths"
) -> Path:
    """A histogram of trajectory lengths with the mean and std in the title."""
    plt = _plt()
    x = np.asarray(lengths, dtype=np.int64)
    starts, counts = length_histogram(x, bin_width)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.bar(starts, counts, width=bin_width, align="edge", color="#265285", edgecolor="white", linewidth=0.5)
    ax.set_xlabel("trajectory length [steps]")
    ax.set_ylabel("trajectories")
    stats = f"n={x.size}, {x.mean():.1f} ± {x.std():.1f} steps" if x.size else "n=0"
    ax.set_title(f"{title} ({stats})", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def _index_ticks(set_ticks, set_labels, values: np.ndarray, most: int = 5) -> None:
    """Label cell indices with (at most ``most``) axis values."""
    step = max(1, int(np.ceil(len(values) / most)))
    idx = np.arange(0, len(values), step)
    set_ticks(idx)
    set_labels([f"{values[i]:g}" for i in idx])


def plot_coverage(
    path: str | Path,
    goals: np.ndarray,
    success: np.ndarray,
    *,
    title: str = "demonstration coverage",
    ncols: int = 7,
) -> Path:
    """Success over (mu, chi), one small heatmap per airspeed band.

    ``goals (G, 3)`` (v, mu, chi) and ``success (G,)``; the cells are the distinct values of
    each axis among the goals (a grid), a cell's colour the fraction of its goals that
    succeeded (grey: not tried).
    """
    plt = _plt()
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    success = np.asarray(success, dtype=bool).reshape(-1)
    r = np.round(goals, 6)
    vs, mus, chis = (np.unique(r[:, k]) for k in range(3))
    n = max(len(vs), 1)
    ncols = max(1, min(ncols, n))
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.0 * ncols + 0.8, 1.9 * nrows + 0.6), dpi=110, squeeze=False)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#d0d0d0")
    im = None
    mi = {m: j for j, m in enumerate(mus)}
    ci = {c: j for j, c in enumerate(chis)}
    for k, v in enumerate(vs):
        ax = axes[k // ncols][k % ncols]
        tot = np.zeros((len(mus), len(chis)))
        hit = np.zeros_like(tot)
        sel = r[:, 0] == v
        for (_, m, c), s in zip(r[sel], success[sel]):
            tot[mi[m], ci[c]] += 1
            hit[mi[m], ci[c]] += s
        frac = np.ma.masked_where(tot == 0, hit / np.maximum(tot, 1))
        im = ax.imshow(frac, origin="lower", aspect="auto", cmap=cmap, vmin=0.0, vmax=1.0, interpolation="nearest")
        _index_ticks(ax.set_xticks, ax.set_xticklabels, chis)
        _index_ticks(ax.set_yticks, ax.set_yticklabels, mus)
        ax.set_title(f"v = {v:g} m/s ({int(hit.sum())}/{int(tot.sum())})", fontsize=7)
        ax.tick_params(labelsize=6)
        if k % ncols == 0:
            ax.set_ylabel("mu [deg]", fontsize=7)
        if k // ncols == nrows - 1:
            ax.set_xlabel("chi [deg]", fontsize=7)
    for k in range(n, nrows * ncols):
        axes[k // ncols][k % ncols].axis("off")
    total = f"{int(success.sum())}/{success.size} goals, {100.0 * success.mean():.1f} %" if success.size else "no goals"
    fig.suptitle(f"{title}: {total}", fontsize=9)
    fig.tight_layout()
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="success")
    return _save(fig, path)


def plot_goal_success(path: str | Path, goals: np.ndarray, success: np.ndarray, axes: GoalAxes, *,
                      title: str = "demonstration coverage") -> Path:
    """A task's tried goals on its first two axes (a scatter per pair of axes for a 3-D goal),
    each a dot coloured by success (the coverage figure of a task of :mod:`gcpo.tasks`)."""
    plt = _plt()
    spec = _goal_axes(axes)
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, len(spec))
    success = np.asarray(success, dtype=bool).reshape(-1)
    pairs = [(0, 1)] if len(spec) == 2 else [(0, 1), (0, 2), (1, 2)]
    fig, axs = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 4.2), squeeze=False)
    for ax, (i, j) in zip(axs[0], pairs):
        for ok, colour, lab in ((False, "#d62728", "failed"), (True, "#2ca02c", "succeeded")):
            sel = success == ok
            ax.scatter(goals[sel, i], goals[sel, j], s=6, c=colour, alpha=0.6, label=f"{lab} ({int(sel.sum())})")
        ax.set_xlim(spec[i][2], spec[i][3])
        ax.set_ylim(spec[j][2], spec[j][3])
        ax.set_xlabel(spec[i][1])
        ax.set_ylabel(spec[j][1])
        ax.grid(alpha=0.3)
    axs[0][-1].legend(fontsize=8)
    total = f"{int(success.sum())}/{success.size} goals, {100.0 * success.mean():.1f} %" if success.size else "no goals"
    fig.suptitle(f"{title}: {total}", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


_BUDGET_MARKERS = ("o", "s", "^", "D", "v", "P")  # one per turn of the colour cycle


def plot_budget_curve(curves: Sequence[tuple[str, Sequence[int], Sequence[Sequence[float]]]], path: Path, *,
                      dashed: Sequence[bool] | None = None) -> None:  # fmt: skip
    """NMR success against the training budget (log steps): per curve ``(label, steps, success)``,
    ``success[j][i]`` seed i's rate (a fraction) at ``steps[j]``, the seeds' mean as a line with
    markers and each seed as a thin line of the same colour; ``dashed[k]``: curve k's lines dashed.
    Each curve has its own look: matplotlib's 20-colour ``tab20`` cycle, and a marker that changes
    at every turn of that cycle (so curves 0 and 20 share a colour, never a colour and a marker); the
    legend sits beside the axes, clear of the curves."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.8))
    colours = plt.get_cmap("tab20").colors
    for k, (label, steps, success) in enumerate(curves):
        rates = 100.0 * np.asarray(success, dtype=float)
        style = "--" if dashed is not None and dashed[k] else "-"
        colour = colours[k % len(colours)]
        marker = _BUDGET_MARKERS[(k // len(colours)) % len(_BUDGET_MARKERS)]
        ax.plot(steps, rates.mean(axis=1), marker=marker, ls=style, color=colour, label=label)
        for i in range(rates.shape[1]):
            ax.plot(steps, rates[:, i], color=colour, ls=style, alpha=0.35, lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("PPO steps per seed")
    ax.set_ylabel("NMR success % (evaluation goals)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.set_title("GCPO against the training budget (dashed: w/o curriculum; thin: each seed)")
    _save_tight(fig, path)


def plot_course(panels: Sequence[tuple[str, Sequence[tuple[str, Sequence[int], Sequence[float], Sequence[float]]]]],
                path: Path) -> None:  # fmt: skip
    """What the curriculum changes over training: a column per recipe ``(title, arms)``, each arm
    ``(label, steps, online success, difficulty)`` (its seeds' means, success as a fraction): the
    online success on top, the behavioural goals' difficulty below, a line per arm (uniform goals
    dashed: an arm whose label starts with ``uniform``)."""
    import textwrap

    plt = _plt()
    n = max(1, len(panels))
    fig, axes = plt.subplots(2, n, figsize=(4.6 * n, 6.8), squeeze=False, sharex="col")
    colours = plt.get_cmap("tab10").colors
    kinds: dict[str, Any] = {}  # a curriculum arm's colour, the same in every panel (its label but the seed count)
    for j, (title, arms) in enumerate(panels):
        top, bottom = axes[0][j], axes[1][j]
        for label, steps, success, difficulty in arms:
            uniform = label.startswith("uniform")
            colour = "0.35" if uniform else kinds.setdefault(label.rsplit(" (", 1)[0], colours[len(kinds) % 10])
            style = "--" if uniform else "-"
            top.plot(steps, 100.0 * np.asarray(success, dtype=float), ls=style, color=colour, label=label)
            bottom.plot(steps, difficulty, ls=style, color=colour, label=label)
        top.set_title("\n".join(textwrap.wrap(title.replace("train_gcpo.", ""), 48)), fontsize=8)
        top.set_ylim(0, 100)
        top.grid(alpha=0.3)
        bottom.grid(alpha=0.3)
        bottom.set_xlabel("PPO steps per seed")
        if j == 0:
            top.set_ylabel("online NMR success % (mean of 3 evals)")
            bottom.set_ylabel("behavioural-goal difficulty (eq. 7)")
        top.legend(fontsize=7, loc="upper left")
    fig.suptitle("What the curriculum changes over training (seeds' means; dashed: uniform goals)", fontsize=10)
    _save_tight(fig, path)
