"""Pure geometry of the pick-and-place scene: the tube's silhouette, the shelves' obstacle
avoidance (paper Sec. V-A, Eq. 25) and the arm's soft vertical reach; JAX, no physics."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .config import PickPlaceConfig

__all__ = ["TUBE_HALF", "TUBE_RADIUS", "tube_silhouette", "avoidance", "soft_reach"]

TUBE_HALF = 0.15  # m, half height of the tube
TUBE_RADIUS = 0.04


def tube_silhouette(qpos7: jax.Array) -> jax.Array:
    """Axis-aligned bounding rectangle of the tube's silhouette in the y-z plane.

    Args:
        qpos7: [7] tube free-joint position and quaternion (w, x, y, z).

    Returns:
        [4] ``(y_min, y_max, z_min, z_max)``.
    """
    pos, q = qpos7[:3], qpos7[3:7]
    w, x, y, z = q[0], q[1], q[2], q[3]
    axis = jnp.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    axis = axis / jnp.maximum(jnp.linalg.norm(axis), 1e-9)
    b, t = pos - TUBE_HALF * axis, pos + TUBE_HALF * axis
    a2 = axis[1:]
    a2 = a2 / jnp.maximum(jnp.linalg.norm(a2), 1e-9)
    n2 = jnp.stack([-a2[1], a2[0]]) * TUBE_RADIUS
    corners = jnp.stack([b[1:] + n2, b[1:] - n2, t[1:] + n2, t[1:] - n2])  # [4, 2] (y, z)
    return jnp.stack([corners[:, 0].min(), corners[:, 0].max(), corners[:, 1].min(), corners[:, 1].max()])


def _interval_sep(a0, a1, b0, b1):
    """Signed separation of object interval [a0, a1] from shelf interval [b0, b1]: > 0 if
    the object lies beyond b1, < 0 if before b0, 0 if they overlap; plus the overlap depth
    and the side (+-1) towards which the object would leave the overlap fastest."""
    above, below = a0 - b1, b0 - a1
    sep = jnp.where(above > 0, above, jnp.where(below > 0, -below, 0.0))
    depth = jnp.minimum(a1 - b0, b1 - a0)
    side = jnp.where(a0 + a1 > b0 + b1, 1.0, -1.0)
    return sep, depth, side


def _rect_vector(q, r):
    """Vector p (shelf point -> object point) between rectangles q (object) and r (shelf),
    both ``(y0, y1, z0, z1)``, and its length; when they overlap, a unit direction out of
    the overlap along the shallowest axis with length 0."""
    sy, dy, side_y = _interval_sep(q[0], q[1], r[0], r[1])
    sz, dz, side_z = _interval_sep(q[2], q[3], r[2], r[3])
    p = jnp.stack([sy, sz])
    dist = jnp.linalg.norm(p)
    overlap = (sy == 0) & (sz == 0)
    out = jnp.where(dy < dz, jnp.stack([side_y, 0.0]), jnp.stack([0.0, side_z]))
    unit = jnp.where(overlap, out, p / jnp.maximum(dist, 1e-9))
    return unit, jnp.where(overlap, 0.0, dist)


def avoidance(sil: jax.Array, shelves: jax.Array, cfg: PickPlaceConfig):
    """Obstacle-avoidance acceleration from the shelves (paper Sec. V-A, Eq. 25, fn. 3-4).

    ``p`` runs from the closest shelf point to the closest tube point, in the y-z plane (the
    boards span the cupboard's width). Tube points above a board's top face (behind its
    front edge, above its top) are not repelled by that board, so the tube can stand on
    it; its front face (and front-top edge) and underside are. Beyond ``avoid_range`` there
    is no avoidance, otherwise ``xdd = F p / |p|``, ``F = avoid_gain (avoid_range - |p|)``,
    with the z component scaled by ``avoid_z_scale``.

    Args:
        sil: [4] tube silhouette ``(y0, y1, z0, z1)`` (see :func:`tube_silhouette`).
        shelves: [NS, 4] shelf boards ``(y_front, y_back, z_bottom, z_top)``.
        cfg: task settings.

    Returns:
        (acc [3] in world x, y, z; distance [] to the closest shelf, inf if none counts).
    """

    def one(r):
        # parts of the tube that a board repels: in front of its front face, or below its top
        front = jnp.stack([sil[0], jnp.minimum(sil[1], r[0]), sil[2], sil[3]])
        top = r[3] - cfg.top_tolerance
        below = jnp.stack([sil[0], sil[1], sil[2], jnp.minimum(sil[3], top)])
        u1, d1 = _rect_vector(front, r)
        u2, d2 = _rect_vector(below, r)
        d1 = jnp.where(sil[0] <= r[0], d1, jnp.inf)
        d2 = jnp.where(sil[2] < top, d2, jnp.inf)
        take1 = d1 <= d2
        return jnp.where(take1, u1, u2), jnp.where(take1, d1, d2)

    units, dists = jax.vmap(one)(shelves)
    k = jnp.argmin(dists)
    unit, dist = units[k], dists[k]
    force = jnp.where(dist < cfg.avoid_range, cfg.avoid_gain * (cfg.avoid_range - dist), 0.0)
    acc = jnp.stack([0.0, force * unit[0], force * unit[1] * cfg.avoid_z_scale])
    return acc, dist


def soft_reach(z: jax.Array, lo: float, hi: float, width: float) -> jax.Array:
    """Smoothly saturate a commanded height to the arm's reach ``[lo, hi]``."""
    z = hi - width * jax.nn.softplus((hi - z) / width)
    return lo + width * jax.nn.softplus((z - lo) / width)
