"""Grasp plots: goal positions over updates with the bottle outline (paper Fig. 10), and the
palm paths of the initial and the learned policies in a top and a side view.

``GraspTask.plot(run_dir, history)`` (the trainer's task hook) writes ``goals_xy.png`` (when
the goal was learned) and ``paths.png`` (when the run has ``final_policy.npz``).
"""

from __future__ import annotations

import os
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import scene  # noqa: E402
from pi2jax.plots import DimGroup, goals_changed, save  # noqa: E402
from pi2jax.types import Policy, Task  # noqa: E402

__all__ = ["DIM_GROUPS", "BOTTLE_RADIUS", "plot_goals_xy", "plot_paths", "plot_run"]

BOTTLE_RADIUS = 0.05  # perceived bottle (grasp.xml); plot_paths reads the model's own size

# Names and units of the grasp DMP's 11 dimensions, by noise group (for pi2jax.plots.goals;
# the task carries them as ``task.dim_groups``).
DIM_GROUPS = tuple(DimGroup(*g) for g in scene.DIM_GROUPS)


def plot_goals_xy(histories: Mapping[str, dict[str, Any]], path: str) -> str:
    """Palm goal (x, y) per update, mean over sessions (lines) and each session's final goal
    (crosses), one colour per uncertainty distribution; the bottle at the perceived position.

    Args:
        histories: label -> history (``goal`` [U, S, P, D]) of a grasp run.
        path: PNG file to write.
    """
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.add_patch(plt.Circle((0, 0), BOTTLE_RADIUS, fill=False, color="C3", lw=1.5, label="bottle at (0, 0)"))
    for i, (label, h) in enumerate(histories.items()):
        g = np.asarray(h["goal"])[:, :, 0, :2]  # [U, S, 2]
        m = g.mean(axis=1)
        ax.plot(m[:, 0], m[:, 1], "-o", color=f"C{i}", ms=3, label=f"{label}: mean goal per update")
        ax.plot(g[-1, :, 0], g[-1, :, 1], "x", color=f"C{i}")
        for u in (0, len(m) - 1):
            ax.annotate(str(u), m[u], fontsize=7, color=f"C{i}")
    ax.set_xlabel("palm goal x (m)")
    ax.set_ylabel("palm goal y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("grasp goals during learning (Fig. 10)")
    return save(fig, path, dpi=110)


def _bottle(task: Task) -> tuple[float, float]:
    """(radius, height) of the bottle geom of the task's model."""
    r, half = task.mj_model.geom_size[task.ids.obj_geom][:2]
    return float(r), 2.0 * float(half)


def palm_paths(task: Task, policies: Sequence[Policy]) -> np.ndarray:
    """[N, T + L, 3] commanded palm position of each policy: the DMP (T steps), then the
    scripted lift (L steps) that raises the last DMP pose by ``lift_height``."""
    import jax
    import jax.numpy as jnp

    def one(pol):
        traj = task.trajectory(pol).x  # [T, D]
        lift, _ = task.lift_commands(traj[-1])  # [L, 3], the task's own lift profile
        return jnp.concatenate([traj[:, :3], lift])

    batch = jax.tree.map(lambda *a: jnp.stack([jnp.asarray(x) for x in a]), *policies)
    return np.asarray(jax.jit(jax.vmap(one))(batch))  # one program for all N


def plot_paths(task: Task, initial: Policy, learned: Sequence[Policy], path: str, title: str = "") -> str:
    """Commanded palm paths (DMP then lift) of the initial policy (grey, dashed) and of each
    session's learned policy, in a top view (x-y) and a side view (x-z), with the start
    (square), each goal (dot) and the bottle outline at every context offset.

    The path is the pose the hand is driven to (the DMP output), the same in every context;
    the bottle is drawn at each offset it is tried at.

    Args:
        task: a GraspTask.
        initial: the initial policy; learned: the S final policies (one per session).
        path: PNG file to write.
    """
    paths = palm_paths(task, [initial, *learned])  # [1 + S, T + L, 3]
    goals = np.asarray([np.asarray(p.goal)[0, :3] for p in (initial, *learned)])
    start = np.asarray(task.x0)[:3]
    ctx = np.asarray(task.contexts)[:, :3]
    radius, height = _bottle(task)
    colors = [f"C{i % 10}" for i in range(len(learned))]
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 4.8))
    for c, off in enumerate(ctx):
        lab = "bottle at each offset" if c == 0 else None
        top.add_patch(plt.Circle((off[0], off[1]), radius, fill=False, color="0.45", lw=1, ls="-", label=lab))
        side.add_patch(plt.Rectangle((off[0] - radius, off[2]), 2 * radius, height, fill=False, color="0.45", lw=1))
    for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
        ax.plot(paths[0, :, a], paths[0, :, b], "--", color="0.4", lw=1.5, label="initial policy")
        for s, col in enumerate(colors):
            ax.plot(paths[1 + s, :, a], paths[1 + s, :, b], color=col, lw=1.2,
                    label=f"learned, session {s}" if len(learned) <= 10 else None)
            ax.plot(goals[1 + s, a], goals[1 + s, b], "o", color=col, ms=5)
        ax.plot(goals[0, a], goals[0, b], "o", mfc="none", mec="0.2", ms=7, label="goal (initial: open)")
        ax.plot(start[a], start[b], "ks", ms=6, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m), approach direction")
    top.set_ylabel("y (m)")
    top.set_title("top view")
    side.axhline(0.0, color="0.3", lw=1)  # the table
    side.set_ylabel("z (m) above the table")
    side.set_title("side view (then the scripted lift)")
    top.legend(fontsize=7, loc="best")
    fig.suptitle(f"{title}: commanded palm paths".strip(": "), fontsize=10)
    return save(fig, path, dpi=110)


def _final_policies(run_dir: str) -> list[Policy] | None:
    f = os.path.join(run_dir, "final_policy.npz")
    if not os.path.exists(f):
        return None
    with np.load(f) as z:
        return [Policy(theta=z["theta"][s], goal=z["goal"][s]) for s in range(z["goal"].shape[0])]


def plot_run(task: Task, run_dir: str, history: dict[str, Any]) -> list[str]:
    """Task plot hook: ``goals_xy.png`` (if a goal moved) and ``paths.png`` for one run."""
    out = []
    if goals_changed(history):
        label = f"uncertainty along {task.config.axis}"
        out.append(plot_goals_xy({label: history}, os.path.join(run_dir, "goals_xy.png")))
    finals = _final_policies(run_dir)
    if finals is not None:
        out.append(plot_paths(task, task.initial_policy(), finals, os.path.join(run_dir, "paths.png"),
                              f"grasp, offsets along {task.config.axis}"))
    return out
