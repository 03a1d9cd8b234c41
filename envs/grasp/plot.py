"""Grasp plots: goal positions over updates with the bottle outline (paper Fig. 10)."""

from __future__ import annotations

import os
from typing import Any, Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

BOTTLE_RADIUS = 0.05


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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(task, run_dir: str, history: dict[str, Any]) -> list[str]:
    """Task plot hook: ``goals_xy.png`` for one run."""
    return [plot_goals_xy({f"uncertainty along {task.config.axis}": history}, os.path.join(run_dir, "goals_xy.png"))]
