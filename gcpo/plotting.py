"""Figures and plot data written by the stages (matplotlib, Agg backend: no display needed).

Every function writes one file and returns its path. CSV files are meant for ``dvc plots``
(one header row, comma separated); PNGs for reading.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Sequence

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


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
    path.parent.mkdir(parents=True, exist_ok=True)
    starts, counts = length_histogram(lengths, bin_width, max_length)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["length", "count"])
        for s, c in zip(starts, counts):
            w.writerow([int(s), int(c)])
    return path


def plot_length_histogram(
    path: str | Path, lengths: Sequence[int] | np.ndarray, *, bin_width: int = 20, title: str = "demonstration lengths"
) -> Path:
    """A histogram of trajectory lengths with the mean and std in the title."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x = np.asarray(lengths, dtype=np.int64)
    starts, counts = length_histogram(x, bin_width)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.bar(starts, counts, width=bin_width, align="edge", color="#265285", edgecolor="white", linewidth=0.5)
    ax.set_xlabel("trajectory length [steps]")
    ax.set_ylabel("trajectories")
    stats = f"n={x.size}, {x.mean():.1f} ± {x.std():.1f} steps" if x.size else "n=0"
    ax.set_title(f"{title} ({stats})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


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
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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
    fig.savefig(path)
    plt.close(fig)
    return path
