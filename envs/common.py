"""Pieces shared by the MJX environments (the hand of ``envs/assets/hand.xml``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

# collision geoms of each finger of the shared hand: finger 1, finger 2, thumb
FINGER_GEOMS = (("f1_prox_col", "f1_dist_col"), ("f2_prox_col", "f2_dist_col"), ("th_prox_col", "th_dist_col"))


def finger_of_geom(m: mujoco.MjModel) -> np.ndarray:
    """[ngeom] int: 0, 1, 2 for the collision geoms of finger 1, finger 2, the thumb, else -1."""
    out = -np.ones(m.ngeom, dtype=np.int32)
    for i, names in enumerate(FINGER_GEOMS):
        for n in names:
            out[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)] = i
    return out


def finger_contacts(d: mjx.Data, object_geom: int, finger_of: jax.Array, contact_dist: float) -> jax.Array:
    """[3] 1.0 where finger 1, finger 2, the thumb touch ``object_geom`` (contact distance
    below ``contact_dist``), else 0.0.

    Args:
        d: MJX data after a step (its contact list).
        object_geom: geom id of the object.
        finger_of: [ngeom] from :func:`finger_of_geom`.
        contact_dist: distance threshold in metres.
    """
    con = d._impl.contact
    g0, g1 = con.geom[:, 0], con.geom[:, 1]
    is0, is1 = g0 == object_geom, g1 == object_geom
    other = jnp.where(is0, g1, g0)
    finger = jnp.where(is0 | is1, finger_of[jnp.maximum(other, 0)], -1)
    touching = con.dist < contact_dist
    hit = (finger[None, :] == jnp.arange(3)[:, None]) & touching[None, :]
    return jnp.any(hit, axis=1).astype(d.qpos.dtype)


def substeps(m: mjx.Model, d: mjx.Data, n: int) -> mjx.Data:
    """``n`` MJX steps (one DMP step of time)."""
    return jax.lax.fori_loop(0, n, lambda _, dd: mjx.step(m, dd), d)
