"""Plots of the pick-and-place task: end-effector paths before / after learning with the
avoidance-active segments marked (paper Fig. 13), and the features F1-F3 over updates (Fig. 14).

``PickPlaceTask.plot(run_dir, history)`` (the trainer's task hook) writes ``paths.png`` and
``features.png`` into a run directory; the paths are re-simulated with the C MuJoCo engine
(``native.py``) from the initial policy and ``final_policy.npz``.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import scene  # noqa: E402
from .geometry import TUBE_HALF  # noqa: E402
from pi2jax.plots import DimGroup, mean_std, save  # noqa: E402
from pi2jax.types import Policy, Task  # noqa: E402

__all__ = ["DIM_GROUPS", "plot_paths", "plot_features", "plot_run"]

# Names and units of the pick-and-place DMP's 7 dimensions, by noise group (pi2jax.plots.goals;
# the task carries them as ``task.dim_groups``).
DIM_GROUPS = tuple(DimGroup(*g) for g in scene.DIM_GROUPS)


def _draw_shelves(ax, task: Task):
    for y0, y1, z0, z1 in task.shelves_np:
        ax.fill_between([y0, y1], [z0, z0], [z1, z1], color="0.55", lw=0)


def plot_paths(task: Task, policies: Sequence[Policy], path: str, labels: Sequence[str] | None = None,
               traces: Sequence | None = None) -> str:
    """End-effector (commanded palm) paths in the y-z plane, avoidance-active steps in red.

    Args:
        task: a PickPlaceTask.
        policies: policies to replay in C MuJoCo (the first drawn light grey as "before", the
            others dark).
        path: output PNG.
        labels: legend labels. traces: precomputed ``Trace``s (skips simulation).
    """
    from .native import NativePickPlace, Trace  # the engine of the replay

    if traces is None:  # all policies in one lockstep batch: one Python loop over the steps
        theta = np.stack([np.asarray(p.theta, np.float32) for p in policies])
        goal = np.stack([np.asarray(p.goal, np.float32) for p in policies])
        batch = NativePickPlace(task.scene, workers=1).simulate(theta, goal)
        traces = [Trace(*(np.asarray(v)[i] for v in batch)) for i in range(len(policies))]
    fig, ax = plt.subplots(figsize=(5, 6))
    _draw_shelves(ax, task)
    n = task.dmp.n_steps
    for k, tr in enumerate(traces):
        y, z = tr.target[:, 1], tr.target[:, 2]
        col = "0.75" if k == 0 else "0.2"
        lab = (labels[k] if labels else ("before" if k == 0 else ("after" if k == 1 else None)))
        ax.plot(y, z, color=col, lw=1.5, label=lab)
        active = np.linalg.norm(tr.avoid, axis=-1) > 0
        seg = np.where(active, z, np.nan)
        ax.plot(y, seg, color="C3", lw=2.5, label="avoidance active" if k == len(traces) - 1 else None)
        tb = tr.tube[n::3]  # tube base (bottom centre) during DMP 2 at ~ 1/3 rate
        ax.plot(tb[:, 1], tb[:, 2] - TUBE_HALF, ".", color=col, ms=2)
        ax.plot(*task.g_demo[:, 1:3].T, "k+")
    ax.set_xlabel("y (m)  (cupboard at y > 0)")
    ax.set_ylabel("z (m)")
    ax.set_xlim(-0.5, 0.45)
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"pickplace {task.config.direction}: end-effector paths")
    return save(fig, path, dpi=110)


def plot_features(history: dict[str, Any], path: str, title: str = "") -> str:
    """F1 (g1 z), F2 (g2 z) and F3 (min y of DMP 2) relative to update 0, mu +- sigma."""
    comp = history["components"]
    x = history["update"]
    feats = {"F1": comp["F1"], "F2": comp["F2"], "F3": comp["min_y2"] - comp["min_y2"][:1]}
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for i, (name, v) in enumerate(feats.items()):
        mean_std(ax, x, v, label=name, color=f"C{i}", alpha=0.2)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("update")
    ax.set_ylabel("relative to initial (m)")
    ax.set_title(title)
    ax.legend()
    return save(fig, path)


def plot_run(task: Task, run_dir: str, history: dict[str, Any]) -> list[str]:
    """The task hook: ``features.png`` and ``paths.png`` (initial policy vs. each session's
    final policy from ``final_policy.npz``, if present)."""
    out = [plot_features(history, os.path.join(run_dir, "features.png"), f"pickplace {task.config.direction}")]
    f = os.path.join(run_dir, "final_policy.npz")
    if os.path.exists(f):
        z = np.load(f)
        finals = [Policy(theta=z["theta"][s], goal=z["goal"][s]) for s in range(z["goal"].shape[0])]
        out.append(plot_paths(task, [task.initial_policy()] + finals, os.path.join(run_dir, "paths.png")))
    return out
