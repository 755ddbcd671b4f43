"""Figures of the learning stages, as CSV for ``dvc plots`` and PNG for people."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    from gcpo.files import atomic_write

    # the temporary name keeps the suffix: matplotlib picks the format from it
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, bbox_inches="tight"), suffix=path.suffix)
    _plt().close(fig)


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
    _save(fig, path)


def training_figures(histories: Sequence[Sequence[Mapping[str, Any]]], out: Path, goal_space: str, title: str) -> None:
    """``curve.csv`` / ``success.png`` / ``difficulty.png`` and ``goals.csv`` / ``goals.png``."""
    from gcpo.envs import get_goal_space
    from gcpo.pipeline import write_csv

    space = get_goal_space(goal_space)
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
                goals.append({"seed": h["seed"], "timesteps": h["timesteps"], "v": g[0], "mu": g[1], "chi": g[2]})
    write_csv(out / "curve.csv", curve, ["seed", "timesteps", "eval_success_rate", "eval_success_rate_mr", "behaviour_goal_difficulty"])
    write_csv(out / "goals.csv", goals, ["seed", "timesteps", "v", "mu", "chi"])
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
        _save(fig, out / fname)
    # the sampled behavioural goals over training (paper fig. 3c): one histogram per stage of training
    if goals:
        g = np.array([[r["timesteps"], r["v"], r["mu"], r["chi"]] for r in goals], dtype=float)
        t = g[:, 0]
        edges = np.quantile(t, [0, 1 / 3, 2 / 3, 1])
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
        names = ("v [m/s]", "mu [deg]", "chi [deg]")
        for j, ax in enumerate(axes):
            for k, lab in enumerate(("early", "middle", "late")):
                sel = (t >= edges[k]) & ((t <= edges[k + 1]) if k == 2 else (t < edges[k + 1]))
                if sel.any():
                    ax.hist(g[sel, j + 1], bins=20, range=(space.low[j], space.high[j]), histtype="step", label=lab, density=True)
            ax.set_xlabel(names[j])
        axes[0].set_ylabel("density of behavioural goals")
        axes[-1].legend(fontsize=8)
        fig.suptitle(f"{title}: behavioural goals over training")
        _save(fig, out / "goals.png")


def plot_achieved_goals(results: Sequence[Mapping[str, Any]], path: Path, goal_space: str, title: str) -> None:
    """Histogram of achieved goals of successful evaluation episodes (paper fig. 3b), all seeds."""
    from gcpo.envs import get_goal_space

    space = get_goal_space(goal_space)
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    names = ("v [m/s]", "mu [deg]", "chi [deg]")
    goals = np.concatenate([np.asarray(r["goals"]) for r in results[:1]])
    for j, ax in enumerate(axes):
        ax.hist(goals[:, j], bins=20, range=(space.low[j], space.high[j]), histtype="step", color="grey", label="desired (all)")
        for r in results:
            a = np.asarray(r["achieved"]).reshape(-1, 3)
            ax.hist(a[:, j], bins=20, range=(space.low[j], space.high[j]), alpha=0.5, label=f"achieved, seed {r['metrics']['seed']}")
        ax.set_xlabel(names[j])
    axes[0].set_ylabel("goals")
    axes[-1].legend(fontsize=8)
    fig.suptitle(f"{title}: achieved goals of successful evaluation episodes")
    _save(fig, path)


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
    _save(fig, path)
