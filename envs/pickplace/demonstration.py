"""The demonstrated reach-close-transport-release movement of the pick-and-place task (Fig. 12),
built from minimum-jerk segments (``pi2jax.dmp.minimum_jerk``); NumPy, no physics."""

from __future__ import annotations

import numpy as np

from .config import PickPlaceConfig
from .geometry import TUBE_HALF, TUBE_RADIUS
from pi2jax import dmp

__all__ = ["minjerk_segments", "demonstration"]


def minjerk_segments(points: np.ndarray, times: np.ndarray, n: int) -> np.ndarray:
    """Piecewise minimum-jerk path through ``points`` [W, D] reached at sample ``times`` [W]
    (the first at 0), held after the last; [n, D]."""
    out = np.empty((n, points.shape[1]))
    out[:] = points[-1]
    for a, b, pa, pb in zip(times[:-1], times[1:], points[:-1], points[1:]):
        out[int(a):int(b) + 1] = np.asarray(dmp.minimum_jerk(pa, pb, int(b - a) + 1))
    return out


def demonstration(c: PickPlaceConfig, n: int, x_rest: np.ndarray, tube_start: np.ndarray,
                  source_top: float, target_top: float) -> tuple[np.ndarray, np.ndarray]:
    """The two demonstrated primitives, each [T, D] with D = 7 (hand x, y, z, 4 hand joints).

    DMP 1 reaches from ``x_rest`` to the grasp pose (palm ``palm_gap`` in front of the tube,
    ``grasp_height`` above its bottom) while preshaping the fingers, then closes them. DMP 2
    pulls the tube out (lifting it off), moves it to the target shelf's height plus
    ``clearance``, in over the shelf, down onto it, and releases it.

    Args:
        c: task settings. n: T, samples per primitive.
        x_rest: [7] the rest pose (start of DMP 1). tube_start: [3] the tube's centre.
        source_top, target_top: heights of the source and target shelf tops (m).
    """
    ty, tz = tube_start[1], tube_start[2] - TUBE_HALF  # tube axis y, bottom z
    g1_pos = np.array([tube_start[0], ty - TUBE_RADIUS - c.palm_gap, tz + c.grasp_height])
    g2_pos = g1_pos + np.array([0.0, 0.0, target_top - source_top])
    pre, closed, opened = (np.array([0.0, f, f, f]) for f in (c.preshape_flex, c.closed_flex, c.open_flex))
    last = n - 1
    t = lambda f: int(round(f * last))
    pos1 = minjerk_segments(np.stack([x_rest[:3], g1_pos]), np.array([0, t(c.reach_end)]), n)
    hand1 = minjerk_segments(np.stack([x_rest[3:], pre, closed]), np.array([0, t(c.reach_end), t(c.close_end)]), n)
    w = np.stack([
        g1_pos,
        g1_pos + [0.0, -c.pull_out, c.lift_off],
        g2_pos + [0.0, -c.pull_out, c.clearance],
        g2_pos + [0.0, 0.0, c.clearance],
        g2_pos,
    ])
    pos2 = minjerk_segments(w, np.array([0] + [t(f) for f in c.via_times]), n)
    hand2 = minjerk_segments(np.stack([closed, closed, opened]),
                             np.array([0, t(c.release_start), t(c.release_end)]), n)
    return np.c_[pos1, hand1], np.c_[pos2, hand2]
