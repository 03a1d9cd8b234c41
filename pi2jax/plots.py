"""Plots of a run's history (matplotlib, Agg backend, PNG files).

* ``learning_curve.png`` - evaluation cost of every session over updates and their
  mu +- sigma (paper Figs. 9, 13, 15).
* ``cost_components.png`` - the total cost and its additive terms, mu +- sigma over sessions
  (Fig. 9 right); ``metrics.png`` - every other metric of the task (success, contact
  fractions, distances, ...), one panel each, so no two units share an axis.
* ``goals.png`` - the goal over updates relative to its initial value, mu +- sigma over
  sessions (Fig. 14), one panel per primitive and noise group (position, orientation,
  joints: each with its own unit); ``goals_plane.png`` for 2-D / 3-D goals: the goal
  trajectories of all sessions in the plane (Fig. 10). Neither is written when the goal
  never changed (shape-only learning).

Names and units come from two optional task attributes: ``dim_groups`` (one
:class:`DimGroup` per noise group) and ``cost_terms`` (names of the metrics that are additive
cost terms); without them groups are numbered and cost terms guessed (see :func:`cost_terms`).

A task may add its own plots with an optional method ``task.plot(run_dir, history)``
(``history`` as returned by :func:`pi2jax.trainer.load_history`); it returns nothing or
a list of written paths. Env plot modules use :func:`save` and :func:`mean_std` from here.

Axis letters: ``U`` evaluation points (updates 0..n), ``S`` sessions, ``P`` primitives,
``D`` DMP dimensions.
"""

from __future__ import annotations

import io
import os
from typing import Any, NamedTuple, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pi2jax import safe_io, stats  # noqa: E402

__all__ = [
    "DimGroup",
    "save",
    "mean_std",
    "dim_groups",
    "cost_terms",
    "goals_changed",
    "learning_curve",
    "compare_learning_curves",
    "cost_components",
    "metrics",
    "goals",
    "goals_plane",
    "write_all",
]


class DimGroup(NamedTuple):
    """Names of a group of DMP dimensions (one noise group), for axis labels.

    Attributes:
        name: e.g. "palm position".
        unit: e.g. "m", "rad"; "" when dimensionless.
        dims: one name per dimension, e.g. ("x", "y", "z").
    """

    name: str
    unit: str
    dims: tuple[str, ...]


def save(fig, path: str, dpi: int = 100) -> str:
    """Lay out, write as PNG and close ``fig``; returns ``path``."""
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    safe_io.write_atomic(path, buf.getvalue())  # replaces a planted link, never writes through it
    return path


def mean_std(ax, x, y, label=None, color=None, alpha: float = 0.25):
    """mu (line) +- sigma (band) over the last axis of ``y`` [U, S] (NaNs ignored)."""
    y = np.asarray(y, dtype=float)
    m, s = np.nanmean(y, axis=1), stats.sample_std(y, axis=1)
    (line,) = ax.plot(x, m, color=color, lw=2, label=label)
    ax.fill_between(x, m - s, m + s, color=line.get_color(), alpha=alpha, lw=0)
    return line


def _colors(n: int) -> list:
    """n distinct colours: the tab10 cycle, or a colormap beyond ten."""
    if n <= 10:
        return [f"C{i}" for i in range(n)]
    return list(plt.get_cmap("turbo")(np.linspace(0.05, 0.95, n)))


def dim_groups(task: Any, n_dims: int) -> list[DimGroup]:
    """The task's ``dim_groups``, else one numbered group per ``task.noise_groups`` entry
    (or one group of all D dims), dims named ``d0, d1, ...`` and no unit."""
    groups = getattr(task, "dim_groups", None)
    if groups:
        return [DimGroup(*g) for g in groups]
    sizes = tuple(getattr(task, "noise_groups", None) or (n_dims,))
    if sum(sizes) != n_dims:
        sizes = (n_dims,)
    out, start = [], 0
    for g, size in enumerate(sizes):
        dims = tuple(f"d{j}" for j in range(start, start + size))
        out.append(DimGroup(f"noise group {g + 1}" if len(sizes) > 1 else "goal", "", dims))
        start += size
    return out


def cost_terms(history: dict[str, Any], task: Any = None) -> list[str]:
    """Names of the components that are additive terms of the cost.

    The task's ``cost_terms`` if it has them; else the components whose name contains
    "cost" or is "terminal"; else (none found besides the control cost) all components, if
    they add up to the total cost at every update and session (so they are its terms).
    """
    comp = history["components"]
    given = getattr(task, "cost_terms", None)
    if given is not None:
        return [k for k in comp if k in given or k == "control_cost"]
    named = [k for k in comp if "cost" in k or k == "terminal"]
    if [k for k in named if k != "control_cost"]:
        return named
    total = sum(np.asarray(v, float) for v in comp.values())
    if comp and np.allclose(total, history["cost"], rtol=1e-4, atol=1e-9):
        return list(comp)
    return named


def goals_changed(history: dict[str, Any]) -> bool:
    """True if any session's goal moved from its initial value (not a shape-only run)."""
    g = np.asarray(history["goal"], dtype=float)
    return bool(np.any(g != g[:1]))


