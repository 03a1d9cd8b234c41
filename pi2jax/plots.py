"""Plots of a run's history (matplotlib, Agg backend, PNG files).

* ``learning_curve.png`` - evaluation cost of every session over updates and their
  mu +- sigma (paper Figs. 9, 13, 15).
* ``cost_components.png`` - mean over sessions of each cost component (Fig. 9 right).
* ``goals.png`` - each goal dimension over updates relative to its initial value,
  mu +- sigma over sessions (Fig. 14); ``goals_plane.png`` for 2-D / 3-D goals: the goal
  trajectories of all sessions in the plane (Fig. 10).

A task may add its own plots with an optional method ``task.plot(run_dir, history)``
(``history`` as returned by :func:`pi2jax.trainer.load_history`); it returns nothing or
a list of written paths.

Axis letters: ``U`` evaluation points (updates 0..n), ``S`` sessions, ``P`` primitives,
``D`` DMP dimensions.
"""

from __future__ import annotations

import os
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["learning_curve", "compare_learning_curves", "cost_components", "goals", "goals_plane", "write_all"]


def _save(fig, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _mean_std(ax, x, y, label=None, color=None):
    m, s = np.nanmean(y, axis=1), np.nanstd(y, axis=1)
    (line,) = ax.plot(x, m, color=color, lw=2, label=label)
    ax.fill_between(x, m - s, m + s, color=line.get_color(), alpha=0.25, lw=0)
    return line


def compare_learning_curves(histories: dict[str, dict[str, Any]], path: str, title: str = "") -> str:
    """mu +- sigma learning curves of several runs in one plot (e.g. the four strategies of
    the paper's Fig. 15), against the number of trials."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (label, h) in enumerate(histories.items()):
        _mean_std(ax, h["trials"], h["cost"], label=f"{label} ({h['cost'].shape[1]} sessions)", color=f"C{i}")
    allc = np.concatenate([np.ravel(h["cost"]) for h in histories.values()])
    if np.all(allc > 0) and allc.max() / allc.min() > 20:
        ax.set_yscale("log")  # mu - sigma may dip below 0: matplotlib clips the band
    ax.set_xlabel("trials")
    ax.set_ylabel("cost of the noise-free motion")
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def learning_curve(history: dict[str, Any], path: str, title: str = "") -> str:
    """Evaluation cost [U, S] of every session (thin) and mu +- sigma (thick)."""
    x, cost = history["update"], history["cost"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, cost, color="0.6", lw=0.7, alpha=0.7)
    _mean_std(ax, x, cost, label=f"μ ± σ over {cost.shape[1]} sessions", color="C0")
    ax.set_xlabel("update")
    ax.set_ylabel("cost of the noise-free motion")
    if np.all(cost > 0) and np.nanmax(cost) / max(np.nanmin(cost), 1e-300) > 100:
        ax.set_yscale("log")
    if len(history["trials"]) > 1 and history["trials"][1] > 0:
        k = history["trials"][1]  # new trials per update
        top = ax.secondary_xaxis("top", functions=(lambda u: u * k, lambda t: t / k))
        top.set_xlabel("trials")
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def cost_components(history: dict[str, Any], path: str, title: str = "") -> str:
    """Mean over sessions of the total cost and each component, over updates."""
    x = history["update"]
    fig, ax = plt.subplots(figsize=(6, 4))
    _mean_std(ax, x, history["cost"], label="total", color="k")
    for i, (name, v) in enumerate(history["components"].items()):
        if np.all(v == 0):
            continue
        _mean_std(ax, x, v, label=name, color=f"C{i}")
    ax.set_xlabel("update")
    ax.set_ylabel("cost (mean ± σ over sessions)")
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def goals(history: dict[str, Any], path: str, title: str = "") -> str:
    """Every goal dimension over updates relative to update 0, mu +- sigma over sessions."""
    g = history["goal"]  # [U, S, P, D]
    x = history["update"]
    _, _, p, d = g.shape
    fig, axes = plt.subplots(1, p, figsize=(5 * p, 3.5), squeeze=False)
    for i, ax in enumerate(axes[0]):
        for j in range(d):
            _mean_std(ax, x, g[:, :, i, j] - g[0, :, i, j], label=f"d{j}", color=f"C{j % 10}")
        ax.set_xlabel("update")
        ax.set_ylabel("goal - initial goal")
        ax.set_title(f"{title} primitive {i + 1}".strip())
        if d <= 12:
            ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def goals_plane(history: dict[str, Any], path: str, title: str = "") -> str:
    """Goal trajectories [U, S, P, D] in the plane (x-y; for 3-D also x-z), D in (2, 3)."""
    g = history["goal"]
    _, s, p, d = g.shape
    planes = [(0, 1)] if d == 2 else [(0, 1), (0, 2)]
    fig, axes = plt.subplots(len(planes), p, figsize=(4.5 * p, 4 * len(planes)), squeeze=False)
    for r, (a, b) in enumerate(planes):
        for i in range(p):
            ax = axes[r, i]
            for k in range(s):
                ax.plot(g[:, k, i, a], g[:, k, i, b], color="0.6", lw=0.7)
            m = g[:, :, i].mean(axis=1)
            ax.plot(m[:, a], m[:, b], "-o", color="C0", ms=3, label="mean")
            ax.plot(m[0, a], m[0, b], "s", color="k", label="update 0")
            ax.plot(g[-1, :, i, a], g[-1, :, i, b], "x", color="C3", label="final")
            ax.set_xlabel(f"d{a}")
            ax.set_ylabel(f"d{b}")
            ax.set_title(f"{title} goal {i + 1}".strip())
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7)
    return _save(fig, path)


def write_all(run_dir: str, history: dict[str, Any], task: Any = None, title: str = "") -> list[str]:
    """Write every plot into ``run_dir``, then the task's own ``task.plot`` hook if it has one.

    A failing plot does not fail the run: it is reported in the returned messages.

    Returns:
        Messages for the log (one per failure); empty if all went well.
    """
    jobs = [
        (learning_curve, "learning_curve.png"),
        (cost_components, "cost_components.png"),
        (goals, "goals.png"),
    ]
    if history["goal"].shape[-1] in (2, 3):
        jobs.append((goals_plane, "goals_plane.png"))
    messages = []
    for fn, name in jobs:
        try:
            fn(history, os.path.join(run_dir, name), title)
        except Exception as e:  # noqa: BLE001
            plt.close("all")
            messages.append(f"warning: plot {name} failed: {type(e).__name__}: {e}")
    hook = getattr(task, "plot", None)
    if callable(hook):
        try:
            hook(run_dir, history)
        except Exception as e:  # noqa: BLE001
            plt.close("all")
            messages.append(f"warning: {getattr(task, 'name', 'task')}.plot failed: {type(e).__name__}: {e}")
    return messages
