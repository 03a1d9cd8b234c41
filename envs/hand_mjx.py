"""The MJX side of :mod:`envs.hand`: the model on device, the reset, the arm's step and the
finger contacts of an ``mjx.Data``, each the twin of its C MuJoCo function in ``hand.py``
and built from the same formulas (:func:`hand.reset_qpos`, :func:`hand.wrench` for the free
hand, :func:`envs.arm_control.control` for the WAM, :func:`hand.contact_fingers`)."""

from __future__ import annotations

import importlib.util

import jax
import numpy as np
import jax.numpy as jnp
import mujoco
from mujoco import mjx
from mujoco.mjx._src import support as mjx_support

from . import arm_control, hand
from pi2jax import strict

__all__ = ["put_model", "reset_mjx", "mul_m", "step_mjx", "palm_jacobian_mjx", "finger_contacts_mjx"]


def put_model(m: mujoco.MjModel, impl: str, warp_graph: str = "auto") -> mjx.Model:
    """``mjx.put_model(m, impl=impl)`` (``env.impl``: ``jax`` or ``warp``; for ``warp`` with
    the CUDA graph mode of ``env.warp_graph``, :func:`envs.mjx_warp.graph_mode`).

    Raises:
        ConfigError: ``warp`` where the ``warp-lang`` package is not installed.
    """
    if impl == "warp" and importlib.util.find_spec("warp") is None:
        raise strict.ConfigError("env.impl=warp needs the warp-lang package (pip install 'pi2jax[warp]'; "
                                 "it runs on NVIDIA GPUs and on the CPU); use env.impl=jax")
    try:
        if impl == "warp":
            from . import mjx_warp

            return mjx_warp.put_model(m, warp_graph)
        return mjx.put_model(m, impl=impl)
    except (RuntimeError, ValueError, NotImplementedError) as e:
        raise strict.ConfigError(f"env.impl={impl}: mjx.put_model refused the scene: {e}") from None


def reset_mjx(mm: mjx.Model, d0: mjx.Data, ids: hand.Ids, hand_pos, hand_quat, fingers, obj_pos) -> mjx.Data:
    """MJX data at rest: the hand at ``hand_pos`` / ``hand_quat`` with ``fingers`` [4], the
    object upright at ``obj_pos`` [3], servo targets = ``fingers``; forward kinematics run."""
    q = d0.qpos.at[ids.reset_index()].set(hand.reset_qpos(jnp, ids, hand_pos, hand_quat, fingers, obj_pos))
    d = d0.replace(qpos=q, ctrl=jnp.asarray(fingers, q.dtype))
    if ids.arm == "wam":  # the controller's reference at rest
        d = d.replace(userdata=jnp.concatenate([jnp.asarray(ids.arm_home, q.dtype), jnp.zeros(7, q.dtype)]))
    return mjx.forward(mm, d)


def mul_m(mm: mjx.Model, d: mjx.Data, vec: jax.Array) -> jax.Array:
    """``M(q) vec`` [nv] for Data of either implementation.

    ``mjx.support.mul_m`` picks the layout of ``M`` from the model's Jacobian option, which
    holds for the JAX implementation only: Warp keeps ``M`` in MuJoCo's compressed rows
    (``M_rowadr``, ``M_rownnz``, ``M_colind``; the diagonal last in each row) whatever that
    option says. The layout is read from the array itself: [nv, nv] is dense, [nC] is the
    lower triangle in compressed rows."""
    M = d._impl.M
    if M.ndim == 2:
        return M @ vec
    rowadr, rownnz, colind = (np.asarray(a) for a in (mm.M_rowadr, mm.M_rownnz, mm.M_colind))
    rows = np.repeat(np.arange(mm.nv), rownnz - 1)  # the off-diagonal entries, row by row
    adr = np.concatenate([rowadr[r] + np.arange(rownnz[r] - 1) for r in range(mm.nv)]).astype(np.int64)
    cols = colind[adr]
    out = M[rowadr + rownnz - 1] * vec
    return out.at[rows].add(M[adr] * vec[cols]).at[cols].add(M[adr] * vec[rows])


def step_mjx(mm: mjx.Model, d: mjx.Data, ids: hand.Ids, arm: hand.Arm, cmd: hand.Command, n: int) -> mjx.Data:
    """Command the hand and run ``n`` MJX steps (one DMP step), the arm's wrench (free hand)
    or joint torques (WAM) renewed every step."""
    b = ids.hand_body
    d = d.replace(ctrl=cmd.fingers.astype(d.ctrl.dtype))
    if ids.arm == "wam":
        qa, da = jnp.asarray(ids.arm_qadr), jnp.asarray(ids.arm_dadr)

        def one_wam(s, dd):
            def arm_mul_m(qdd):  # M(q) qdd on the arm's joints, the other dofs' accelerations zero
                return mul_m(mm, dd, jnp.zeros(mm.nv, qdd.dtype).at[da].set(qdd))[da]

            tau, ud = arm_control.control(jnp, arm.wam, dd.userdata, cmd, s, n, dd.qpos[qa], dd.qvel[da],
                                          dd.qfrc_bias[da], dd.qfrc_passive[da], arm_mul_m)
            dt = dd.qpos.dtype
            return mjx.step(mm, dd.replace(qfrc_applied=dd.qfrc_applied.at[da].set(tau.astype(dt)),
                                           userdata=ud.astype(dt)))

        return jax.lax.fori_loop(0, n, one_wam, d)
    h, v = ids.hand_qadr, ids.hand_dadr

    def one(_, dd):
        f = hand.wrench(jnp, arm, cmd, dd.qpos[h:h + 7], dd.qvel[v:v + 6], dd.xipos[b])
        return mjx.step(mm, dd.replace(xfrc_applied=dd.xfrc_applied.at[b].set(f.astype(dd.qpos.dtype))))

    return jax.lax.fori_loop(0, n, one, d)


def palm_jacobian_mjx(mm: mjx.Model, d: mjx.Data, ids: hand.Ids):
    """(Jp [3, 7], Jr [3, 7]) of the palm centre over the WAM's joints at ``d``'s kinematics
    (MJX's ``support.jac``, the twin of :func:`hand.palm_jacobian_native`)."""
    jacp, jacr = mjx_support.jac(mm, d, d.xpos[ids.hand_body], ids.hand_body)  # [nv, 3] each
    da = jnp.asarray(ids.arm_dadr)
    return jacp[da].T, jacr[da].T


def finger_contacts_mjx(d: mjx.Data, ids: hand.Ids, contact_dist: float) -> jax.Array:
    """[3] :func:`hand.contact_fingers` of an MJX data (its contact slots)."""
    con = d._impl.contact
    return hand.contact_fingers(jnp, con.geom, con.dist, ids, contact_dist).astype(d.qpos.dtype)