def compare_learning_curves(histories: dict[str, dict[str, Any]], path: str, title: str = "") -> str:
    """mu +- sigma learning curves of several runs in one plot (e.g. the four strategies of
    the paper's Fig. 15), against the number of trials."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (label, h) in enumerate(histories.items()):
        mean_std(ax, h["trials"], h["cost"], label=f"{label} ({h['cost'].shape[1]} sessions)", color=f"C{i}")
    allc = np.concatenate([np.ravel(h["cost"]) for h in histories.values()])
    if np.all(allc > 0) and allc.max() / allc.min() > 20:
        ax.set_yscale("log")  # mu - sigma may dip below 0: matplotlib clips the band
    ax.set_xlabel("trials")
    ax.set_ylabel("cost of the noise-free motion")
    ax.set_title(title)
    ax.legend()
    return save(fig, path)


def learning_curve(history: dict[str, Any], path: str, title: str = "") -> str:
    """Evaluation cost [U, S] of every session (thin) and mu +- sigma (thick)."""
    x, cost = history["update"], history["cost"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, cost, color="0.6", lw=0.7, alpha=0.7)
    mean_std(ax, x, cost, label=f"μ ± σ over {cost.shape[1]} sessions", color="C0")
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
    return save(fig, path)


def cost_components(history: dict[str, Any], path: str, title: str = "", task: Any = None) -> str:
    """The total cost and each of its additive terms (:func:`cost_terms`), mu +- sigma over
    sessions, over updates; terms that are zero throughout are left out."""
    x = history["update"]
    fig, ax = plt.subplots(figsize=(6, 4))
    mean_std(ax, x, history["cost"], label="total", color="k")
    terms = [k for k in cost_terms(history, task) if not np.all(np.asarray(history["components"][k]) == 0)]
    for name, color in zip(terms, _colors(len(terms))):
        mean_std(ax, x, history["components"][name], label=name, color=color)
    ax.set_xlabel("update")
    ax.set_ylabel("cost of the noise-free motion (μ ± σ over sessions)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save(fig, path)


def metrics(history: dict[str, Any], path: str, title: str = "", task: Any = None) -> str | None:
    """Every component that is not a cost term (success, contact fractions, distances, ...),
    one panel each, mu +- sigma over sessions. Returns None (writes nothing) if there is none."""
    terms = set(cost_terms(history, task))
    names = [k for k in history["components"] if k not in terms]
    if not names:
        return None
    x = history["update"]
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.7 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names):
        v = np.asarray(history["components"][name], float)
        ax.plot(x, v, color="0.6", lw=0.6, alpha=0.6)
        mean_std(ax, x, v, color="C0")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("update")
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.suptitle(f"{title} metrics of the noise-free motion (thin: sessions; μ ± σ)".strip(), fontsize=10)
    return save(fig, path)


def goals(history: dict[str, Any], path: str, title: str = "", groups: Sequence[DimGroup] | None = None) -> str:
    """The goal over updates relative to update 0, mu +- sigma over sessions: one panel per
    primitive (rows) and dimension group (columns), each with its unit.

    Args:
        history: with ``goal`` [U, S, P, D].
        groups: names and units of the groups of D (default: :func:`dim_groups` of no task).
    """
    g = np.asarray(history["goal"], float)  # [U, S, P, D]
    x = history["update"]
    _, _, p, d = g.shape
    groups = list(groups) if groups else dim_groups(None, d)
    if sum(len(gr.dims) for gr in groups) != d:
        raise ValueError(f"dim groups {groups} do not cover the D = {d} goal dimensions")
    fig, axes = plt.subplots(p, len(groups), figsize=(4.2 * len(groups), 3.2 * p), squeeze=False)
    for i in range(p):
        start = 0
        for k, gr in enumerate(groups):
            ax = axes[i, k]
            for j, (name, color) in enumerate(zip(gr.dims, _colors(len(gr.dims)))):
                dj = start + j
                mean_std(ax, x, g[:, :, i, dj] - g[0, :, i, dj], label=name, color=color)
            start += len(gr.dims)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xlabel("update")
            unit = f" ({gr.unit})" if gr.unit else ""
            ax.set_ylabel(f"goal − initial goal{unit}")
            prim = f"primitive {i + 1}: " if p > 1 else ""
            ax.set_title(f"{prim}{gr.name}", fontsize=10)
            ax.legend(fontsize=7, ncol=2)
    if title:
        fig.suptitle(f"{title}: goals (μ ± σ over sessions)", fontsize=10)
    return save(fig, path)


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
    return save(fig, path)


def write_all(run_dir: str, history: dict[str, Any], task: Any = None, title: str = "") -> list[str]:
    """Write every plot into ``run_dir``, then the task's own ``task.plot`` hook if it has one.

    Goal plots are written only when a goal changed (:func:`goals_changed`). A failing plot
    does not fail the run: it is reported in the returned messages.

    Returns:
        Messages for the log (one per failure); empty if all went well.
    """
    d = np.shape(history["goal"])[-1]
    jobs = [
        ("learning_curve.png", lambda path: learning_curve(history, path, title)),
        ("cost_components.png", lambda path: cost_components(history, path, title, task)),
        ("metrics.png", lambda path: metrics(history, path, title, task)),
    ]
    if goals_changed(history):
        jobs.append(("goals.png", lambda path: goals(history, path, title, dim_groups(task, d))))
        if d in (2, 3):
            jobs.append(("goals_plane.png", lambda path: goals_plane(history, path, title)))
    messages = []
    for name, fn in jobs:
        try:
            fn(os.path.join(run_dir, name))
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
